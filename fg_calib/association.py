"""Cluster views into landmarks: one per physical object per scene, seen by at least two cameras.

Under the nominal model every view implies an object centre in the base frame. Views of one scene
are merged closest-first (complete linkage: every pair inside a landmark within ``gate``), never
merging two views of the same still camera segment (those are different objects) and, with
``labels: strict``, never across classes. This generalises the thesis's "closest pair" rule to any
number of cameras and arm poses.

After a first solve, :func:`outlying_views` and :func:`without_views` take out what the robust kernel
only bounds (a wrong match, a biased camera in one scene), naming each view (pipeline.calibrate).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from fg_calib import se3
from fg_calib.config import LandmarkConfig
from fg_calib.errors import DataError
from fg_calib.observations import CameraChain, Dataset, View, view_point_base
from fg_calib.rays import MIN_PARALLAX, MIN_RANGE, Ray, pair_distances, scene_rays, triangulate_views
from fg_calib.robot import NO_OFFSETS, KinematicTree


@dataclass(frozen=True)
class Landmark:
    index: int
    scene: int
    label: str  # majority label of its views (weighted by frames)
    views: tuple[int, ...]  # indices into Dataset.views
    initial: np.ndarray  # (3,) m, base frame, under the nominal model
    # free: a point of one scene (its own variable); fixed / attached: one point of the config landmark
    # ``target`` (landmarks[].name) in one scene, ``point`` its position in the target's frame (m)
    kind: str = "free"
    target: str | None = None
    point: np.ndarray | None = None


@dataclass(frozen=True)
class Association:
    landmarks: list[Landmark]  # the free objects (association by the gate)
    dropped: Counter[str]
    # the points of fixed and attached landmarks, one per (landmark, point label, scene), associated by
    # label (index: position in this list); one camera suffices
    targets: list[Landmark] = field(default_factory=list)

    def observations(self) -> list[tuple[int, int]]:
        """(landmark index, view index) pairs: one factor each."""
        return [(lm.index, v) for lm in self.landmarks for v in lm.views]


def class_radius(label: str, surface_offset: float | str, classes: Mapping[str, object]) -> float:
    """The configured surface offset for a class (m): per-class radius if given, else the global one."""
    spec = classes.get(label)
    radius = getattr(spec, "radius", None)
    if radius is not None:
        return float(radius)
    return float(surface_offset) if not isinstance(surface_offset, str) else 0.0


def cluster_views(points: np.ndarray, views: Sequence[View], gate: float, strict: bool) -> list[list[int]]:
    """Group one scene's views (their object centres ``points``) into objects, closest pairs first: all
    members within ``gate`` of each other, one view per camera still segment, and with ``strict`` one
    label. The association rule itself, apart from the robot model that places the points."""
    d = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=2)
    return cluster_by_distance(d, views, gate, strict)


def cluster_by_distance(d: np.ndarray, views: Sequence[View], gate: float, strict: bool) -> list[list[int]]:
    """:func:`cluster_views` on a symmetric matrix ``d`` of pairwise distances (m, or a Mahalanobis
    distance with ``gate`` in the same unit)."""
    n = len(views)
    cluster = list(range(n))
    members: dict[int, list[int]] = {i: [i] for i in range(n)}
    pairs = sorted((d[i, j], i, j) for i in range(n) for j in range(i + 1, n) if d[i, j] <= gate)
    for _, i, j in pairs:
        a, b = cluster[i], cluster[j]
        if a == b:
            continue
        ma, mb = members[a], members[b]
        segs_a = {(views[k].camera, views[k].segment) for k in ma}
        if any((views[k].camera, views[k].segment) in segs_a for k in mb):
            continue
        if strict and views[ma[0]].label != views[mb[0]].label:
            continue
        if d[np.ix_(ma, mb)].max() > gate:
            continue
        for k in mb:
            cluster[k] = a
        ma.extend(mb)
        del members[b]
    return list(members.values())


def views_by_scene(data: Dataset) -> list[tuple[int, list[int]]]:
    """(scene, indices of its free views in ``data.views``) in scene order: landmarks never span scenes.
    Views of a fixed or attached landmark (``View.landmark``) are associated by label (:func:`targets`)."""
    by_scene: dict[int, list[int]] = {}
    for i, v in enumerate(data.views):
        if v.landmark is None:
            by_scene.setdefault(v.scene, []).append(i)
    return sorted(by_scene.items())


def target_radius(label: str, classes: Mapping[str, object]) -> float:
    """A target point's surface offset (m): the class radius ``objects.classes`` gives its label, else 0
    (a marker corner or an LED is measured where it is; the global surface_offset is for objects)."""
    radius = getattr(classes.get(label), "radius", None)
    return float(radius) if radius is not None else 0.0


def targets(data: Dataset, tree: KinematicTree, landmarks: Sequence[LandmarkConfig],
            classes: Mapping[str, object]) -> list[Landmark]:
    """The views of fixed and attached landmarks grouped by (landmark, point label, scene), in config
    order, then label, then scene; ``initial`` the views' mean point under ``tree`` (base frame, m).
    ``landmarks``: the config's ``landmarks`` (LandmarkConfig)."""
    groups: dict[tuple[str, str, int], list[int]] = {}
    for i, v in enumerate(data.views):
        if v.landmark is not None:
            groups.setdefault((v.landmark, v.label, v.scene), []).append(i)
    order = {lm.name: k for k, lm in enumerate(landmarks)}
    configs = {lm.name: lm for lm in landmarks}
    out: list[Landmark] = []
    for (name, label, scene), idx in sorted(groups.items(), key=lambda g: (order[g[0][0]], g[0][1], g[0][2])):
        lm = configs[name]
        pts = np.array([view_point_base(data.views[i], data.cameras[data.views[i].camera], tree, NO_OFFSETS,
                                        target_radius(label, classes)) for i in idx if data.views[i].kind != "pixel"])
        if not len(pts):  # only 2-D views: the nominal point, or where their rays meet
            pts = target_point_2d(data, idx, tree, lm, label)[None, :]
        out.append(Landmark(len(out), scene, label, tuple(idx), pts.mean(axis=0), lm.kind, name,
                            np.array(lm.point_labels[label], dtype=np.float64)))
    return out


