"""Rendering scenes into one bag: joint states, /tf, and the detector's noisy, failing detections."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from fg_calib import se3
from fg_calib.bags import BagWriter
from fg_calib.camera_model import full_distortion, optical_rotation, project
from fg_calib.sim.model import Model, marker_chain, marker_points
from fg_calib.sim.plan import Object, Scene, hard_rng, in_view, point_in_view, table_direction
from fg_calib.sim.scenario import CameraSpec, MarkerSpec, Scenario, StereoSpec

# (stamp, order, index, payload): sorted into record-time order before writing; order 0 /tf_static,
# 1 /joint_states, 2 /tf, 3 + c camera c's detections, 3 + (cameras) + c a monocular camera c's CameraInfo
_Event = tuple[float, int, int, Any]
# per camera: the objects' centres in the camera frame per view, the visible ones, the per-view biases,
# the per-view static stereo normals (None without noise.static_share)
_Views = tuple[list[np.ndarray], list[np.ndarray], np.ndarray, np.ndarray | None]


def _blend(a: Mapping[str, float], b: Mapping[str, float], u: float) -> dict[str, float]:
    u = min(max(u, 0.0), 1.0)
    w = u * u * (3.0 - 2.0 * u)  # smoothstep: starts and stops at rest
    return {j: a[j] + w * (b[j] - a[j]) for j in a}


def _true_q(scenes: list[Scene], t: float, move_time: float) -> dict[str, float]:
    """True joint angles at time t: holds, moves between poses, and moves across gaps between scenes."""
    for k, scene in enumerate(scenes):
        if t > scene.end:
            continue
        if t < scene.start and k > 0:
            prev = scenes[k - 1]
            mid = 0.5 * (prev.end + scene.start)
            return _blend(prev.poses[-1], scene.poses[0], (t - mid) / move_time + 0.5)
        for i, (a, b) in enumerate(scene.holds):
            if t <= b:
                if t >= a or i == 0:
                    return scene.poses[i]
                return _blend(scene.poses[i - 1], scene.poses[i], (t - scene.holds[i - 1][1]) / move_time)
    return scenes[-1].poses[-1]


def _camera_view(scene: Scene, t: float, chain: list[str], settle: float) -> int | None:
    """Pose index whose view the camera has at time t, or None while its chain moves (motion blur)."""
    def changes(k: int) -> bool:
        return any(scene.poses[k][j] != scene.poses[k + 1][j] for j in chain)

    last = len(scene.poses) - 1
    for k, (a, b) in enumerate(scene.holds):
        if a <= t <= b:
            if (k > 0 and changes(k - 1) and t < a + settle) or (k < last and changes(k) and t > b - settle):
                return None
            return k
        if k < last and b < t < scene.holds[k + 1][0]:
            return None if changes(k) else k
    return None


def _ray_basis(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(u, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(u, e1)


@dataclass
class Counts:
    """What :func:`render_scenes` wrote so far (summed over the bags of one simulation)."""

    detections: dict[str, int]
    false_positives: dict[str, int]
    messages: int = 0


def _scene_rng(sc: Scenario, scene: Scene, part: int) -> np.random.Generator:
    """The random stream of one scene (part 0: inside it, 1: the gap after it).

    Streams are per scene, not per bag, so the same scenes give the same noise whether they are
    written as one bag per scene or all in one bag.
    """
    return np.random.default_rng([sc.seed, 1 + part, scene.index])


def _joint_samples(sc: Scenario, model: Model, scenes: list[Scene], start: float, stop: float,
                   rng: np.random.Generator, inclusive: bool, events: list[_Event]) -> None:
    """/joint_states (reported = true − δ + encoder noise) and /tf from the NOMINAL model."""
    tree = model.tree
    movable = [j for j in tree.joints.values() if j.movable]
    n = int(math.floor((stop - start) * sc.joint_rate + 1e-9)) + (1 if inclusive else 0)
    if not inclusive and start + (n - 1) / sc.joint_rate >= stop - 1e-9:
        n -= 1
    noise = rng.standard_normal((max(n, 0), len(model.actuated))) * sc.noise.joint_sigma
    step = sc.noise.joint_step
    for i in range(max(n, 0)):
        t = start + i / sc.joint_rate
        rep = model.reported(_true_q(scenes, t - sc.detector.joint_lag, sc.scenes.move_time))
        q_rep = {j: rep[j] + float(noise[i, c]) for c, j in enumerate(model.actuated)}
        if step > 0:  # the encoder's ticks: what it reports is a whole number of steps
            q_rep = {j: step * round(v / step) for j, v in q_rep.items()}
        values = np.array([q_rep[j] for j in model.actuated], dtype=np.float64)
        events.append((t, 1, len(events), values))
        if movable:
            events.append((t, 2, len(events), [(j.parent, j.child, j.origin @ j.motion(tree.position(j, q_rep)))
                                               for j in movable]))


def _scene_views(sc: Scenario, model: Model, scene: Scene, rng: np.random.Generator,
                 view_sigma: list[float], share: list[float]) -> tuple[dict[int, _Views], _Hard | None]:
    """What each camera sees in each view (true kinematics), the per-view detector bias and static
    stereo normals, and the scene's persistent failures (None without any)."""
    objects = scene.objects if scene.drawn is None else scene.objects[:scene.drawn]
    centres = np.array([o.centre for o in objects]).reshape(-1, 3)
    link_poses = [model.true_poses(q) for q in scene.poses]
    views: dict[int, _Views] = {}
    n_views = [len(scene.poses) if model.chains[c] else 1 for c in range(len(sc.cameras))]  # still: 1 a scene
    for c, cam in enumerate(sc.cameras):
        local = [se3.apply(se3.inverse(link_poses[v][cam.frame]), centres) for v in range(n_views[c])]
        visible = [np.flatnonzero(in_view(cam, p) & in_image(cam, p)) for p in local]
        bias = rng.standard_normal((n_views[c], len(objects), 3)) * view_sigma[c]
        # drawn only with a static share, so that scenarios without one keep their random stream
        static = rng.standard_normal((n_views[c], len(objects), 3)) if share[c] > 0 else None
        views[c] = (local, visible, bias, static)
    hard = _hard_effects(sc, model, scene, link_poses, n_views) if sc.detector.persistent else None
    return views, hard


