"""The pinhole camera with lens distortion, as OpenCV and ROS (sensor_msgs/CameraInfo) define it; numpy only.

A point p = (X, Y, Z) in the camera's *optical* frame (REP 103: z forward, x right, y down) projects to

    a = X / Z,  b = Y / Z,  r² = a² + b²
    radial = (1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶)
    a' = a·radial + 2 p1 a b + p2 (r² + 2 a²)
    b' = b·radial + p1 (r² + 2 b²) + 2 p2 a b
    u = fx a' + cx,  v = fy b' + cy            (pixels)

``plumb_bob`` has k4 = k5 = k6 = 0 (D = [k1, k2, p1, p2, k3]), ``rational_polynomial`` all eight
(D = [k1, k2, p1, p2, k3, k4, k5, k6]): the coefficient order of CameraInfo's D and of OpenCV.
:func:`project` returns the pixels with their analytic Jacobians with respect to the point and to the
intrinsics vector θ = (fx, fy, cx, cy, D...); :func:`unproject` inverts the distortion by Gauss-Newton
(the viewing ray of a pixel, for triangulation). Also here, as they are the same geometry: the fixed
rotation from a REP 103 body frame (x forward, y left, z up) to the optical frame (:func:`optical_rotation`),
the closest distance between two viewing rays and the least-squares intersection of several
(:func:`ray_distance`, :func:`triangulate`). docs/model.md, "Pixel observations".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# distortion model -> the names of its coefficients, in CameraInfo's D order
DISTORTION_MODELS: dict[str, tuple[str, ...]] = {
    "plumb_bob": ("k1", "k2", "p1", "p2", "k3"),
    "rational_polynomial": ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"),
}
PINHOLE = ("fx", "fy", "cx", "cy")
MIN_DEPTH = 1e-6  # m: a point closer to the image plane (or behind it) has no projection
# REP 103: a body frame (x forward, y left, z up) seen as an optical frame (z forward, x right, y down):
# the optical axes x, y, z are the body's -y, -z, +x (the columns), so p_optical = BODY_R_OPTICAL.T @ p_body
BODY_R_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
OPTICAL_SUFFIX = "_optical_frame"


def coefficient_names(model: str) -> tuple[str, ...]:
    """The distortion coefficients of ``model``; ValueError naming the known models otherwise."""
    if model not in DISTORTION_MODELS:
        raise ValueError(f"unknown distortion_model {model!r}: fg_calib knows {', '.join(DISTORTION_MODELS)}")
    return DISTORTION_MODELS[model]


def full_distortion(model: str, d: tuple[float, ...] | list[float] | np.ndarray) -> tuple[float, ...]:
    """D padded to the model's length: CameraInfo may give plumb_bob's D empty (no distortion) or with
    four terms (k3 = 0, as OpenCV reads four); any other length is a ValueError."""
    names = coefficient_names(model)
    values = tuple(float(x) for x in d)
    allowed = {0, len(names)} | ({4} if model == "plumb_bob" else set())
    if len(values) not in allowed:
        raise ValueError(f"distortion_model {model} takes {len(names)} coefficients D = [{', '.join(names)}], "
                         f"got {len(values)}")
    if not all(np.isfinite(values)):
        raise ValueError(f"D {list(values)} has a non-finite coefficient")
    return values + (0.0,) * (len(names) - len(values))


@dataclass(frozen=True)
class Intrinsics:
    """One camera's pinhole and distortion (pixels; D unitless), and where they came from."""

    fx: float
    fy: float
    cx: float
    cy: float
    model: str  # a key of DISTORTION_MODELS
    d: tuple[float, ...]  # the model's full coefficient vector (full_distortion)
    source: str = "config"  # "config", or "camera_info TOPIC" with the bag it was read from
    width: int = 0  # px, 0: unknown (the image size only bounds the plausibility checks)
    height: int = 0

    @property
    def names(self) -> tuple[str, ...]:
        """The names of ``vector()``'s entries: fx, fy, cx, cy, then the distortion coefficients."""
        return PINHOLE + coefficient_names(self.model)

    def vector(self) -> np.ndarray:
        """θ = (fx, fy, cx, cy, D...)."""
        return np.array([self.fx, self.fy, self.cx, self.cy, *self.d], dtype=np.float64)

    def with_vector(self, theta: np.ndarray) -> Intrinsics:
        t = [float(x) for x in np.asarray(theta, dtype=np.float64).reshape(-1)]
        return Intrinsics(t[0], t[1], t[2], t[3], self.model, tuple(t[4:]), self.source, self.width, self.height)

    def problem(self) -> str | None:
        """Why these intrinsics cannot project (a non-positive or non-finite focal length, ...), or None."""
        if not all(np.isfinite(self.vector())):
            return f"non-finite intrinsics {self.vector().tolist()}"
        if self.fx <= 0.0 or self.fy <= 0.0:
            return f"focal length fx = {self.fx:g}, fy = {self.fy:g} px: both must be > 0"
        return None