def target_point_2d(data: Dataset, idx: Sequence[int], tree: KinematicTree, lm: LandmarkConfig,
                    label: str) -> np.ndarray:
    """A target point seen in 2-D only (base frame, m): an attached one where the nominal robot puts it (its
    frame at the first view's joints), a fixed one where its given pose does, else where the views' rays meet;
    DataError when they cannot (one pose, no parallax)."""
    m = np.array(lm.point_labels[label], dtype=np.float64)
    first = data.views[idx[0]]
    if lm.kind == "attached":
        cam = data.cameras[first.camera]
        return se3.apply(tree.fk(lm.name, dict(zip(cam.joints, first.q))), m)
    if lm.xyz is not None:
        xyz, rpy = lm.pose
        return se3.apply(se3.transform(se3.rpy_to_matrix(*rpy), np.asarray(xyz, dtype=np.float64)), m)
    vs = [data.views[i] for i in idx]
    rays = [r for r in scene_rays(vs, data.cameras, tree, NO_OFFSETS, data.intrinsics, data.optical) if r is not None]
    tri = triangulate_views(rays)
    if len(rays) < 2 or tri.parallax < MIN_PARALLAX or not tri.in_front:
        raise DataError(f"fixed landmark {lm.name!r}, point {label!r}: seen in 2-D only, from {len(rays)} view(s) "
                        f"of scene {first.scene} whose rays give no depth: give the landmark's xyz (an initial guess, "
                        "with free axes to estimate it) in its landmarks: entry", key=f"landmarks[{lm.name}].xyz")
    return tri.point