def theta(cam: CameraSpec) -> np.ndarray:
    """A monocular camera's intrinsics θ = (fx, fy, cx, cy, D...) (camera_model's order)."""
    m = cam.monocular
    assert m is not None
    return np.array([*cam.pinhole, *full_distortion(m.distortion_model, m.distortion)])


def pixels(cam: CameraSpec, p: np.ndarray) -> np.ndarray:
    """A monocular camera's pixels (n, 2) of camera-frame points (n, 3): its frame is optical for forward z, a
    REP 103 body frame for forward x."""
    assert cam.monocular is not None
    rot = optical_rotation("", cam.forward == "z")
    return project(np.atleast_2d(p) @ rot.T, theta(cam), cam.monocular.distortion_model)[0]


def in_image(cam: CameraSpec, p: np.ndarray) -> np.ndarray:
    """Which camera-frame points (n, 3) a monocular camera images inside its width x height (all for a 3-D one)."""
    p = np.atleast_2d(p)
    if cam.monocular is None or not len(p):
        return np.ones(len(p), dtype=bool)
    uv = pixels(cam, p)
    m = cam.monocular
    return (uv[:, 0] >= 0) & (uv[:, 0] <= m.width - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= m.height - 1)


@dataclass
class _Hard:
    """One scene's persistent detector failures (detector.phantoms, twins, bumps, camera_bias), with
    their own random stream so that the scene's other detections are those of the clean run."""

    rng: np.random.Generator
    # per camera: extra sources (twins, phantoms) with their camera-frame centre per view
    extras: dict[int, list[tuple[Object, list[np.ndarray]]]]
    # bumped object, time it moves, per camera its camera-frame centre per view afterwards
    bumps: list[tuple[int, float, dict[int, list[np.ndarray]]]]
    bias: dict[int, np.ndarray]  # per camera: a camera-frame shift of its every detection

    def moved(self, c: int, obj: int, view: int, t: float) -> np.ndarray | None:
        out = None
        for o, t0, local in self.bumps:
            if o == obj and t >= t0:
                out = local[c][view]
        return out


