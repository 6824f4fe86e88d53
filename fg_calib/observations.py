"""From bag records to per-view observations: time sync, scenes, static segments, per-camera tracks.

Merging (documented choice; docs/model.md, "From detections to views and landmarks"): while the joints
on a camera's chain stay still (stillness.py: against each joint's measured jitter), every frame in which
that camera sees the same object is one *view*.
A view becomes one averaged observation: mean point z̄ in the camera frame, frame count n, and the joint positions of
the segment. Its covariance is Σ_frame(z̄)·(s + (1 − s)/n) + view_sigma²·I (noise model in graph/), because the
per-view systematic part of a detector's error does not average down. The frames' scatter about z̄,
along the ray and across it, is kept: it measures the part that does average down (noise_model.py).
"""

from __future__ import annotations

import math
from array import array
from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from fg_calib import se3
from fg_calib.bags import (
    BagError,
    DetectionArray,
    JointState,
    PlainLayout,
    PoseDetectionArray,
    Record,
    TfEdge,
    layout_of,
    read_bag,
)
from fg_calib.bags.records import CameraInfo, PixelDetectionArray
from fg_calib.camera_model import Intrinsics, optical_rotation
from fg_calib.config import Config
from fg_calib.errors import DataError
from fg_calib.intrinsics import changed, resolve
from fg_calib.robot import KinematicTree
from fg_calib.stillness import Jitter, analyse, pieces_at, segments

TRACK_RADIUS_MIN = 0.02  # m: a still camera's frames of one object lie within this of their mean
# rad or m: a joint position beyond this is a driver's garbage (1e308, a sentinel), not a pose; such
# samples are dropped like NaN ones (counted), as their products overflow in FK (docs/config.md, kinematics)
JOINT_LIMIT = 1e3
# m and per-frame sigmas: a track's level shift beyond both is an object that moved (see split_at_jump)
TRACK_JUMP = 0.015
TRACK_JUMP_SIGMA = 6.0
# px, the same for a 2-D camera's tracks: frames of one still object lie within PIXEL_TRACK_RADIUS (at least
# PIXEL_TRACK_SIGMAS per-frame sigmas) of their mean; a level shift beyond TRACK_JUMP_PX is a moved object
PIXEL_TRACK_RADIUS = 15.0
PIXEL_TRACK_SIGMAS = 6.0
TRACK_JUMP_PX = 8.0


@dataclass
class JointTracks:
    """Time series of each joint's reported position (rad or m), sorted by stamp (s)."""

    stamps: dict[str, np.ndarray] = field(default_factory=dict)
    values: dict[str, np.ndarray] = field(default_factory=dict)

    @classmethod
    def build(cls, samples: Mapping[str, Sequence[float] | Sequence[tuple[float, float]]]) -> JointTracks:
        """From (stamp, value) pairs per joint, as tuples or flat (``JointSamples``), in any order."""
        out = cls()
        for name, series in samples.items():
            arr = np.asarray(series, dtype=np.float64).reshape(-1, 2)
            order = np.lexsort((arr[:, 1], arr[:, 0]))  # by stamp, ties by value: independent of read order
            out.stamps[name], out.values[name] = arr[order, 0], arr[order, 1]
        return out

    def at(self, joint: str, t: np.ndarray, tolerance: float) -> np.ndarray:
        """Positions at stamps ``t``: linear between samples at most 2·tolerance apart, else the
        nearest sample within ``tolerance``, else NaN."""
        ts, vs = self.stamps[joint], self.values[joint]
        i = np.clip(np.searchsorted(ts, t), 1, len(ts) - 1) if len(ts) > 1 else np.zeros(len(t), int)
        if len(ts) == 1:
            return np.where(np.abs(t - ts[0]) <= tolerance, vs[0], np.nan)
        t0, t1 = ts[i - 1], ts[i]
        v0, v1 = vs[i - 1], vs[i]
        span = t1 - t0
        w = np.where(span > 0, (t - t0) / np.where(span > 0, span, 1.0), 0.0)
        inside = (t >= t0) & (t <= t1) & (span <= 2 * tolerance)
        interp = v0 + np.clip(w, 0.0, 1.0) * (v1 - v0)
        d0, d1 = np.abs(t - t0), np.abs(t - t1)
        nearest = np.where(d0 <= d1, v0, v1)
        ok = np.minimum(d0, d1) <= tolerance
        return np.where(inside, interp, np.where(ok, nearest, np.nan))


@dataclass(frozen=True)
class View:
    """A still camera seeing one object over ``n`` frames: the unit that becomes one factor."""

    scene: int
    camera: int
    segment: int  # still-segment index within (scene, camera)
    label: str
    z: np.ndarray  # (3,) mean point, m, camera frame
    n: int
    q: np.ndarray  # chain joint positions (mean over the segment)
    scatter: float  # m, RMS deviation of the frames from z (diagnostic)
    stamp: float  # s, first frame
    # m²: the frames' squared deviations from z summed, along the ray z/|z| and across it (n − 1 and
    # 2·(n − 1) degrees of freedom: the i.i.d. part of the noise, noise_model.scatter_scales); None: not kept
    scatter_along: float | None = None
    scatter_across: float | None = None
    # what z is (config cameras[].observation): point (3,) m, pixel (2,) px, pose (4, 4) camera_T_target
    kind: str = "point"
    # the fixed or attached landmark (config landmarks[].name) its label belongs to; None: a free object
    landmark: str | None = None


