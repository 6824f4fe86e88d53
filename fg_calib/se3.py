"""Small SE(3) helpers on 4x4 numpy matrices (no GTSAM, no URDF): the shared vocabulary of every stage.

Conventions: a transform ``a_T_b`` maps points from frame b to frame a; URDF ``rpy`` is the fixed-axis
roll-pitch-yaw, ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``; angles in radians, lengths in metres.
"""

from __future__ import annotations

import math

import numpy as np

Matrix4 = np.ndarray
Vector3 = np.ndarray

AXES = ("x", "y", "z", "roll", "pitch", "yaw")  # an origin offset's axes, as the config and calibration.yaml name them


def skew(v: Vector3) -> np.ndarray:
    """[v]x, so that ``skew(v) @ w == cross(v, w)``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def rot_axis(axis: Vector3, angle: float) -> np.ndarray:
    """Rotation matrix about a unit ``axis`` by ``angle`` (Rodrigues)."""
    k = skew(axis)
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def transform(rotation: np.ndarray | None = None, translation: Vector3 | None = None) -> Matrix4:
    """Build a 4x4 transform from a 3x3 rotation and a 3-vector (either may be omitted)."""
    t = np.eye(4)
    if rotation is not None:
        t[:3, :3] = rotation
    if translation is not None:
        t[:3, 3] = translation
    return t


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF fixed-axis rpy to a rotation matrix."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def matrix_to_rpy(r: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`rpy_to_matrix` (pitch in [-pi/2, pi/2])."""
    pitch = math.atan2(-r[2, 0], math.hypot(r[0, 0], r[1, 0]))
    if abs(math.cos(pitch)) < 1e-12:  # gimbal lock: put everything into roll
        return math.atan2(-r[1, 2], r[1, 1]), pitch, 0.0
    return math.atan2(r[2, 1], r[2, 2]), pitch, math.atan2(r[1, 0], r[0, 0])


def xyz_rpy_to_matrix(xyz: Vector3, rpy: Vector3) -> Matrix4:
    return transform(rpy_to_matrix(*rpy), np.asarray(xyz, dtype=np.float64))


def matrix_to_xyz_rpy(t: Matrix4) -> tuple[np.ndarray, np.ndarray]:
    return t[:3, 3].copy(), np.array(matrix_to_rpy(t[:3, :3]))


def xyz_rpy_dict(t: Matrix4) -> dict[str, float]:
    """A transform as {x, y, z, roll, pitch, yaw} (AXES order), as calibration.yaml writes an origin offset."""
    xyz, rpy = matrix_to_xyz_rpy(t)
    return dict(zip(AXES, map(float, [*xyz, *rpy])))


def inverse(t: Matrix4) -> Matrix4:
    """Inverse of a rigid transform (exact, no general matrix inversion)."""
    out = np.eye(4)
    rt = t[:3, :3].T
    out[:3, :3] = rt
    out[:3, 3] = -rt @ t[:3, 3]
    return out


def apply(t: Matrix4, p: np.ndarray) -> np.ndarray:
    """Apply a transform to a point (3,) or to points (n, 3)."""
    return p @ t[:3, :3].T + t[:3, 3]


def rotation_angle_about(r: np.ndarray, axis: Vector3) -> float:
    """Angle of a rotation ``r`` known to be about ``axis`` (robust for any angle)."""
    s = 0.5 * np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    return math.atan2(float(s @ axis), 0.5 * (np.trace(r) - 1.0))