def _phantom_place(sc: Scenario, scene: Scene, label: str, rng: np.random.Generator,
                   seen: Callable[[np.ndarray], bool]) -> Object:
    """A table point away from the scene's objects (so that it is not confused with one of them) that
    ``seen`` accepts (its cameras see it); the last one drawn if none is."""
    o = sc.objects
    radius = o.classes[label].radius if label in o.classes else next(iter(o.classes.values())).radius
    far = max(o.min_separation, 0.1)
    c = np.zeros(3)
    for _try in range(500):
        (x0, x1), (y0, y1) = o.region.x, o.region.y
        c = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), o.region.table_height + radius])
        if all(np.linalg.norm(c[:2] - other.centre[:2]) >= far for other in scene.objects) and seen(c):
            break
    return Object(label, radius, c)


def _hard_effects(sc: Scenario, model: Model, scene: Scene, link_poses: list[dict[str, np.ndarray]],
                  n_views: list[int]) -> _Hard:
    det = sc.detector
    rng = hard_rng(sc, scene.index, 1)
    names = [c.name for c in sc.cameras]

    def local(c: int, centre: np.ndarray) -> list[np.ndarray]:
        frame = sc.cameras[c].frame
        return [se3.apply(se3.inverse(link_poses[v][frame]), centre) for v in range(n_views[c])]

    extras: dict[int, list[tuple[Object, list[np.ndarray]]]] = {c: [] for c in range(len(names))}
    for twin in scene.objects[len(scene.objects) if scene.drawn is None else scene.drawn:]:
        for c in extras:
            extras[c].append((twin, local(c, twin.centre)))
    for ph in det.phantoms:
        if ph.scene != scene.index:
            continue
        away = table_direction(rng) * ph.separation
        cams = [names.index(cam) for cam in ph.cameras]

        def seen(centre: np.ndarray, cams: list[int] = cams, away: np.ndarray = away) -> bool:
            return all(in_view(sc.cameras[c], p)[0] for k, c in enumerate(cams)
                       for p in local(c, centre + (away if k else 0.0)))

        obj = _phantom_place(sc, scene, ph.label or next(iter(sc.objects.classes)), rng, seen)
        for k, cam in enumerate(ph.cameras):
            ghost = Object(obj.label, obj.radius, obj.centre + (away if k else 0.0))
            extras[names.index(cam)].append((ghost, local(names.index(cam), ghost.centre)))
    bumps = []
    for b in det.bumps:
        if b.scene == scene.index:
            a, e = scene.holds[b.pose]
            centre = scene.objects[b.object].centre + b.distance * table_direction(rng)
            bumps.append((b.object, 0.5 * (a + e), {c: local(c, centre) for c in extras}))
    bias = {}
    for cb in det.camera_bias:
        if cb.scene == scene.index:
            u = rng.standard_normal(3)
            bias[names.index(cb.camera)] = cb.bias * u / np.linalg.norm(u)
    return _Hard(rng, extras, bumps, bias)


def _detection(sc: Scenario, obj: Object, p: np.ndarray, bias: np.ndarray, st: StereoSpec,
               labels_all: list[str], rng: np.random.Generator,
               static: tuple[np.ndarray, float] | None = None) -> tuple[str, np.ndarray, float] | None:
    """One visible object's detection (label, camera-frame position, score), or None when dropped.

    ``static``: the view's static stereo normals and their share s of the variance; the frame's own
    normals then carry 1 − s of it, so a frame's noise keeps the stereo covariance of ``st``.
    """
    det = sc.detector
    u_drop, u_flip, u_pick, u_score = rng.random(4)
    g = rng.standard_normal(3)
    if static is not None:
        g = math.sqrt(1.0 - static[1]) * g + math.sqrt(static[1]) * static[0]
    if u_drop < det.drop:
        return None
    r = float(np.linalg.norm(p))
    u = p / r
    e1, e2 = _ray_basis(u)
    # the range noise grows with the distance of the point the camera measures: the surface facing it
    # (as the model's noise, noise_model.frame_variances at the measured range), not the object's centre
    rs = r - obj.radius if det.surface else r
    z = (p - obj.radius * u if det.surface else p) + bias \
        + st.sigma_lateral * (g[0] * e1 + g[1] * e2) + (st.range_a + st.range_b * rs * rs) * g[2] * u
    label = obj.label
    others = [x for x in labels_all if x != label]
    if u_flip < det.label_flip and others:
        label = others[min(int(u_pick * len(others)), len(others) - 1)]
    return label, z, 0.6 + 0.39 * float(u_score)