@dataclass(frozen=True)
class Scene:
    index: int
    bag: Path
    group: str | None
    start: float
    end: float


@dataclass(frozen=True)
class CameraChain:
    name: str
    frame: str
    topic: str
    joints: tuple[str, ...]  # movable joints on the base->camera path (their positions are in q)
    # with attached landmarks: joints[:own] are the camera's own, the rest move the targets (camera_chains);
    # None: all its own
    own: int | None = None


@dataclass
class Dataset:
    """Everything the later stages need from the bags."""

    cameras: list[CameraChain]
    scenes: list[Scene]
    views: list[View]
    detections_per_camera: Counter[str]
    dropped: Counter[str]  # reason -> count
    bag_paths: list[Path]
    joint_jitter: dict[str, Jitter] = field(default_factory=dict)  # per chain joint, pooled over the bags
    # camera index -> its pinhole and distortion (cameras with intrinsics: observation pixel; intrinsics.py)
    intrinsics: dict[int, Intrinsics] = field(default_factory=dict)
    # camera index -> optical_R_frame, the rotation of its frame to the optical one (camera_model.optical_rotation)
    optical: dict[int, np.ndarray] = field(default_factory=dict)


def camera_chains(cfg: Config, tree: KinematicTree) -> list[CameraChain]:
    """Each camera's chain joints; with attached landmarks (``tree.with_landmarks``) also the joints that
    move them, after the camera's own: a still camera seeing a moving target needs the target's joint
    positions in each view, and its still segments end when the target moves."""
    tree = tree.with_landmarks(cfg.landmarks)
    targets: list[str] = []
    for lm in cfg.landmarks:
        if lm.kind == "attached":
            targets += [tree.position_source(j) for j in tree.chain(lm.name) if j.movable]
    out = []
    for i, cam in enumerate(cfg.cameras):
        tree.check_frame(cam.frame, f"cameras[{i}].frame")
        chain = tree.chain(cam.frame)
        own = tuple(tree.position_source(j) for j in chain if j.movable)
        out.append(CameraChain(cam.name, cam.frame, cam.topic, tuple(dict.fromkeys(own + tuple(targets))),
                               len(own) if targets else None))
    return out


# A bag's joint samples and detections are held until the bag is read (scenes and interpolation need
# both sides of each stamp), so they are kept flat: 16 bytes a joint sample, ~40 a detection, where
# Python tuples took ~110 and ~240. A one-hour bag at 100 Hz joint states then needs tens of MB.
JointSamples = dict[str, array]  # joint -> array('d') of stamp, value, stamp, value, ...


def _joint_samples(joints: Sequence[str]) -> JointSamples:
    return {j: array("d") for j in joints}


@dataclass(frozen=True)
class PoseColumns:
    """One bag's 6-DOF pose observations as columns: camera index, stamp (s), label, camera_T_target (n, 4, 4)."""

    camera: np.ndarray
    stamps: np.ndarray
    labels: Sequence[str]
    poses: np.ndarray

    def __len__(self) -> int:
        return len(self.stamps)


class DetectionBuffer:
    """Detected objects of one bag as flat columns; ``columns()`` sorts them by (stamp, camera)."""

    def __init__(self) -> None:
        self.camera = array("i")
        self.stamp = array("d")
        self.z = array("d")
        self.label: list[str] = []
        self._labels: dict[str, str] = {}  # one string object per distinct label

        # 6-DOF poses (cameras[].observation: pose), apart: camera, stamp, label, camera_T_target (16 floats)
        self.pose_camera = array("i")
        self.pose_stamp = array("d")
        self.pose_z = array("d")
        self.pose_label: list[str] = []

    def __len__(self) -> int:
        return len(self.stamp) + len(self.pose_stamp)

    def add_pose(self, camera: int, stamp: float, label: str, pose: np.ndarray) -> None:
        self.pose_camera.append(camera)
        self.pose_stamp.append(stamp)
        self.pose_z.extend(np.asarray(pose, dtype=np.float64).reshape(16).tolist())
        self.pose_label.append(self._labels.setdefault(label, label))

    def pose_columns(self) -> PoseColumns:
        """The poses as columns, ordered by stamp then camera (stable)."""
        cam, stamps = np.asarray(self.pose_camera, dtype=int), np.asarray(self.pose_stamp, dtype=np.float64)
        order = np.lexsort((cam, stamps))
        z = np.asarray(self.pose_z, dtype=np.float64).reshape(-1, 4, 4)
        return PoseColumns(cam[order], stamps[order], [self.pose_label[i] for i in order], z[order])

    def add(self, camera: int, stamp: float, label: str, z: Sequence[float]) -> None:
        self.camera.append(camera)
        self.stamp.append(stamp)
        self.z.extend(float(v) for v in z)
        self.label.append(self._labels.setdefault(label, label))

    def columns(self) -> tuple[np.ndarray, np.ndarray, list[str], np.ndarray]:
        """(camera, stamp, label, z (N, 3)), ordered by stamp then camera (stable)."""
        cam, stamps = np.asarray(self.camera, dtype=int), np.asarray(self.stamp, dtype=np.float64)
        order = np.lexsort((cam, stamps))
        z = np.asarray(self.z, dtype=np.float64).reshape(-1, 3)
        return cam[order], stamps[order], [self.label[i] for i in order], z[order]