def associate(data: Dataset, tree: KinematicTree, surface_offset: float | str,
              classes: Mapping[str, object], gate: float, labels: str,
              landmarks: Sequence[LandmarkConfig] = ()) -> Association:
    """Landmarks from views (nominal model), with counts of what was dropped and why; ``landmarks`` (the
    config's fixed and attached ones) are associated by label into ``targets``."""
    dropped: Counter[str] = Counter()
    free: list[Landmark] = []
    for scene, idx in views_by_scene(data):
        vs = [data.views[i] for i in idx]
        if any(v.kind == "pixel" for v in vs):
            add_ray_landmarks(data, tree, scene, idx, surface_offset, classes, gate, labels == "strict", free,
                              dropped)
            continue
        pts = np.array([view_point_base(v, data.cameras[v.camera], tree, NO_OFFSETS,
                                        class_radius(v.label, surface_offset, classes)) for v in vs])
        add_landmarks(cluster_views(pts, vs, gate, labels == "strict"), scene, idx, vs, pts, free, dropped)
    seen = {(v.landmark, v.label) for v in data.views if v.landmark is not None}
    for lm in landmarks:
        for label in lm.point_labels if lm.kind != "free" else ():
            if (lm.name, label) not in seen:
                dropped[f"landmark {lm.name} ({lm.kind}): no view of label {label!r} (never detected, or too few "
                        "frames: check the label and cameras[].labels)"] += 1
    return Association(free, dropped, targets(data, tree, landmarks, classes) if landmarks else [])


def add_landmarks(groups: Sequence[Sequence[int]], scene: int, idx: Sequence[int], vs: Sequence[View], pts: np.ndarray,
                  landmarks: list[Landmark], dropped: Counter[str]) -> None:
    """Append one scene's ``groups`` (indices into ``vs``, whose dataset indices are ``idx`` and object
    centres ``pts``) to ``landmarks``; a group seen by one camera only is counted in ``dropped``."""
    for group in groups:
        cams = {vs[k].camera for k in group}
        if len(cams) < 2:
            dropped["objects seen by one camera only"] += 1
            continue
        weights: Counter[str] = Counter()
        for k in group:
            weights[vs[k].label] += vs[k].n
        label = weights.most_common(1)[0][0]
        landmarks.append(Landmark(len(landmarks), scene, label, tuple(idx[k] for k in sorted(group)),
                                  pts[list(group)].mean(axis=0)))


def view_geometry(data: Dataset, vs: Sequence[View], tree: KinematicTree, offsets, surface_offset: float | str,
                  classes: Mapping[str, object]) -> tuple[list[np.ndarray | None], list[Ray | None]]:
    """Per view its object centre (3-D views, as :func:`view_point_base` places it) or its viewing ray (pixel
    views; rays.py), base frame, under ``tree`` with ``offsets``."""
    rays = scene_rays(vs, data.cameras, tree, offsets, data.intrinsics, data.optical)
    points = [None if r is not None else view_point_base(v, data.cameras[v.camera], tree, offsets,
                                                          class_radius(v.label, surface_offset, classes))
              for v, r in zip(vs, rays)]
    return points, rays


