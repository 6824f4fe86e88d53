"""Scene planning: object layouts on the table, arm poses every camera can see them from, the schedule."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from fg_calib import se3
from fg_calib.errors import SchemaError
from fg_calib.schema import fail as _fail  # a local name `fail` is the visibility record
from fg_calib.sim.model import Model, did_you_mean, marker_points
from fg_calib.sim.scenario import CameraSpec, GroupSpec, Pose, Scenario

Progress = Callable[[str, int, int], None]

# Object placement gives up after this many draws per object (region too small for min_separation).
_PLACE_TRIES = 2000
# In sampling mode the objects of a scene are re-placed this many times before giving up.
_LAYOUT_TRIES = 10


@dataclass
class Object:
    """One object on the table of a scene."""

    label: str
    radius: float
    centre: np.ndarray  # base frame


@dataclass
class Scene:
    """One planned scene: its objects, the true arm poses and (after :func:`schedule`) its time line."""

    index: int
    group: str | None
    where: str  # key path of the scene in the scenario (for messages)
    objects: list[Object]
    poses: list[dict[str, float]]  # true arm configurations (actuated joints)
    start: float = 0.0
    holds: list[tuple[float, float]] = field(default_factory=list)
    # objects[:drawn] take their noise from the scene's main random stream; the rest (detector.twins)
    # from the stream of the persistent failures, so that the others' detections stay the clean run's
    drawn: int | None = None

    @property
    def end(self) -> float:
        return self.holds[-1][1]


def _resolve_pose(sc: Scenario, model: Model, pose: Pose, where: str) -> dict[str, float]:
    if isinstance(pose, str):
        if pose not in sc.poses:
            _fail(where, f"no pose named {pose!r} in poses:{did_you_mean(pose, sorted(sc.poses))}"
                         + (f" (known: {', '.join(sorted(sc.poses))})" if sc.poses else ""))
        where, pose = f"poses.{pose}", sc.poses[pose]
    q = {j: 0.0 for j in model.actuated}
    for j, v in pose.items():
        if j not in q:
            hint = did_you_mean(j, model.actuated)
            raise SchemaError(f"{where}.{j}", f"{j!r} is not an actuated joint of the URDF{hint} "
                                              f"(actuated: {', '.join(model.actuated)})", joint=j)
        q[j] = float(v)
    return q


def limit_violation(model: Model, q: Mapping[str, float]) -> str | None:
    for j in model.actuated:
        lo, hi = model.limits.get(j, (-math.inf, math.inf))
        if not lo <= q[j] <= hi:
            return f"{j} = {q[j]:.4f} is outside its limits [{lo:g}, {hi:g}]"
    return None


def clearance_violation(sc: Scenario, model: Model, poses: Mapping[str, np.ndarray]) -> str | None:
    floor = sc.objects.region.table_height + sc.scenes.clearance
    for f in model.moving_frames:
        z = float(poses[f][2, 3])
        if z < floor:
            return (f"frame {f} at z = {z:.3f} m is below objects.region.table_height + scenes.clearance "
                    f"= {floor:.3f} m")
    return None


def in_view(cam: CameraSpec, p: np.ndarray) -> np.ndarray:
    """Which camera-frame points (n, 3) lie in the camera's field of view and range."""
    p = np.atleast_2d(p)
    if cam.forward == "x":
        depth, h, v = p[:, 0], p[:, 1], p[:, 2]
    else:
        depth, h, v = p[:, 2], p[:, 0], p[:, 1]
    r = np.linalg.norm(p, axis=1)
    ok = (depth > 0) & (np.abs(np.arctan2(h, depth)) <= cam.fov[0] / 2) \
        & (np.abs(np.arctan2(v, depth)) <= cam.fov[1] / 2)
    return ok & (r >= cam.range[0]) & (r <= cam.range[1])


def point_in_view(cam: CameraSpec, h: float, v: float, r: float) -> np.ndarray:
    """A camera-frame point inside the field of view and range, from three numbers in [0, 1)."""
    ah, av = (h - 0.5) * cam.fov[0], (v - 0.5) * cam.fov[1]
    d = (np.array([1.0, math.tan(ah), math.tan(av)]) if cam.forward == "x"
         else np.array([math.tan(ah), math.tan(av), 1.0]))
    return d / np.linalg.norm(d) * (cam.range[0] + r * (cam.range[1] - cam.range[0]))