POSITION_PROBLEMS = {"nan": "NaN or infinite", "absurd": f"beyond ±{JOINT_LIMIT:g} rad or m"}


def joint_value_problem(value: float) -> str | None:
    """Why a reported joint position cannot be used (a key of POSITION_PROBLEMS), or None."""
    if not math.isfinite(value):
        return "nan"
    if abs(value) > JOINT_LIMIT:
        return "absurd"
    return None


def _add_sample(samples: JointSamples, rejected: Counter[tuple[str, str]] | None, joint: str, stamp: float,
                value: float) -> None:
    if -JOINT_LIMIT <= value <= JOINT_LIMIT:  # False for NaN too; the common case, kept cheap
        samples[joint].extend((stamp, value))
    elif rejected is not None:
        rejected[joint, joint_value_problem(value) or "nan"] += 1


def _joint_samples_from_record(rec: Record, tree: KinematicTree, source: str,
                               edge_joint: Mapping[tuple[str, str], str], samples: JointSamples,
                               rejected: Counter[tuple[str, str]] | None = None) -> None:
    """Add ``rec``'s samples of the joints in ``samples``; unusable positions are left out and counted
    in ``rejected`` per (joint, problem)."""
    if source == "joint_states" and isinstance(rec, JointState):
        for name, value in zip(rec.names, rec.positions):
            if name in samples:
                _add_sample(samples, rejected, name, rec.stamp, float(value))
    elif source == "tf" and isinstance(rec, TfEdge) and not rec.static:
        joint = edge_joint.get((rec.parent, rec.child))
        if joint is not None:
            _add_sample(samples, rejected, joint, rec.stamp,
                        tree.joint_position_from_edge(tree.joints[joint], rec.transform))


def read_joint_tracks(path: Path, cfg: Config, tree: KinematicTree, joints: Sequence[str]) -> JointTracks:
    """Only the joint tracks of a bag (per ``kinematics.source``), e.g. to compare sources."""
    source = cfg.kinematics.source
    samples = _joint_samples(joints)
    edge_joint = {(tree.joints[j].parent, tree.joints[j].child): j for j in joints}
    for rec in read_bag(path, joint_topic=cfg.kinematics.topic if source == "joint_states" else None,
                        tf=source == "tf", detection_topics=[]):
        _joint_samples_from_record(rec, tree, source, edge_joint, samples)
    return JointTracks.build(samples)


def read_bag_detections(path: Path, cfg: Config, tree: KinematicTree,
                        cams: Sequence[CameraChain], dropped: Counter[str],
                        progress: Callable[[int, int], None] | None = None,
                        on_absent: Callable[[BagError], None] | None = None,
                        layout: PlainLayout | None = None,
                        infos: dict[str, tuple[CameraInfo, str]] | None = None,
                        ) -> tuple[DetectionBuffer, JointTracks]:
    """Stream one bag: its detected objects (camera, stamp, label, z), the poses of pose cameras, and the
    joint tracks; a camera topic the bag lacks goes to `on_absent` (when given) instead of raising.
    ``layout``: a plain-file dataset's (bags/plainfile.py; default by the path's suffix). A 2-D camera's
    detections are its image points (u, v, 0) (px). ``infos`` collects the first sensor_msgs/CameraInfo of
    each camera's ``intrinsics.camera_info`` topic (topic -> (message, bag name)); a later one that differs
    is an error."""
    source = cfg.kinematics.source
    needed = sorted({j for c in cams for j in c.joints})
    samples = _joint_samples(needed)
    edge_joint = {(tree.joints[j].parent, tree.joints[j].child): j for j in needed}
    topic_cam = {c.topic: i for i, c in enumerate(cams)}
    labels_of = {c.topic: c.labels for c in cfg.cameras}  # class id -> label (cameras[].labels)
    dets = DetectionBuffer()
    rejected: Counter[tuple[str, str]] = Counter()
    pose_topics = [c.topic for c in cfg.cameras if c.observation == "pose"]
    info_topics = [c.intrinsics.camera_info for c in cfg.cameras
                   if c.intrinsics is not None and c.intrinsics.camera_info is not None]
    records = read_bag(path, joint_topic=cfg.kinematics.topic if source == "joint_states" else None,
                       tf=source == "tf", detection_topics=list(topic_cam), progress=progress,
                       on_absent_detections=on_absent, plain=layout, known_joints=tree.joints.keys(),
                       pose_topics=pose_topics, camera_info_topics=info_topics,
                       pixel_topics=[c.topic for c in cfg.cameras if c.observation == "pixel"])
    for rec in records:
        if isinstance(rec, (DetectionArray, PixelDetectionArray)):
            _check_kind(path, rec, cfg, topic_cam[rec.topic])
        if isinstance(rec, PoseDetectionArray):
            cam = topic_cam[rec.topic]
            for label, pose in _scored(path, rec, rec.poses, cfg, cam, cams[cam], labels_of, dropped, "sensor"):
                dets.add_pose(cam, rec.stamp, label, pose)
        elif isinstance(rec, CameraInfo):
            _keep_camera_info(rec, path, infos)
        elif isinstance(rec, PixelDetectionArray):
            cam = topic_cam[rec.topic]
            use = rec.result_pixels if cfg.cameras[cam].pixel == "result_pose" else rec.pixels
            for label, uv in _scored(path, rec, use, cfg, cam, cams[cam], labels_of, dropped, "detector"):
                if not np.isfinite(uv).all():  # result_pose: a detection without a hypothesis has no point
                    dropped[f"{cams[cam].name}: 2-D detections without a result pose (cameras[{cam}].pixel: "
                            "result_pose)"] += 1
                    continue
                dets.add(cam, rec.stamp, label, (float(uv[0]), float(uv[1]), 0.0))
        elif isinstance(rec, DetectionArray):
            cam = topic_cam[rec.topic]
            for label, z in _scored(path, rec, rec.positions, cfg, cam, cams[cam], labels_of, dropped, "detector"):
                dets.add(cam, rec.stamp, label, z)
        else:
            _joint_samples_from_record(rec, tree, source, edge_joint, samples, rejected)
    origin = cfg.kinematics.topic if source == "joint_states" else "/tf"
    for (j, problem), n in sorted(rejected.items()):
        dropped[f"{j}: {origin} samples with a position {POSITION_PROBLEMS[problem]}"] += n
    for j in needed:
        if not samples[j] and len(dets):
            bad = {problem: n for (joint, problem), n in rejected.items() if joint == j}
            if bad:
                total = sum(bad.values())
                why = (POSITION_PROBLEMS[next(iter(bad))] if len(bad) == 1 else "unusable (" + ", ".join(
                    f"{POSITION_PROBLEMS[p]}: {n}" for p, n in sorted(bad.items())) + ")")
                raise DataError(f"{path}: joint {j}'s {origin} positions are {why} in all {total} samples of "
                                "this bag, so no view can be placed: fix the joint state publisher, or remove "
                                "the bag from the config", file=path, joint=j, topic=origin)
            what = (f"topic {cfg.kinematics.topic}" if source == "joint_states"
                    else f"/tf (edge {tree.joints[j].parent} -> {tree.joints[j].child})")
            raise DataError(f"{path}: joint {j!r} (on a camera chain) never appears in {what}: "
                            "check kinematics.source/topic and that the URDF matches the robot")
    return dets, JointTracks.build(samples)


