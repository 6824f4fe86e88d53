"""The camera model (fg_calib/camera_model.py): OpenCV's formulas, analytic Jacobians vs central differences,
undistortion, the optical-frame convention, ray geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fg_calib import camera_model as cm

PLUMB = np.array([600.0, 610.0, 320.5, 241.0, -0.28, 0.09, 0.0012, -0.0007, -0.015])
RATIONAL = np.array([600.0, 610.0, 320.5, 241.0, 0.35, -0.12, 0.0012, -0.0007, 0.02, 0.61, -0.07, 0.05])
CASES = [("plumb_bob", PLUMB), ("rational_polynomial", RATIONAL)]


def _points(n: int = 25) -> np.ndarray:
    rng = np.random.default_rng(3)
    p = rng.uniform([-0.5, -0.4, 0.8], [0.5, 0.4, 2.5], size=(n, 3))
    return p


def _opencv_scalar(p: np.ndarray, t: np.ndarray, model: str) -> tuple[float, float]:
    """OpenCV's projectPoints formula written out per point (the documentation's form)."""
    fx, fy, cx, cy = t[:4]
    k1, k2, p1, p2, k3 = t[4:9]
    k4, k5, k6 = t[9:12] if model == "rational_polynomial" else (0.0, 0.0, 0.0)
    x, y = p[0] / p[2], p[1] / p[2]
    r2 = x * x + y * y
    radial = (1 + k1 * r2 + k2 * r2**2 + k3 * r2**3) / (1 + k4 * r2 + k5 * r2**2 + k6 * r2**3)
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return fx * xd + cx, fy * yd + cy


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-12))


@pytest.mark.parametrize(("model", "theta"), CASES)
def test_project_is_opencvs_formula(model, theta):
    pts = _points()
    uv, _, _ = cm.project(pts, theta, model)
    ref = np.array([_opencv_scalar(p, theta, model) for p in pts])
    assert np.max(np.abs(uv - ref)) < 1e-9


@pytest.mark.parametrize(("model", "theta"), CASES)
def test_jacobians_match_central_differences(model, theta):
    pts = _points()
    _, j_p, j_t = cm.project(pts, theta, model)
    for i in range(3):
        e = np.zeros(3)
        e[i] = 1e-6
        num = (cm.project(pts + e, theta, model)[0] - cm.project(pts - e, theta, model)[0]) / 2e-6
        assert _rel(j_p[:, :, i], num) < 1e-6, f"d uv / d p[{i}]"
    names = cm.PINHOLE + cm.coefficient_names(model)
    assert j_t.shape == (len(pts), 2, len(names))
    for i, name in enumerate(names):
        h = 1e-6 * max(1.0, abs(theta[i]))
        e = np.zeros(len(theta))
        e[i] = h
        num = (cm.project(pts, theta + e, model)[0] - cm.project(pts, theta - e, model)[0]) / (2 * h)
        assert _rel(j_t[:, :, i], num) < 1e-6, f"d uv / d {name}"


@pytest.mark.parametrize(("model", "theta"), CASES)
def test_unproject_inverts_project(model, theta):
    pts = _points()
    uv, _, _ = cm.project(pts, theta, model)
    rays = cm.unproject(uv, theta, model)
    expected = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    assert np.max(np.abs(rays - expected)) < 1e-10


def test_distortion_coefficients_and_errors():
    assert cm.full_distortion("plumb_bob", []) == (0.0,) * 5
    assert cm.full_distortion("plumb_bob", [0.1, 0.2, 0.0, 0.0]) == (0.1, 0.2, 0.0, 0.0, 0.0)
    assert len(cm.full_distortion("rational_polynomial", [0.0] * 8)) == 8
    with pytest.raises(ValueError, match="takes 8 coefficients"):
        cm.full_distortion("rational_polynomial", [0.0] * 5)
    with pytest.raises(ValueError, match="unknown distortion_model 'equidistant'"):
        cm.full_distortion("equidistant", [0.0] * 4)
    intr = cm.Intrinsics(0.0, 500.0, 320.0, 240.0, "plumb_bob", (0.0,) * 5)
    assert "fx = 0" in (intr.problem() or "")
    good = cm.Intrinsics(500.0, 500.0, 320.0, 240.0, "plumb_bob", (0.0,) * 5)
    assert good.problem() is None
    assert good.with_vector(good.vector()) == good
    assert good.names == ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")


def test_optical_convention():
    # a point 2 m ahead in a REP 103 body frame (x forward) is on the optical axis (z forward)
    r = cm.optical_rotation("wrist_camera_link", None)
    assert np.allclose(r @ np.array([2.0, 0.0, 0.0]), [0.0, 0.0, 2.0])
    # body left (+y) is image left (optical -x), body up (+z) is image up (optical -y)
    assert np.allclose(r @ np.array([0.0, 1.0, 0.0]), [-1.0, 0.0, 0.0])
    assert np.allclose(r @ np.array([0.0, 0.0, 1.0]), [0.0, -1.0, 0.0])
    assert np.allclose(cm.optical_rotation("cam_color_optical_frame", None), np.eye(3))
    assert np.allclose(cm.optical_rotation("camera_link", True), np.eye(3))
    assert not np.allclose(cm.optical_rotation("cam_optical_frame", False), np.eye(3))
    assert "does not end in _optical_frame" in cm.convention("camera_link", None)


def test_rays_distance_and_triangulation():
    x = np.array([0.3, -0.2, 1.5])
    origins = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.2]])
    dirs = (x - origins) / np.linalg.norm(x - origins, axis=1, keepdims=True)
    point, parallax = cm.triangulate(origins, dirs)
    assert np.allclose(point, x, atol=1e-12)
    assert parallax > math.radians(20)
    assert cm.ray_distance(origins[0], dirs[0], origins[1], dirs[1]) < 1e-12
    # two rays 0.1 m apart at their closest (skew lines)
    assert math.isclose(cm.ray_distance(np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([0.5, 0.1, -1.0]),
                                        np.array([0.0, 0.0, 1.0])), 0.1, abs_tol=1e-12)
    # diverging rays: closest at the cameras' centres
    assert math.isclose(cm.ray_distance(np.zeros(3), np.array([-1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]),
                                        np.array([1.0, 0.0, 0.0])), 1.0, abs_tol=1e-12)
    single, _ = cm.triangulate(origins[:1], dirs[:1])
    assert np.isnan(single).all()
