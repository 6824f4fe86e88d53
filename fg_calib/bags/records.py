"""The plain records reading a bag yields, BagError, and the rotation helpers (no rosbags)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fg_calib.errors import BagError as BagError  # re-exported: the bags layer's error

NS_PER_S = 1_000_000_000  # nanoseconds per second: record times are integer ns


def describe_error(err: BaseException) -> str:
    """A library exception as "Type: text", for BagError messages."""
    text = str(err).strip()
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


# --------------------------------------------------------------------------------------------
# Records
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class JointState:
    stamp: float  # s, header stamp (record time if the header stamp is zero)
    names: tuple[str, ...]
    positions: np.ndarray  # float64, shape (n,)


@dataclass(frozen=True)
class TfEdge:
    stamp: float  # s
    parent: str  # frame ids with any leading '/' stripped
    child: str
    transform: np.ndarray  # 4x4 float64, parent_T_child
    static: bool  # came from /tf_static


@dataclass(frozen=True)
class DetectionArray:
    stamp: float  # s; header stamp, or the record time without a header (or with a zero stamp)
    topic: str
    frame: str | None  # header.frame_id without leading '/'; None without header or frame_id
    labels: tuple[str, ...]
    positions: np.ndarray  # (n, 3) float64, metres, in `frame`
    scores: np.ndarray  # (n,) float64; 1.0 where the message type has no score


@dataclass(frozen=True)
class TopicInfo:
    name: str
    msgtype: str  # ' | '-joined when one topic carries several types
    count: int


@dataclass(frozen=True)
class BagInfo:
    path: Path
    storage: str  # 'ros1' | 'sqlite3' | 'mcap'
    topics: dict[str, TopicInfo]
    start: float  # s, record time of the first message (0.0 for an empty bag)
    end: float  # s, record time of the last message (0.0 for an empty bag)
    message_count: int


@dataclass(frozen=True)
class PoseDetectionArray:
    """6-DOF target poses one sensor measured at one time (a board, a tag, a metrology sensor)."""

    stamp: float  # s; header stamp, or the record time without a header (or with a zero stamp)
    topic: str
    frame: str | None  # header.frame_id without leading '/'; None without header or frame_id
    labels: tuple[str, ...]
    poses: np.ndarray  # (n, 4, 4) float64: camera_T_target (translation m, rotation orthonormal), in `frame`
    scores: np.ndarray  # (n,) float64; 1.0 where the message type has no score


@dataclass(frozen=True)
class PixelDetectionArray:
    """A 2-D detector's output (vision_msgs/Detection2DArray): image points of the detected objects."""

    stamp: float  # s; header stamp, or the record time with a zero stamp
    topic: str
    frame: str | None  # header.frame_id without leading '/'; None when empty
    labels: tuple[str, ...]
    pixels: np.ndarray  # (n, 2) float64, px (u right, v down): each detection's bbox centre
    # (n, 2) float64, px: the best hypothesis' pose position (x, y), where a detector puts an image point
    # there (keypoint detectors); NaN where the message has no result
    result_pixels: np.ndarray
    scores: np.ndarray  # (n,) float64; the best hypothesis' score, 1.0 without results


@dataclass(frozen=True)
class CameraInfo:
    """sensor_msgs/CameraInfo: a camera's image size, distortion and matrices (ROS 1 D/K/R/P, ROS 2 d/k/r/p)."""

    stamp: float  # s
    topic: str
    frame: str | None
    width: int  # px
    height: int  # px
    distortion_model: str
    d: np.ndarray  # (n,) the distortion coefficients as recorded
    k: np.ndarray  # (3, 3) the raw image's camera matrix, px
    p: np.ndarray  # (3, 4) the rectified image's projection matrix, px


Record = JointState | TfEdge | DetectionArray | PoseDetectionArray | PixelDetectionArray | CameraInfo


# --------------------------------------------------------------------------------------------
# Rotation helpers (numpy only; used in both directions so a round trip is exact)
# --------------------------------------------------------------------------------------------