def _frames(sc: Scenario, model: Model, scene: Scene, c: int,
            cam: CameraSpec) -> Iterator[tuple[int, float, int | None]]:
    """Camera ``c``'s frames during ``scene``: (frame index, time s, the pose index it sees, or None while
    its chain moves). The cameras are not synchronised: camera c starts (c + 1) / (rate · (cameras + 1))
    after the scene."""
    phase = (c + 1) / (cam.rate * (len(sc.cameras) + 1))
    frames = int(math.floor((scene.end - scene.start - phase) * cam.rate + 1e-9)) + 1
    for f in range(frames):
        t = scene.start + phase + f / cam.rate
        yield f, t, _camera_view(scene, t, model.chains[c], sc.scenes.settle) if model.chains[c] else 0


def _camera_frames(sc: Scenario, model: Model, scene: Scene, c: int, cam: CameraSpec, views: _Views,
                   st: StereoSpec, labels_all: list[str], rng: np.random.Generator, counts: Counts,
                   events: list[_Event], hard: _Hard | None = None, markers: list[_MarkerView] | None = None) -> None:
    """Camera ``c``'s detection messages during ``scene``: the visible objects' detections per frame,
    then one false-positive draw, then (from their own stream) the persistent failures' detections."""
    det = sc.detector
    share = sc.camera_static_share(c)
    for f, t, view in _frames(sc, model, scene, c, cam):
        lab: list[str] = []
        pos: list[np.ndarray] = []
        score: list[float] = []
        if view is not None:
            local, visible, bias, static = views
            for o in visible[view]:
                p = local[view][o] if hard is None else hard.moved(c, int(o), view, t)
                p = local[view][o] if p is None else p
                found = _detection(sc, scene.objects[o], p, bias[view, o], st, labels_all, rng,
                                   None if static is None else (static[view, o], share))
                if found is None or (p is not local[view][o] and not in_view(cam, p)[0]):
                    continue  # (a bumped object out of view still takes its draws: the stream stays aligned)
                lab.append(found[0])
                pos.append(found[1] if hard is None else found[1] + hard.bias.get(c, 0.0))
                score.append(found[2])
            u_fp, h, v, rr, pick, s_fp = rng.random(6)
            if u_fp < det.false_positive:
                pos.append(point_in_view(cam, h, v, rr))
                lab.append(labels_all[min(int(pick * len(labels_all)), len(labels_all) - 1)])
                score.append(0.3 + 0.3 * float(s_fp))
                counts.false_positives[cam.name] += 1
            for obj, where in [] if hard is None else hard.extras[c]:
                assert hard is not None
                if in_view(cam, where[view])[0]:
                    found = _detection(sc, obj, where[view], np.zeros(3), st, labels_all, hard.rng)
                    if found is not None:
                        lab.append(found[0])
                        pos.append(found[1] + hard.bias.get(c, 0.0))
                        score.append(found[2])
        for label, z, sc_ in _marker_detections(sc, scene, cam, t, markers, st) if markers else ():
            lab.append(label)
            pos.append(z)
            score.append(sc_)
        counts.detections[cam.name] += len(lab)
        arr = np.array(pos, dtype=np.float64).reshape(-1, 3)
        sarr = np.array(score, dtype=np.float64)
        # the detector publishes every frame, an empty array when it sees nothing
        events.append((t, 3 + c, f, (lab, arr, sarr)))


@dataclass
class _MarkerView:
    """One marker as one camera sees it in a scene: the joints whose motion blurs it (the camera's and
    the marker's), its points in the camera frame per pose, the per-view biases, its own random stream
    (so that adding markers leaves the objects' detections as they were)."""

    marker: MarkerSpec
    chain: list[str]
    local: list[np.ndarray]  # per pose (points, 3), camera frame, true kinematics
    bias: np.ndarray  # (poses, points, 3) m
    rng: np.random.Generator


def _marker_views(sc: Scenario, model: Model, scene: Scene, c: int, view_sigma: float) -> list[_MarkerView]:
    cam = sc.cameras[c]
    rng = np.random.default_rng([sc.seed, 7, scene.index, c])
    out = []
    link_poses = [model.true_poses(q) for q in scene.poses]
    for m in sc.markers:
        if m.cameras and cam.name not in m.cameras:
            continue
        local = [se3.apply(se3.inverse(lp[cam.frame]), marker_points(m, lp)) for lp in link_poses]
        bias = rng.standard_normal((len(scene.poses), len(m.labelled_points), 3)) * view_sigma
        chain = sorted(set(model.chains[c]) | set(marker_chain(model, m)))
        out.append(_MarkerView(m, chain, local, bias, rng))
    return out