def _place_objects(sc: Scenario, rng: np.random.Generator) -> list[Object]:
    o = sc.objects
    out: list[Object] = []
    for label, cls in o.classes.items():
        lo, hi = (cls.count, cls.count) if isinstance(cls.count, int) else cls.count
        n = int(rng.integers(lo, hi + 1))
        for _ in range(n):
            for _try in range(_PLACE_TRIES):
                (x0, x1), (y0, y1) = o.region.x, o.region.y
                c = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), o.region.table_height + cls.radius])
                if all(np.linalg.norm(c[:2] - other.centre[:2]) >= o.min_separation for other in out):
                    out.append(Object(label, cls.radius, c))
                    break
            else:
                _fail("objects", f"cannot place {len(out) + 1} objects at least min_separation = "
                                 f"{o.min_separation:g} m apart in the region x {list(o.region.x)}, "
                                 f"y {list(o.region.y)}: enlarge objects.region or lower "
                                 "objects.min_separation or the class counts")
    return out


class _Failure:
    """The best attempt so far, to explain why no pose/layout worked."""

    def __init__(self) -> None:
        self.stage = -1  # 0 limits/clearance, 1 a camera sees too few objects, 2 no object seen by all
        self.detail = ""
        self.seen = -1

    def note(self, stage: int, detail: str, seen: int = 0) -> None:
        if stage > self.stage or (stage == self.stage and seen > self.seen):
            self.stage, self.detail, self.seen = stage, detail, seen


def _check_pose(sc: Scenario, model: Model, q: dict[str, float], objects: list[Object],
                fail: _Failure) -> bool:
    bad = limit_violation(model, q)
    poses = model.true_poses(q)
    bad = bad or clearance_violation(sc, model, poses)
    if bad:
        fail.note(0, bad)
        return False
    centres = np.array([o.centre for o in objects]).reshape(-1, 3)
    seen = [set(np.flatnonzero(in_view(c, se3.apply(se3.inverse(poses[c.frame]), centres))).tolist())
            for c in sc.cameras]
    counts = [len(x) for x in seen]
    if min(counts) < sc.scenes.min_visible:
        cams = ", ".join(f"{c.name} sees {n}" for c, n in zip(sc.cameras, counts))
        fail.note(1, f"at best {cams} of {len(objects)} objects", min(counts))
        return False
    if objects and not set.intersection(*seen):
        cams = ", ".join(f"{c.name} sees objects {sorted(x)}" for c, x in zip(sc.cameras, seen))
        fail.note(2, f"at best {cams}")
        return False
    for m in sc.markers:  # every point of a marker in view of each camera that must see it
        points = marker_points(m, poses)
        for c in sc.cameras:
            if (not m.cameras or c.name in m.cameras) and not in_view(c, se3.apply(se3.inverse(poses[c.frame]),
                                                                                    points)).all():
                fail.note(1, f"camera {c.name} does not see every point of marker {m.name}")
                return False
    return True


def _visibility_error(sc: Scenario, fail: _Failure, where: str, tried: str, fix: str) -> SchemaError:
    names = " and ".join(c.name for c in sc.cameras)
    both = "both" if len(sc.cameras) == 2 else "all"
    if fail.stage == 2:
        return SchemaError(where, f"no object is seen by {both} cameras ({names}) in any of {tried} "
                                  f"({fail.detail}): their fields of view do not overlap on the objects; {fix}")
    if fail.stage == 1:
        return SchemaError(where, f"impossible visibility: in none of {tried} does every camera see at "
                                  f"least scenes.min_visible = {sc.scenes.min_visible} objects ({fail.detail}); {fix}")
    return SchemaError(where, f"impossible visibility: all of {tried} violate the robot's limits "
                              f"(e.g. {fail.detail}); {fix}")