def quaternion_to_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    """3x3 rotation of the quaternion (x, y, z, w), normalised first."""
    q = np.array([x, y, z, w], dtype=np.float64)
    norm = float(np.linalg.norm(q))
    if not math.isfinite(norm) or norm < 1e-12:
        raise ValueError(f"quaternion {tuple(q)} has no direction (zero or non-finite)")
    x, y, z, w = q / norm
    return np.array(
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
            [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
            [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
        ],
        dtype=np.float64,
    )


def matrix_to_quaternion(rot: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w), w >= 0, of a 3x3 rotation matrix."""
    m = np.asarray(rot, dtype=np.float64)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    # Shepperd's method: divide by the largest of the four candidates, so no precision is lost
    # near 180-degree rotations.
    if trace > max(m[0, 0], m[1, 1], m[2, 2]):
        s = 2.0 * math.sqrt(max(1.0 + trace, 0.0))
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4.0]
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        s = 2.0 * math.sqrt(max(1.0 + m[0, 0] - m[1, 1] - m[2, 2], 0.0))
        q = [s / 4.0, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] >= m[2, 2]:
        s = 2.0 * math.sqrt(max(1.0 - m[0, 0] + m[1, 1] - m[2, 2], 0.0))
        q = [(m[0, 1] + m[1, 0]) / s, s / 4.0, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(max(1.0 - m[0, 0] - m[1, 1] + m[2, 2], 0.0))
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4.0, (m[1, 0] - m[0, 1]) / s]
    qa = np.asarray(q, dtype=np.float64)
    qa /= np.linalg.norm(qa)
    if qa[3] < 0.0:
        qa = -qa  # one canonical sign, so equal inputs give equal bytes
    return float(qa[0]), float(qa[1]), float(qa[2]), float(qa[3])


# |q| may differ from 1 by this much (relative) before a pose is refused: a float32 round trip or a
# quaternion printed to 6 digits stays far below it; a hand-typed or corrupt one does not
QUATERNION_NORM_TOLERANCE = 1e-3


def unit_quaternion_problem(w: float, x: float, y: float, z: float) -> str | None:
    """Why (w, x, y, z) is not a unit quaternion within QUATERNION_NORM_TOLERANCE, or None."""
    values = (w, x, y, z)
    if not all(math.isfinite(v) for v in values):
        return f"the quaternion (qw, qx, qy, qz) = {values} is not finite"
    norm = math.sqrt(sum(v * v for v in values))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        return (f"the quaternion (qw, qx, qy, qz) = {values} has norm {norm:.6g}, off unit by {abs(norm - 1.0):.3g} "
                f"(tolerance {QUATERNION_NORM_TOLERANCE:g})")
    return None


def pose_matrix(xyz: Any, wxyz: Any) -> np.ndarray:
    """4x4 transform of a translation (m) and a unit quaternion (qw, qx, qy, qz); ValueError saying why for
    non-finite numbers or a quaternion off unit norm by more than QUATERNION_NORM_TOLERANCE."""
    t = [float(v) for v in xyz]
    w, x, y, z = (float(v) for v in wxyz)
    if not all(math.isfinite(v) for v in t):
        raise ValueError(f"the position (x, y, z) = {tuple(t)} is not finite")
    problem = unit_quaternion_problem(w, x, y, z)
    if problem is not None:
        raise ValueError(problem)
    out = np.eye(4, dtype=np.float64)
    out[:3, :3] = quaternion_to_matrix(x, y, z, w)
    out[:3, 3] = t
    return out


def transform_matrix(translation: Any, rotation: Any) -> np.ndarray:
    """4x4 transform of a message's translation (x, y, z) and quaternion rotation (x, y, z, w)."""
    out = np.eye(4, dtype=np.float64)
    out[:3, :3] = quaternion_to_matrix(rotation.x, rotation.y, rotation.z, rotation.w)
    out[:3, 3] = (translation.x, translation.y, translation.z)
    return out