def add_ray_landmarks(data: Dataset, tree: KinematicTree, scene: int, idx: Sequence[int], surface_offset: float | str,
                      classes: Mapping[str, object], gate: float, strict: bool, landmarks: list[Landmark],
                      dropped: Counter[str]) -> None:
    """One scene with 2-D views (docs/model.md, "Associating 2-D views"): the views' closest distances
    (point-point, point-ray, ray-ray: rays.pair_distances) under the nominal model clustered by the rule of
    :func:`cluster_by_distance`. A group with a 3-D view is kept as today (two cameras, initial = its 3-D
    points' mean); a group of 2-D views only needs two camera poses whose rays span MIN_PARALLAX and meet in
    front of every camera (initial = their least-squares intersection), else it is dropped and counted."""
    vs = [data.views[i] for i in idx]
    points, rays = view_geometry(data, vs, tree, NO_OFFSETS, surface_offset, classes)
    groups = cluster_by_distance(pair_distances(points, rays), vs, gate, strict)
    for group in (g for g in groups if any(points[k] is not None for k in g)):
        if len({vs[k].camera for k in group}) < 2:
            dropped["objects seen by one camera only"] += 1
            continue
        weights: Counter[str] = Counter()
        for k in group:
            weights[vs[k].label] += vs[k].n
        solid = np.array([p for k in group if (p := points[k]) is not None])
        landmarks.append(Landmark(len(landmarks), scene, weights.most_common(1)[0][0],
                                  tuple(idx[k] for k in sorted(group)), solid.mean(axis=0)))
    for group in (g for g in groups if all(points[k] is None for k in g)):
        if len(group) < 2:
            dropped["2-D objects seen from one camera pose only (no depth)"] += 1
            continue
        tri = triangulate_views([r for k in group if (r := rays[k]) is not None])
        if tri.parallax < MIN_PARALLAX:
            dropped[f"2-D objects whose rays span less than {np.degrees(MIN_PARALLAX):.0f}° (no depth)"] += 1
            continue
        if not tri.in_front:
            dropped[f"2-D objects whose rays meet behind or within {MIN_RANGE:g} m of a camera"] += 1
            continue
        if tri.spread > gate:  # pairwise close, but not at one point
            dropped["2-D objects whose rays do not meet at one point (within the gate)"] += 1
            continue
        labels: Counter[str] = Counter()
        for k in group:
            labels[vs[k].label] += vs[k].n
        landmarks.append(Landmark(len(landmarks), scene, labels.most_common(1)[0][0],
                                  tuple(idx[k] for k in sorted(group)), tri.point))


def cross_camera_distances(data: Dataset, assoc: Association, tree: KinematicTree, offsets,
                           radius: Mapping[str, float]) -> np.ndarray:
    """Per landmark, the mean pairwise distance (m) between the cameras' estimates of its centre.

    Each camera's estimate is the mean over its views; ``radius`` maps a class to its surface offset.
    This is the thesis's evaluation metric, generalised to more than two cameras.
    """
    out = []
    for lm in assoc.landmarks:
        if any(data.views[v].kind == "pixel" for v in lm.views):
            out.append(ray_landmark_distance(data, lm, tree, offsets, radius))
            continue
        centres = camera_centres(data, lm, tree, offsets, radius)
        dists = [np.linalg.norm(a - b) for i, a in enumerate(centres) for b in centres[i + 1:]]
        out.append(float(np.mean(dists)))
    return np.array(out)


def ray_landmark_distance(data: Dataset, lm: Landmark, tree: KinematicTree, offsets,
                          radius: Mapping[str, float]) -> float:
    """A landmark with 2-D views: the mean closest distance (m) between its views' rays and points
    (rays.pair_distances) over the pairs of different cameras, or of different poses when one camera saw it
    (the 2-D counterpart of the cameras' disagreement)."""
    vs = [data.views[v] for v in lm.views]
    points, rays = view_geometry(data, vs, tree, offsets, 0.0, {})
    r = radius.get(lm.label, 0.0)
    points = [None if p is None else view_point_base(v, data.cameras[v.camera], tree, offsets, r)
              for v, p in zip(vs, points)]
    d = pair_distances(points, rays, 0.0)  # the distances themselves, also where the rays cross near a camera
    multi = len({v.camera for v in vs}) > 1
    pairs = [d[i, j] for i in range(len(vs)) for j in range(i + 1, len(vs))
             if (vs[i].camera != vs[j].camera if multi else vs[i].segment != vs[j].segment)]
    return float(np.mean(pairs)) if pairs else float("nan")