def _scored(path: Path, rec: DetectionArray | PixelDetectionArray | PoseDetectionArray, values: np.ndarray,
            cfg: Config, c: int, cam: CameraChain, labels_of: Mapping[str, Mapping[str, str]], dropped: Counter[str],
            source: str) -> Iterator[tuple[str, Any]]:
    """A detection record's (label, value) pairs as camera ``c`` keeps them: its header frame checked against
    the camera's frame (DataError naming the ``source``, "detector" or "sensor"), class ids mapped to labels
    (cameras[].labels), detections scored below association.min_score counted in ``dropped`` and left out."""
    if rec.frame is not None and rec.frame != cam.frame:
        raise DataError(f"{path}: topic {rec.topic} reports frame {rec.frame!r} but cameras[{c}].frame "
                        f"is {cam.frame!r}: set the camera's frame to the {source}'s frame")
    names = labels_of.get(rec.topic, {})
    for label, value, score in zip(rec.labels, values, rec.scores):
        if names and label not in names:  # a map that misses an id would make a stray label of it
            known = ", ".join(sorted(names)[:8]) + (", ..." if len(names) > 8 else "")
            raise DataError(f"{path}: topic {rec.topic} at t={rec.stamp:.6f} s: class id {label!r} is not in "
                            f"cameras[{c}].labels (which maps {known}): add {label!r} with the label it stands for, "
                            "or filter such detections out before recording", topic=rec.topic)
        if score < cfg.association.min_score:
            dropped[f"{cam.name}: detections with score below {cfg.association.min_score}"] += 1
            continue
        yield names.get(label, label), value


def _check_kind(path: Path, rec: DetectionArray | PixelDetectionArray, cfg: Config, c: int) -> None:
    """A 2-D detection topic on a camera of 3-D points, or the reverse, is a config error (named)."""
    pixel = isinstance(rec, PixelDetectionArray)
    want = cfg.cameras[c].observation
    if pixel and want != "pixel":
        raise DataError(f"{path}: topic {rec.topic} carries 2-D detections (vision_msgs/Detection2DArray) but "
                        f"cameras[{c}].observation is {want!r}: set observation: pixel and give the camera's "
                        "intrinsics (docs/config.md, cameras)", file=path, topic=rec.topic,
                        key=f"cameras[{c}].observation")
    if not pixel and want == "pixel":
        raise DataError(f"{path}: topic {rec.topic} carries 3-D detections but cameras[{c}].observation is 'pixel': "
                        "set observation: point, or name the camera's 2-D detection topic", file=path, topic=rec.topic,
                        key=f"cameras[{c}].observation")