def _marker_detections(sc: Scenario, scene: Scene, cam: CameraSpec, t: float, markers: list[_MarkerView],
                       st: StereoSpec) -> list[tuple[str, np.ndarray, float]]:
    """The markers' detections in one frame at ``t``: every point in view while neither the camera nor
    the marker moves (the view is the current hold's, as for the objects)."""
    out = []
    for mv in markers:
        k = _camera_view(scene, t, mv.chain, sc.scenes.settle) if mv.chain else 0
        if k is None:
            continue
        for i, pt in enumerate(mv.marker.labelled_points):
            p = mv.local[k][i]
            found = _detection(sc, Object(pt.label, 0.0, np.zeros(3)), p, mv.bias[k, i], st, [pt.label], mv.rng)
            if found is not None and in_view(cam, p)[0]:
                out.append(found)
    return out


def _marker_pixels(sc: Scenario, scene: Scene, cam: CameraSpec, t: float,
                   markers: list[_MarkerView]) -> list[tuple[str, np.ndarray, float]]:
    """A monocular camera's marker detections in one frame at ``t``: every point in view and inside the
    image, projected, plus its view's pixel bias and per-frame pixel noise (drops as for the objects)."""
    mono = cam.monocular
    assert mono is not None
    out = []
    for mv in markers:
        k = _camera_view(scene, t, mv.chain, sc.scenes.settle) if mv.chain else 0
        if k is None:
            continue
        seen = in_view(cam, mv.local[k]) & in_image(cam, mv.local[k])
        uv = pixels(cam, mv.local[k])
        for i, pt in enumerate(mv.marker.labelled_points):
            u_drop, u_score = mv.rng.random(2)
            g = mv.rng.standard_normal(2)  # drawn for every point: the stream does not depend on what is seen
            if u_drop >= sc.detector.drop and seen[i]:
                out.append((pt.label, uv[i] + mv.bias[k, i, :2] + mono.pixel_sigma * g, 0.6 + 0.39 * float(u_score)))
    return out


def _pixel_frames(sc: Scenario, model: Model, scene: Scene, c: int, cam: CameraSpec, views: _Views,
                  labels_all: list[str], rng: np.random.Generator, counts: Counts, events: list[_Event],
                  markers: list[_MarkerView] | None = None) -> None:
    """A monocular camera's Detection2DArray messages during ``scene``: per frame each visible object's
    projected centre plus the view's pixel bias and per-frame pixel noise (drop, label flip and false
    positives as for a 3-D camera; the persistent failures are not simulated for 2-D cameras), then the
    markers' projected points (their own random stream)."""
    det, mono = sc.detector, cam.monocular
    assert mono is not None
    local, visible, bias, _static = views
    uv_true = [pixels(cam, p) for p in local]
    for f, t, view in _frames(sc, model, scene, c, cam):
        lab: list[str] = []
        pos: list[np.ndarray] = []
        score: list[float] = []
        if view is not None:
            for o in visible[view]:
                u_drop, u_flip, u_pick, u_score = rng.random(4)
                g = rng.standard_normal(2)
                if u_drop < det.drop:
                    continue
                label = scene.objects[o].label
                others = [x for x in labels_all if x != label]
                if u_flip < det.label_flip and others:
                    label = others[min(int(u_pick * len(others)), len(others) - 1)]
                lab.append(label)
                pos.append(uv_true[view][o] + bias[view, o, :2] + mono.pixel_sigma * g)
                score.append(0.6 + 0.39 * float(u_score))
            u_fp, h, v, rr, pick, s_fp = rng.random(6)
            if u_fp < det.false_positive:
                pos.append(pixels(cam, point_in_view(cam, h, v, rr))[0])
                lab.append(labels_all[min(int(pick * len(labels_all)), len(labels_all) - 1)])
                score.append(0.3 + 0.3 * float(s_fp))
                counts.false_positives[cam.name] += 1
        for label, uv, sc_ in _marker_pixels(sc, scene, cam, t, markers) if markers else ():
            lab.append(label)
            pos.append(uv)
            score.append(sc_)
        counts.detections[cam.name] += len(lab)
        events.append((t, 3 + c, f, (lab, np.array(pos, dtype=np.float64).reshape(-1, 2),
                                     np.array(score, dtype=np.float64))))