def camera_centres(data: Dataset, lm: Landmark, tree: KinematicTree, offsets,
                   radius: Mapping[str, float]) -> list[np.ndarray]:
    """Each camera's estimate of the landmark's centre in the base frame (the mean over its views), in the
    order the cameras first saw it; ``radius`` maps a class to its surface offset."""
    per_cam: dict[int, list[np.ndarray]] = {}
    for v in lm.views:
        view = data.views[v]
        cam: CameraChain = data.cameras[view.camera]
        per_cam.setdefault(view.camera, []).append(
            view_point_base(view, cam, tree, offsets, radius.get(lm.label, 0.0)))
    return [np.mean(p, axis=0) for p in per_cam.values()]


# After a first solve, a view whose whitened residual norm exceeds REJECT_SIGMA robust sigmas is an
# outlier the robust kernel only bounds (a wrong cross-camera match, a biased camera in one scene): it
# is taken out and the problem solved again. For a 3-D standard normal P(norm > 5) ≈ 1e-5, so a
# correct view is not rejected; the robust scale (median norm / CHI3_MEDIAN, at least 1) keeps a
# too-small noise setting from rejecting everything.
REJECT_SIGMA = 5.0
CHI3_MEDIAN = 1.5382  # median norm of a 3-D standard normal
REJECT_ROUNDS = 4
REJECT_MAX_FRACTION = 0.1  # never reject more than this share of the observations (then it is the model)


CHI2_MEDIAN = 1.1774  # median norm of a 2-D standard normal (a pixel view's whitened residual)


def reject_threshold(white: np.ndarray, median: float = CHI3_MEDIAN) -> float:
    """The whitened norm beyond which a view is rejected, for the observations' norms ``white`` (``median``:
    the norm's median for a standard normal of their dimension: CHI3_MEDIAN, CHI2_MEDIAN for pixel views;
    P(norm > 5) ≈ 1e-5 and 4e-6)."""
    scale = float(np.median(white)) / median if len(white) else 1.0
    return REJECT_SIGMA * max(1.0, scale)


def outlying_views(observations: Sequence[tuple[int, int]], white: np.ndarray, threshold: float) -> dict[int, float]:
    """Per landmark its worst view, if its whitened norm exceeds ``threshold``: view index -> norm. One a
    landmark a round, because one bad view also pulls the landmark's other views off."""
    worst: dict[int, tuple[float, int]] = {}
    for (lm, v), w in zip(observations, white):
        if w > threshold and w > worst.get(lm, (0.0, -1))[0]:
            worst[lm] = (float(w), v)
    return {v: w for w, v in worst.values()}


def without_views(data: Dataset, assoc: Association, rejected: Mapping[int, float], threshold: float) -> Association:
    """``assoc`` without the ``rejected`` views (each named in ``dropped``); a landmark left with one
    camera is dropped too (it no longer constrains the calibration)."""
    dropped = Counter(assoc.dropped)
    landmarks: list[Landmark] = []
    for lm in assoc.landmarks:
        views = tuple(v for v in lm.views if v not in rejected)
        for v in lm.views:
            if v in rejected:
                view = data.views[v]
                dropped[f"view rejected after the solve ({rejected[v]:.1f} σ > {threshold:.1f} σ): scene "
                        f"{view.scene}, {data.cameras[view.camera].name} camera, {view.label}, stamp "
                        f"{view.stamp:.3f} s (a wrong match or a biased camera)"] += 1
        pixel = any(data.views[v].kind == "pixel" for v in views)
        if (len(views) < 2) if pixel else len({data.views[v].camera for v in views}) < 2:
            dropped[f"landmark left with one camera after a view rejection: scene {lm.scene}, {lm.label}"] += 1
            continue
        landmarks.append(replace(lm, index=len(landmarks), views=views))
    return Association(landmarks, dropped, assoc.targets)