def _keep_camera_info(rec: CameraInfo, path: Path, infos: dict[str, tuple[CameraInfo, str]] | None) -> None:
    """The first CameraInfo of each topic is the camera's; a later one must describe the same calibration."""
    if infos is None:
        return
    first = infos.get(rec.topic)
    if first is None:
        infos[rec.topic] = (rec, path.name)
    elif changed(first[0], rec):
        raise DataError(f"{path}: topic {rec.topic}: sensor_msgs/CameraInfo at t={rec.stamp:.6f} s differs from the "
                        f"first one ({first[1]}): K {rec.k.reshape(-1).tolist()} D {rec.d.tolist()} vs K "
                        f"{first[0].k.reshape(-1).tolist()} D {first[0].d.tolist()}; the camera was recalibrated "
                        "during the recording: split the dataset, or give the intrinsics in the config",
                        file=path, topic=rec.topic)


def split_scenes(stamps: np.ndarray, gap: float | None) -> np.ndarray:
    """Scene index per (sorted) stamp: a new scene after more than ``gap`` s without detections."""
    if gap is None or len(stamps) == 0:
        return np.zeros(len(stamps), dtype=int)
    return np.concatenate([[0], np.cumsum(np.diff(stamps) > gap)]).astype(int)


def still_segments(q: np.ndarray, tolerance: float) -> np.ndarray:
    """Segment index per row of ``q`` (time-ordered): a new segment when any joint leaves the
    segment's first position by more than ``tolerance`` (``kinematics.stillness: fixed``)."""
    seg = np.zeros(len(q), dtype=int)
    if q.shape[1] == 0 or len(q) == 0:
        return seg
    ref, k = q[0], 0
    for i in range(1, len(q)):
        if np.max(np.abs(q[i] - ref)) > tolerance:
            ref, k = q[i], k + 1
        seg[i] = k
    return seg


def tracks_in_segment(idx: Sequence[int], stamps: np.ndarray, z: np.ndarray, radius: float) -> list[list[int]]:
    """Group one still camera's detections into per-object tracks (camera frame, time order).

    Greedy nearest-centroid assignment; one detection per track per frame. Plain floats: a segment
    holds a handful of tracks, where numpy's per-call cost would dominate.
    """
    tracks: list[list[int]] = []
    sums: list[list[float]] = []
    last: list[float] = []
    rows = z[list(idx)].tolist()
    times = stamps[list(idx)].tolist()
    for i, zi, ti in zip(idx, rows, times):
        best, best_d = -1, radius
        for k, sk in enumerate(sums):
            if last[k] == ti:
                continue
            n = len(tracks[k])
            d = math.dist(zi, (sk[0] / n, sk[1] / n, sk[2] / n))
            if d < best_d:
                best, best_d = k, d
        if best < 0:
            tracks.append([i])
            sums.append(list(zi))
            last.append(ti)
        else:
            tracks[best].append(i)
            sk = sums[best]
            sk[0] += zi[0]
            sk[1] += zi[1]
            sk[2] += zi[2]
            last[best] = ti
    return tracks


def split_at_jump(tr: list[int], z: np.ndarray, min_side: int,
                  floor: float = TRACK_JUMP) -> tuple[list[int], list[int], float] | None:
    """A track whose points jump inside one still segment (the object was bumped): the split (before,
    after, jump in m) where the two sides' means are farthest apart in units of their noise, if the jump
    exceeds ``floor`` (TRACK_JUMP m; TRACK_JUMP_PX for image points) and TRACK_JUMP_SIGMA times the sides'
    scatter and each side has ``min_side``
    frames; else None (noise, or a single stray frame, which the mean absorbs)."""
    n = len(tr)
    if n < 2 * min_side:
        return None
    zt = z[tr]
    csum = np.cumsum(zt, axis=0)
    k = np.arange(min_side, n - min_side + 1)
    before = csum[k - 1] / k[:, None]
    after = (csum[-1] - csum[k - 1]) / (n - k)[:, None]
    gap = np.linalg.norm(after - before, axis=1)
    best = int(np.argmax(gap * np.sqrt(k * (n - k) / n)))
    cut, jump = int(k[best]), float(gap[best])
    scatter = float(np.sqrt((np.sum((zt[:cut] - before[best]) ** 2) + np.sum((zt[cut:] - after[best]) ** 2)) / n))
    if jump <= max(floor, TRACK_JUMP_SIGMA * scatter):
        return None
    return tr[:cut], tr[cut:], jump


def _split_moved(tracks: list[list[int]], z: np.ndarray, labels: Sequence[str], min_side: int, camera: str,
                 scene: int, dropped: Counter[str], pixel: bool = False) -> list[list[int]]:
    """Tracks split where their object moved (split_at_jump), each split named in ``dropped``."""
    out = []
    for tr in tracks:
        split = split_at_jump(tr, z, min_side, TRACK_JUMP_PX if pixel else TRACK_JUMP)
        if split is None:
            out.append(tr)
            continue
        label = Counter(labels[i] for i in tr).most_common(1)[0][0]
        moved = f"{split[2]:.0f} px" if pixel else f"{split[2] * 100:.1f} cm"
        dropped[f"{camera}: scene {scene}, {label} moved {moved} during a still segment "
                "(track split at the jump)"] += 1
        out.extend(split[:2])
    return out