def _write_events(sc: Scenario, model: Model, events: list[_Event], writer: BagWriter) -> None:
    """Write the messages in record-time order."""
    events.sort(key=lambda e: (e[0], e[1], e[2]))
    for t, kind, _i, payload in events:
        if kind == 0:
            writer.write_tf(t, payload, static=True)
        elif kind == 1:
            writer.write_joint_state(t, model.actuated, payload, topic=sc.joint_topic)
        elif kind == 2:
            writer.write_tf(t, payload, static=False)
        elif kind >= 3 + len(sc.cameras):
            cam = sc.cameras[kind - 3 - len(sc.cameras)]
            _write_camera_info(writer, cam, t)
        else:
            cam = sc.cameras[kind - 3]
            if cam.monocular is not None:
                writer.write_pixel_detections(cam.topic, t, cam.frame, *payload)
            else:
                writer.write_detections(cam.topic, t, cam.frame, *payload)


def _write_camera_info(writer: BagWriter, cam: CameraSpec, t: float) -> None:
    m = cam.monocular
    assert m is not None and cam.camera_info_topic is not None
    fx, fy, cx, cy = cam.pinhole
    writer.write_camera_info(cam.camera_info_topic, t, cam.frame, m.width, m.height, m.distortion_model,
                             full_distortion(m.distortion_model, m.distortion),
                             np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]))


def render_scenes(sc: Scenario, model: Model, scenes: list[Scene], writer: BagWriter, counts: Counts,
                  progress: Callable[[int, int], None] | None = None) -> None:
    """Write consecutive scenes (one, or all of them for a single bag) into ``writer``; ``progress(done,
    total)`` after each scene is rendered (the bag is written after the last).

    Each scene is rendered on its own time grid (anchored at its start) from its own random stream:
    encoder noise of every joint sample; per camera the view biases (then, with a static share, the
    views' static stereo normals); per camera and frame the
    detector's draws (per visible object: drop, flip, label, score, 3 noise normals; then one
    false-positive draw). Between scenes of one bag the joint states go on (no detections).
    """
    tree = model.tree
    noise = [sc.camera_noise(c) for c in range(len(sc.cameras))]  # (stereo, view sigma) per camera
    # a monocular camera's view bias is in px (its own pixel_view_sigma)
    view_sigma = [n[1] if cam.monocular is None else cam.monocular.pixel_view_sigma
                  for n, cam in zip(noise, sc.cameras)]
    fixed = [(j.parent, j.child, j.origin) for j in tree.joints.values() if not j.movable]
    labels_all = list(sc.objects.classes) + [d for d in sc.detector.distractors if d not in sc.objects.classes]
    events: list[_Event] = [(scenes[0].start, 0, 0, fixed)]  # /tf_static, latched, once
    for k, scene in enumerate(scenes):
        rng = _scene_rng(sc, scene, 0)
        _joint_samples(sc, model, scenes, scene.start, scene.end, rng, True, events)
        views, hard = _scene_views(sc, model, scene, rng, view_sigma,
                                   [sc.camera_static_share(c) for c in range(len(sc.cameras))])
        for c, cam in enumerate(sc.cameras):
            markers = _marker_views(sc, model, scene, c, view_sigma[c]) if sc.markers else None
            if cam.monocular is not None:
                events.append((scene.start, 3 + len(sc.cameras) + c, 0, None))
                _pixel_frames(sc, model, scene, c, cam, views[c], labels_all, rng, counts, events, markers)
                continue
            _camera_frames(sc, model, scene, c, cam, views[c], noise[c][0], labels_all, rng, counts, events, hard,
                           markers)
        if k + 1 < len(scenes):  # the gap to the next scene of this bag: joint states only
            _joint_samples(sc, model, scenes, scene.end + 1.0 / sc.joint_rate, scenes[k + 1].start,
                           _scene_rng(sc, scene, 1), False, events)
        if progress is not None:
            progress(k + 1, len(scenes))
    _write_events(sc, model, events, writer)
    counts.messages += len(events)