def plan_scenes(sc: Scenario, model: Model, rng: np.random.Generator,
                progress: Progress | None, layouts: Sequence[Sequence[Object]] | None = None) -> list[Scene]:
    """The scenes of ``scenes:`` (explicit poses, or sampled around the groups' centres), each with an
    object layout that every camera sees from every pose; ``progress('plan', done, total)`` per scene.
    ``layouts`` (explicit scenes only, one per scene: e.g. a plan's object placements) replace the
    random layouts; every pose must see enough of them."""
    if layouts is not None:
        return _given_layouts(sc, model, layouts, progress)
    scenes = (_explicit_scenes if sc.scenes.explicit is not None else _sampled_scenes)(sc, model, rng, progress)
    _add_twins(sc, scenes)
    return scenes


def hard_rng(sc: Scenario, scene: int, part: int) -> np.random.Generator:
    """The random stream of a scene's persistent detector failures (part 0: planning, 1: rendering),
    apart from the clean run's streams."""
    return np.random.default_rng([sc.seed, 3 + part, scene])


def table_direction(rng: np.random.Generator) -> np.ndarray:
    a = rng.uniform(0.0, 2.0 * math.pi)
    return np.array([math.cos(a), math.sin(a), 0.0])


def _add_twins(sc: Scenario, scenes: list[Scene]) -> None:
    """detector.twins: a second object of the class of the scene's first object, ``distance`` from it
    (and the checks of detector.bumps, which name a scene's objects and poses)."""
    for i, bump in enumerate(sc.detector.bumps):
        scene = scenes[bump.scene]
        if bump.object >= len(scene.objects):
            _fail(f"detector.bumps[{i}].object", f"scene {bump.scene} has {len(scene.objects)} objects")
        if bump.pose >= len(scene.poses):
            _fail(f"detector.bumps[{i}].pose", f"scene {bump.scene} has {len(scene.poses)} poses")
    rngs: dict[int, np.random.Generator] = {}
    for i, twin in enumerate(sc.detector.twins):
        scene = scenes[twin.scene]
        if not scene.objects:
            _fail(f"detector.twins[{i}].scene", f"scene {twin.scene} has no object to give a twin")
        first = scene.objects[0]
        if scene.drawn is None:
            scene.drawn = len(scene.objects)
        rng = rngs.setdefault(scene.index, hard_rng(sc, scene.index, 0))
        centre = first.centre + twin.distance * table_direction(rng)
        scene.objects.append(Object(first.label, first.radius, centre))


def _explicit_scenes(sc: Scenario, model: Model, rng: np.random.Generator,
                     progress: Progress | None) -> list[Scene]:
    """The given poses of each scene, with object layouts drawn until every pose sees enough of them."""
    s = sc.scenes
    assert s.explicit is not None
    scenes: list[Scene] = []
    for i, spec in enumerate(s.explicit):
        where = f"scenes.explicit[{i}]"
        poses = [_resolve_pose(sc, model, p, f"{where}.poses[{k}]") for k, p in enumerate(spec.poses)]
        for k, q in enumerate(poses):
            bad = limit_violation(model, q) or clearance_violation(sc, model, model.true_poses(q))
            if bad:
                _fail(f"{where}.poses[{k}]", f"{bad}: change the pose")
        fail = _Failure()
        for _try in range(s.max_tries):
            objects = _place_objects(sc, rng)
            failing = [k for k, q in enumerate(poses) if not _check_pose(sc, model, q, objects, fail)]
            if not failing:
                break
        else:
            raise _visibility_error(
                sc, fail, f"scene {i} ({where}.poses[{failing[0]}])",
                f"scenes.max_tries = {s.max_tries} random object layouts",
                "change the pose so that every camera looks at objects.region, or move the region")
        scenes.append(Scene(i, spec.group, where, objects, poses))
        if progress is not None:
            progress("plan", i + 1, len(s.explicit))
    return scenes