def load_dataset(cfg: Config, tree: KinematicTree,
                 progress: Callable[[str, int, int], None] | None = None) -> Dataset:
    """Read every configured bag and reduce it to views (see the module docstring)."""
    cams = camera_chains(cfg, tree)
    dropped: Counter[str] = Counter()
    per_camera: Counter[str] = Counter()
    scenes: list[Scene] = []
    views: list[View] = []
    bag_list = cfg.bag_paths()
    jitter: dict[str, list[Jitter]] = {}
    # frames of one still object scatter by the detector's per-frame noise only (mm to a few cm)
    track_radius = max(0.5 * cfg.association.gate, TRACK_RADIUS_MIN)
    # A split recording (`rosbag record --split`) has splits without any detection, even without the
    # detection topics: such a bag is counted and skipped; only a dataset without any detection aborts.
    absent: list[BagError] = []
    on_absent = absent.append if len(bag_list) > 1 else None
    infos: dict[str, tuple[CameraInfo, str]] = {}
    for path, bag_cfg in bag_list:
        cb = None if progress is None else (lambda d, t, p=path: progress(str(p.name), d, t))
        layout = layout_of(path, bag_cfg.format, bag_cfg.mapping)
        dets, tracks = read_bag_detections(path, cfg, tree, cams, dropped, cb, on_absent, layout, infos)
        if not len(dets):
            dropped[f"bag {path.name}: no detections on the camera topics"] += 1
            continue
        cam_of, stamps, labels, z = dets.columns()
        posed = dets.pose_columns()
        del dets
        for cam in cams:
            c = cams.index(cam)
            per_camera[cam.name] += int(np.sum(cam_of == c)) + int(np.sum(posed.camera == c))
        q_all = {j: tracks.at(j, stamps, cfg.kinematics.sync_tolerance) for j in tracks.stamps}
        piece_all = {}
        analysed = {}
        for j in tracks.stamps if layout is None else ():  # a plain file's samples are still by definition
            piece, jit = analyse(tracks.stamps[j], tracks.values[j], cfg.kinematics.static_tolerance)
            jitter.setdefault(j, []).append(jit)
            analysed[j] = piece
            piece_all[j] = pieces_at(tracks.stamps[j], piece, stamps, cfg.kinematics.sync_tolerance)
        # scenes split on every detection's stamp, points and poses alike (without poses: the points')
        every = stamps if not len(posed) else np.sort(np.concatenate([stamps, posed.stamps]))
        scene_every = split_scenes(every, bag_cfg.scene_gap)
        scene_of = scene_every if not len(posed) else scene_every[np.searchsorted(every, stamps)]
        first_scene = len(scenes)
        for s in range(int(scene_every.max()) + 1):
            m = scene_every == s
            scenes.append(Scene(first_scene + s, path, bag_cfg.group, float(every[m].min()), float(every[m].max())))
        for c, cam in enumerate(cams):
            views += _camera_views(cfg, c, cam, BagColumns(cam_of, stamps, labels, z), q_all, piece_all, scene_of,
                                   first_scene, pixel_track_radius(cfg, c) if cfg.cameras[c].observation == "pixel"
                                   else track_radius, dropped, plain=layout is not None)
        if len(posed):
            pose_scene = scene_every[np.searchsorted(every, posed.stamps)]
            keys = {j: pieces_at(tracks.stamps[j], analysed[j], posed.stamps, cfg.kinematics.sync_tolerance)
                    for j in analysed}
            views += pose_views(cfg, cams, posed, tracks, keys, pose_scene, first_scene, layout is not None,
                                path, dropped)
    for cam in cams:  # a topic no bag has (an empty bag has none): most likely a wrong topic in the config
        missing = [e for e in absent if e.topic in (cam.topic, None)]
        if len(missing) == len(bag_list):
            raise next((e for e in missing if e.topic is not None), missing[0])
    return Dataset(cams, scenes, views, per_camera, dropped, [p for p, _ in bag_list],
                   {j: Jitter.pooled(parts) for j, parts in sorted(jitter.items())},
                   resolve(cfg, infos, [p.name for p, _ in bag_list]),
                   {c: optical_rotation(cam.frame, cam.intrinsics.optical) for c, cam in enumerate(cfg.cameras)
                    if cam.intrinsics is not None})


def pixel_track_radius(cfg: Config, c: int) -> float:
    """px: camera ``c``'s 2-D track radius (PIXEL_TRACK_RADIUS, at least PIXEL_TRACK_SIGMAS per-frame sigmas)."""
    return max(PIXEL_TRACK_RADIUS, PIXEL_TRACK_SIGMAS * (cfg.cameras[c].noise or cfg.noise).pixel_sigma)


@dataclass(frozen=True)
class BagColumns:
    """One bag's detections as columns: camera index, stamp (s), label, point in the camera frame (m)."""

    camera: np.ndarray
    stamps: np.ndarray
    labels: Sequence[str]
    z: np.ndarray


