"""Cluster views into landmarks: one per physical object per scene, seen by at least two cameras.

Under the nominal model every view implies an object centre in the base frame. Views of one scene
are merged closest-first (complete linkage: every pair inside a landmark within ``gate``), never
merging two views of the same still camera segment (those are different objects) and, with
``labels: strict``, never across classes. This generalises the thesis's "closest pair" rule to any
number of cameras and arm poses.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from fg_calib.observations import CameraChain, Dataset, View, view_point_base
from fg_calib.robot import NO_OFFSETS, KinematicTree


@dataclass(frozen=True)
class Landmark:
    index: int
    scene: int
    label: str  # majority label of its views (weighted by frames)
    views: tuple[int, ...]  # indices into Dataset.views
    initial: np.ndarray  # (3,) m, base frame, under the nominal model


@dataclass(frozen=True)
class Association:
    landmarks: list[Landmark]
    dropped: Counter[str]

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
    n = len(points)
    d = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=2)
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


def associate(data: Dataset, tree: KinematicTree, surface_offset: float | str,
              classes: Mapping[str, object], gate: float, labels: str) -> Association:
    """Landmarks from views (nominal model), with counts of what was dropped and why."""
    dropped: Counter[str] = Counter()
    landmarks: list[Landmark] = []
    by_scene: dict[int, list[int]] = {}
    for i, v in enumerate(data.views):
        by_scene.setdefault(v.scene, []).append(i)
    for scene in sorted(by_scene):
        idx = by_scene[scene]
        vs = [data.views[i] for i in idx]
        pts = np.array([view_point_base(v, data.cameras[v.camera], tree, NO_OFFSETS,
                                        class_radius(v.label, surface_offset, classes)) for v in vs])
        for group in cluster_views(pts, vs, gate, labels == "strict"):
            cams = {vs[k].camera for k in group}
            if len(cams) < 2:
                dropped["objects seen by one camera only"] += 1
                continue
            weights: Counter[str] = Counter()
            for k in group:
                weights[vs[k].label] += vs[k].n
            label = weights.most_common(1)[0][0]
            landmarks.append(Landmark(len(landmarks), scene, label, tuple(idx[k] for k in sorted(group)),
                                      pts[group].mean(axis=0)))
    return Association(landmarks, dropped)


def cross_camera_distances(data: Dataset, assoc: Association, tree: KinematicTree, offsets,
                           radius: Mapping[str, float]) -> np.ndarray:
    """Per landmark, the mean pairwise distance (m) between the cameras' estimates of its centre.

    Each camera's estimate is the mean over its views; ``radius`` maps a class to its surface offset.
    This is the thesis's evaluation metric, generalised to more than two cameras.
    """
    out = []
    for lm in assoc.landmarks:
        centres = camera_centres(data, lm, tree, offsets, radius)
        dists = [np.linalg.norm(a - b) for i, a in enumerate(centres) for b in centres[i + 1:]]
        out.append(float(np.mean(dists)))
    return np.array(out)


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