def _split(theta: np.ndarray, model: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(fx, fy, cx, cy), the radial numerator (k1, k2, k3) and denominator (k4, k5, k6), tangential (p1, p2)."""
    theta = np.asarray(theta, dtype=np.float64)
    k = np.zeros(6)
    d = theta[4:]
    if len(d) != len(coefficient_names(model)):
        raise ValueError(f"θ has {len(d)} distortion coefficients, {model} takes {len(coefficient_names(model))}")
    k[0], k[1], k[2] = d[0], d[1], d[4]
    if model == "rational_polynomial":
        k[3:] = d[5:8]
    return theta[:4], k, d[2:4]


def distort(ab: np.ndarray, theta: np.ndarray, model: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distorted normalised coordinates of undistorted ones ``ab`` (n, 2), with d(a', b')/d(a, b) (n, 2, 2)
    and d(a', b')/dD (n, 2, len(D))."""
    _, k, p = _split(theta, model)
    a, b = ab[:, 0], ab[:, 1]
    r2 = a * a + b * b
    r4, r6 = r2 * r2, r2 * r2 * r2
    num = 1.0 + k[0] * r2 + k[1] * r4 + k[2] * r6
    den = 1.0 + k[3] * r2 + k[4] * r4 + k[5] * r6
    rad = num / den
    drad = ((k[0] + 2.0 * k[1] * r2 + 3.0 * k[2] * r4) * den - num * (k[3] + 2.0 * k[4] * r2 + 3.0 * k[5] * r4)) / (
        den * den)
    ab2 = a * b
    out = np.stack([a * rad + 2.0 * p[0] * ab2 + p[1] * (r2 + 2.0 * a * a),
                    b * rad + p[0] * (r2 + 2.0 * b * b) + 2.0 * p[1] * ab2], axis=1)
    j = np.empty((len(a), 2, 2))
    j[:, 0, 0] = rad + 2.0 * a * a * drad + 2.0 * p[0] * b + 6.0 * p[1] * a
    j[:, 0, 1] = 2.0 * ab2 * drad + 2.0 * p[0] * a + 2.0 * p[1] * b
    j[:, 1, 0] = j[:, 0, 1]
    j[:, 1, 1] = rad + 2.0 * b * b * drad + 6.0 * p[0] * b + 2.0 * p[1] * a
    n_d = len(coefficient_names(model))
    jd = np.zeros((len(a), 2, n_d))
    powers = {0: r2, 1: r4, 4: r6}  # D index of k1, k2, k3 -> the power of r² they scale
    for i, rp in powers.items():
        jd[:, 0, i] = a * rp / den
        jd[:, 1, i] = b * rp / den
    jd[:, 0, 2], jd[:, 1, 2] = 2.0 * ab2, r2 + 2.0 * b * b  # p1
    jd[:, 0, 3], jd[:, 1, 3] = r2 + 2.0 * a * a, 2.0 * ab2  # p2
    if model == "rational_polynomial":
        for i, rp in zip((5, 6, 7), (r2, r4, r6)):  # k4, k5, k6 in the denominator
            jd[:, 0, i] = -a * rad * rp / den
            jd[:, 1, i] = -b * rad * rp / den
    return out, j, jd


def project(points: np.ndarray, theta: np.ndarray, model: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixels (n, 2) of optical-frame points (n, 3) (m), with d uv/d p (n, 2, 3) (px/m) and d uv/d θ
    (n, 2, 4 + len(D)) (θ = fx, fy, cx, cy, D). A point with Z < MIN_DEPTH is projected as if at MIN_DEPTH
    (the caller screens such points: :func:`in_front`)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(theta, dtype=np.float64)[:4]
    z = np.maximum(pts[:, 2], MIN_DEPTH)
    ab = pts[:, :2] / z[:, None]
    dist, j_ab, j_d = distort(ab, theta, model)
    uv = dist * f[None, :2] + f[None, 2:4]
    # d(a, b)/dp = [[1/Z, 0, -a/Z], [0, 1/Z, -b/Z]]
    j_abp = np.zeros((len(pts), 2, 3))
    j_abp[:, 0, 0] = j_abp[:, 1, 1] = 1.0 / z
    j_abp[:, :, 2] = -ab / z[:, None]
    j_p = f[None, :2, None] * np.einsum("nij,njk->nik", j_ab, j_abp)
    j_theta = np.zeros((len(pts), 2, 4 + j_d.shape[2]))
    j_theta[:, 0, 0], j_theta[:, 1, 1] = dist[:, 0], dist[:, 1]
    j_theta[:, 0, 2] = j_theta[:, 1, 3] = 1.0
    j_theta[:, :, 4:] = f[None, :2, None] * j_d
    return uv, j_p, j_theta


def in_front(points: np.ndarray) -> np.ndarray:
    """Which optical-frame points (n, 3) lie in front of the camera (Z ≥ MIN_DEPTH)."""
    return np.asarray(points, dtype=np.float64).reshape(-1, 3)[:, 2] >= MIN_DEPTH


def unproject(uv: np.ndarray, theta: np.ndarray, model: str, iterations: int = 20) -> np.ndarray:
    """Unit viewing rays (n, 3) in the optical frame of pixels ``uv`` (n, 2): the undistorted (a, b) by
    Gauss-Newton on distort(a, b) = a', b' from (a', b') (a few steps for the distortion of real lenses;
    inside the image the map is monotonic), then (a, b, 1) normalised."""
    f = np.asarray(theta, dtype=np.float64)[:4]
    target = (np.asarray(uv, dtype=np.float64).reshape(-1, 2) - f[None, 2:4]) / f[None, :2]
    ab = target.copy()
    for _ in range(iterations):
        dist, j, _ = distort(ab, theta, model)
        step = np.linalg.solve(j, (target - dist)[:, :, None])[:, :, 0]
        ab += step
        if np.max(np.abs(step), initial=0.0) < 1e-14:
            break
    rays = np.concatenate([ab, np.ones((len(ab), 1))], axis=1)
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


def is_optical(frame: str, optical: bool | None) -> bool:
    """Whether ``frame`` is an optical frame: ``optical`` when given (cameras[i].intrinsics.optical), else by
    REP 103's name rule (ends in ``_optical_frame``)."""
    return frame.endswith(OPTICAL_SUFFIX) if optical is None else optical


def optical_rotation(frame: str, optical: bool | None) -> np.ndarray:
    """optical_R_frame: identity for an optical frame, else BODY_R_OPTICAL.T (a REP 103 body frame,
    x forward, is assumed), so that p_optical = optical_rotation(...) @ p_frame."""
    return np.eye(3) if is_optical(frame, optical) else BODY_R_OPTICAL.T.copy()


def convention(frame: str, optical: bool | None) -> str:
    """What is assumed about ``frame``'s axes, in words (inspect, docs/config.md)."""
    if optical is True:
        return "optical (z forward, x right, y down: intrinsics.optical: true)"
    if optical is False:
        return "REP 103 body (x forward, y left, z up: intrinsics.optical: false), rotated to the optical frame"
    if frame.endswith(OPTICAL_SUFFIX):
        return f"optical (z forward, x right, y down: the name ends in {OPTICAL_SUFFIX})"
    return (f"REP 103 body (x forward, y left, z up), rotated to the optical frame: the name does not end in "
            f"{OPTICAL_SUFFIX} (set intrinsics.optical: true if it is z forward)")


def ray_distance(o1: np.ndarray, d1: np.ndarray, o2: np.ndarray, d2: np.ndarray) -> float:
    """Closest distance (m) between the rays o + t d (t ≥ 0, d unit) of two cameras: the segment between their
    closest points; for (near) parallel rays the distance of o2 from the first ray's line."""
    return ray_closest(o1, d1, o2, d2)[0]


def ray_closest(o1: np.ndarray, d1: np.ndarray, o2: np.ndarray, d2: np.ndarray) -> tuple[float, float, float]:
    """:func:`ray_distance` and the rays' parameters t1, t2 (m along each) of the closest points."""
    w = o1 - o2
    b = float(d1 @ d2)
    denom = 1.0 - b * b
    if denom < 1e-12:
        t1, t2 = 0.0, float(d2 @ w)
    else:
        t1 = (b * float(d2 @ w) - float(d1 @ w)) / denom
        t2 = (float(d2 @ w) - b * float(d1 @ w)) / denom
    if t1 < 0.0:  # behind a camera: clamp to its centre and take the other ray's closest point to it
        t1, t2 = 0.0, max(float(d2 @ w), 0.0)
    if t2 < 0.0:
        t2, t1 = 0.0, max(-float(d1 @ w), 0.0)
    return float(np.linalg.norm(o1 + t1 * d1 - (o2 + t2 * d2))), t1, t2


def triangulate(origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, float]:
    """The point (3,) closest to the rays (origins, unit dirs (k, 3)) in the least-squares sense
    (Σ |(I − d dᵀ)(x − o)|² minimal), and the parallax: the largest angle (rad) between two of the rays.
    With k < 2 rays or parallel ones the system is singular: the point is NaN."""
    a = np.zeros((3, 3))
    rhs = np.zeros(3)
    for o, d in zip(origins, dirs):
        m = np.eye(3) - np.outer(d, d)
        a += m
        rhs += m @ o
    cosines = np.clip(dirs @ dirs.T, -1.0, 1.0)
    parallax = float(np.arccos(cosines.min())) if len(dirs) else 0.0
    if len(dirs) < 2 or np.linalg.cond(a) > 1e12:
        return np.full(3, np.nan), parallax
    return np.linalg.solve(a, rhs), parallax