def _camera_views(cfg: Config, c: int, cam: CameraChain, cols: BagColumns, q_all: dict[str, np.ndarray],
                  piece_all: dict[str, np.ndarray], scene_of: np.ndarray, first_scene: int, track_radius: float,
                  dropped: Counter[str], segment_by: int | None = None, plain: bool = False) -> list[View]:
    """Camera ``c``'s views in one bag: its detections synced to the joints, per scene and still segment
    (``piece_all``: each joint's still piece at every detection, stillness.pieces_at); ``segment_by``: the
    still segments follow only the first that many of ``cam.joints``. ``plain``: a plain-file dataset, whose
    every sample (stamp) is a still segment of its own and one frame a view."""
    mine = np.flatnonzero(cols.camera == c)
    if len(mine) == 0:
        return []
    if segment_by is None and cam.own is not None and cam.own < len(cam.joints):
        # a free object's or a fixed landmark's views follow the camera's own joints, an attached landmark's
        # also the joints that move it: the arm moving a gripper LED does not cut a still stand camera's
        # views of the table
        moved = {label for label, lm in cfg.landmark_of_label().items() if lm.kind == "attached"}
        is_target = np.isin(np.arange(len(cols.camera)), [i for i in mine.tolist() if cols.labels[i] in moved])
        free = _camera_views(cfg, c, cam, replace(cols, camera=np.where(is_target, -1, cols.camera)), q_all,
                             piece_all, scene_of, first_scene, track_radius, dropped, cam.own, plain)
        rest = _camera_views(cfg, c, cam, replace(cols, camera=np.where(is_target, cols.camera, -1)), q_all,
                             piece_all, scene_of, first_scene, track_radius, dropped, len(cam.joints), plain)
        offset = 1 + max((v.segment for v in free), default=-1)  # the targets' segments apart from the free ones
        return free + [replace(v, segment=v.segment + offset) for v in rest]
    q = np.stack([q_all[j][mine] for j in cam.joints], axis=1) if cam.joints else np.zeros((len(mine), 0))
    synced = ~np.isnan(q).any(axis=1)
    if (~synced).any():
        dropped[f"{cam.name}: no joint state within {cfg.kinematics.sync_tolerance} s"] += int((~synced).sum())
    mine, q = mine[synced], q[synced]
    # a plain file's samples are still by definition: no still pieces (its segments are its stamps)
    keys = (np.stack([piece_all[j][mine] for j in cam.joints], axis=1) if cam.joints and not plain
            else np.zeros((len(mine), 0), int))
    n = len(cam.joints) if segment_by is None else segment_by
    views: list[View] = []
    for s in np.unique(scene_of[mine]):
        in_scene = scene_of[mine] == s
        idx_s, q_s = mine[in_scene], q[in_scene]
        if plain:
            seg = np.unique(cols.stamps[idx_s], return_inverse=True)[1].reshape(-1)
        else:
            seg = (still_segments(q_s[:, :n], cfg.kinematics.static_tolerance) if cfg.kinematics.stillness == "fixed"
                   else segments(keys[in_scene][:, :n], cols.stamps[idx_s]))
        for g in np.unique(seg):
            views += _segment_views(cfg, c, cam, cols, idx_s[seg == g], q_s[seg == g].mean(axis=0), int(g),
                                    first_scene + int(s), track_radius, dropped, 1 if plain else None)
    return views


def _segment_views(cfg: Config, c: int, cam: CameraChain, cols: BagColumns, idx: np.ndarray, q: np.ndarray,
                   segment: int, scene: int, track_radius: float, dropped: Counter[str],
                   need: int | None = None) -> list[View]:
    """The views of one still segment (detections ``idx``, mean joint positions ``q``): one per track of at
    least ``need`` frames (default association.min_detections)."""
    need = cfg.association.min_detections if need is None else need
    # a segment of fewer frames than a track needs: the joints were moving (frames at a hold's edges
    # the detector did not blank out, or joint states late on the camera)
    moving = bool(cam.joints) and len(np.unique(cols.stamps[idx])) < need
    views: list[View] = []
    pixel = cfg.cameras[c].observation == "pixel"
    for tr in _split_moved(tracks_in_segment(list(idx), cols.stamps, cols.z, track_radius), cols.z, cols.labels,
                           need, cam.name, scene, dropped, pixel):
        if len(tr) < need:
            dropped[f"{cam.name}: detections while the joints moved (still segments shorter than {need} frames; "
                    "joint states late on the camera?)" if moving else
                    f"{cam.name}: tracks with fewer than {need} detections (flicker or false positive)"] += 1
            continue
        zt = cols.z[tr]
        mean = zt.mean(axis=0)
        label = Counter(cols.labels[i] for i in tr).most_common(1)[0][0]
        target = cfg.landmark_of_label().get(label) if cfg.landmarks else None
        if pixel:  # an image point (px): no ray to split the scatter along
            views.append(pixel_view(scene, c, segment, label, zt[:, :2], q, float(cols.stamps[tr[0]]),
                                    target.name if target is not None else None))
            continue
        dev = zt - mean
        scatter = float(math.sqrt(np.mean(np.sum(dev**2, axis=1))))
        along = float(np.sum((dev @ (mean / np.linalg.norm(mean))) ** 2))
        views.append(View(scene, c, segment, label, mean, len(tr), q, scatter, float(cols.stamps[tr[0]]),
                          along, max(float(np.sum(dev**2)) - along, 0.0), cfg.cameras[c].observation,
                          target.name if target is not None else None))
    return views