def _given_layouts(sc: Scenario, model: Model, layouts: Sequence[Sequence[Object]],
                   progress: Progress | None) -> list[Scene]:
    """The explicit scenes with the given object layouts (no random placement, no twins)."""
    s = sc.scenes
    assert s.explicit is not None and len(layouts) == len(s.explicit)
    scenes: list[Scene] = []
    for i, (spec, objects) in enumerate(zip(s.explicit, layouts)):
        where = f"scenes.explicit[{i}]"
        poses = [_resolve_pose(sc, model, p, f"{where}.poses[{k}]") for k, p in enumerate(spec.poses)]
        placed = [Object(o.label, o.radius, np.array(o.centre, dtype=float)) for o in objects]
        for k, q in enumerate(poses):
            fail = _Failure()
            if not _check_pose(sc, model, q, placed, fail):
                _fail(f"{where}.poses[{k}]", f"the given object layout does not fit this pose: {fail.detail}")
        scenes.append(Scene(i, spec.group, where, placed, poses))
        if progress is not None:
            progress("plan", i + 1, len(s.explicit))
    return scenes


def _sampled_scenes(sc: Scenario, model: Model, rng: np.random.Generator,
                    progress: Progress | None) -> list[Scene]:
    """``scenes.sample.count`` scenes, taking the groups in turn."""
    sample = sc.scenes.sample
    assert sample is not None
    groups = list(sample.groups.items())
    centres = {}
    for name, g in groups:
        centres[name] = _resolve_pose(sc, model, g.centre, f"scenes.sample.groups.{name}.centre")
        if isinstance(g.spread, dict):
            for j in g.spread:
                if j not in model.actuated:
                    _fail(f"scenes.sample.groups.{name}.spread.{j}",
                          f"{j!r} is not an actuated joint{did_you_mean(j, model.actuated)}")
    scenes: list[Scene] = []
    for i in range(sample.count):
        name, g = groups[i % len(groups)]
        scenes.append(_sampled_scene(sc, model, rng, i, name, g, centres[name]))
        if progress is not None:
            progress("plan", i + 1, sample.count)
    return scenes


def _sampled_scene(sc: Scenario, model: Model, rng: np.random.Generator, i: int, name: str, g: GroupSpec,
                   centre_q: dict[str, float]) -> Scene:
    """Scene ``i`` of group ``name``: poses drawn uniformly within the group's spread of its centre, for
    up to ``_LAYOUT_TRIES`` object layouts, until every pose sees the layout."""
    s = sc.scenes
    sample = s.sample
    assert sample is not None
    where = f"scenes.sample.groups.{name}"
    lo, hi = (sample.poses, sample.poses) if isinstance(sample.poses, int) else sample.poses
    n_poses = int(rng.integers(lo, hi + 1))
    spread = np.array([g.spread.get(j, 0.0) if isinstance(g.spread, dict) else g.spread
                       for j in model.actuated])
    centre = np.array([centre_q[j] for j in model.actuated])
    fail = _Failure()
    for _layout in range(_LAYOUT_TRIES):
        objects = _place_objects(sc, rng)
        found: list[dict[str, float]] = []
        for _k in range(n_poses):
            for _try in range(s.max_tries):
                q = dict(zip(model.actuated, (centre + rng.uniform(-1.0, 1.0, len(centre)) * spread).tolist()))
                if _check_pose(sc, model, q, objects, fail):
                    found.append(q)
                    break
            else:
                break
        if len(found) == n_poses:
            break
    else:
        raise _visibility_error(
            sc, fail, f"scene {i} ({where})",
            f"scenes.max_tries = {s.max_tries} arm configurations sampled for each of {_LAYOUT_TRIES} "
            "object layouts",
            f"move {where}.centre so that every camera looks at objects.region, change its spread, "
            "lower scenes.min_visible, or move objects.region")
    return Scene(i, name, where, objects, found)


def schedule(sc: Scenario, scenes: list[Scene]) -> None:
    """Lay the scenes out in time: holds of `duration`, moves of `move_time`, and between scenes a gap
    (no detections) of 2·scene_gap + move_time, in which the arm moves to the next scene's first pose."""
    s = sc.scenes
    t = sc.start_time
    for scene in scenes:
        scene.start = t
        scene.holds = []
        for _q in scene.poses:
            scene.holds.append((t, t + s.duration))
            t += s.duration + s.move_time
        t = scene.end + 2.0 * sc.output.scene_gap + s.move_time