def pixel_view(scene: int, camera: int, segment: int, label: str, uv: np.ndarray, q: np.ndarray,
               stamp: float, landmark: str | None = None) -> View:
    """A 2-D camera's view: the mean image point (2,) px of its frames ``uv`` (n, 2), their RMS scatter (px);
    ``landmark``: the fixed or attached landmark its label belongs to (None: a free object)."""
    mean = uv.mean(axis=0)
    scatter = float(math.sqrt(np.mean(np.sum((uv - mean) ** 2, axis=1))))
    return View(scene, camera, segment, label, mean, len(uv), q, scatter, stamp, kind="pixel", landmark=landmark)


def view_point_base(view: View, cam: CameraChain, tree: KinematicTree, offsets, radius: float) -> np.ndarray:
    """The object centre this view implies in the base frame: the point pushed back by ``radius``
    along the viewing ray, through the camera chain at the view's joint positions (a pose view: its
    target's origin)."""
    q = dict(zip(cam.joints, view.q))
    if view.kind == "pose":
        return se3.apply(tree.fk(cam.frame, q, offsets), view.z[:3, 3])
    centre = view.z + radius * view.z / np.linalg.norm(view.z)
    return se3.apply(tree.fk(cam.frame, q, offsets), centre)


def mean_pose(poses: np.ndarray) -> np.ndarray:
    """The mean of (n, 4, 4) transforms: the translations' mean, and the rotation nearest (Frobenius) to
    the rotations' mean (the chordal L2 mean, by SVD)."""
    u, _, vt = np.linalg.svd(poses[:, :3, :3].sum(axis=0))
    out = np.eye(4)
    out[:3, :3] = u @ np.diag([1.0, 1.0, float(np.sign(np.linalg.det(u @ vt)))]) @ vt
    out[:3, 3] = poses[:, :3, 3].mean(axis=0)
    return out


def pose_views(cfg: Config, cams: Sequence[CameraChain], cols: PoseColumns, tracks: JointTracks,
               keys: Mapping[str, np.ndarray], scene_of: np.ndarray, first_scene: int, plain: bool, path: Path,
               dropped: Counter[str]) -> list[View]:
    """The views of the pose cameras in one bag (docs/model.md, "Pose observations"): per scene, still
    segment and label, the frames' mean pose. A plain-file sample is a still segment of its own (its stamp),
    and one frame a view; in a bag the segments are the still segments of the camera's chain joints
    (``keys``: each joint's still piece at every pose stamp, stillness.pieces_at) and a view needs
    association.min_detections frames. Every pose label must be a fixed or attached landmark's
    (``landmarks:``): DataError otherwise."""
    targets = cfg.landmark_of_label()
    tol = cfg.kinematics.sync_tolerance
    out: list[View] = []
    for c, cam in enumerate(cams):
        mine = np.flatnonzero(cols.camera == c)
        if not len(mine):
            continue
        for label in sorted({cols.labels[int(i)] for i in mine}):
            if label not in targets:
                known = ", ".join(sorted(targets)) or "none: the config has no fixed or attached landmark"
                raise DataError(f"{path}: cameras[{c}] ({cam.name}, observation: pose) measured the pose of label "
                                f"{label!r} on topic {cam.topic}, which no landmark has (landmarks' labels: {known}): "
                                "add it to the labels of the fixed or attached landmark it is, or map the id with "
                                f"cameras[{c}].labels", file=path, topic=cam.topic)
        stamps = cols.stamps[mine]
        q = (np.stack([tracks.at(j, stamps, tol) for j in cam.joints], axis=1) if cam.joints
             else np.zeros((len(mine), 0)))
        synced = ~np.isnan(q).any(axis=1)
        if (~synced).any():
            dropped[f"{cam.name}: no joint state within {tol} s"] += int((~synced).sum())
        mine, q, stamps = mine[synced], q[synced], stamps[synced]
        if plain:
            seg = np.unique(stamps, return_inverse=True)[1].reshape(-1)
        elif cfg.kinematics.stillness == "fixed":
            seg = still_segments(q, cfg.kinematics.static_tolerance)
        else:
            piece = (np.stack([keys[j][mine] for j in cam.joints], axis=1) if cam.joints
                     else np.zeros((len(mine), 0), dtype=int))
            seg = segments(piece, stamps)
        groups: dict[tuple[int, int, str], list[int]] = {}
        for k, i in enumerate(mine):
            groups.setdefault((int(scene_of[i]), int(seg[k]), cols.labels[int(i)]), []).append(k)
        need = 1 if plain else cfg.association.min_detections
        for (scene, segment, label), rows in sorted(groups.items()):
            if len(rows) < need:
                dropped[f"{cam.name}: pose tracks with fewer than {need} frames (flicker, or the joints moved)"] += 1
                continue
            frames = cols.poses[mine[rows]]
            mean = mean_pose(frames)
            scatter = float(math.sqrt(np.mean(np.sum((frames[:, :3, 3] - mean[:3, 3]) ** 2, axis=1))))
            out.append(View(first_scene + scene, c, segment, label, mean, len(rows), q[rows].mean(axis=0), scatter,
                            float(stamps[rows[0]]), kind="pose", landmark=targets[label].name))
    return out
