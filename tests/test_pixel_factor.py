"""graph/pixels.py: the reprojection measurement through the generic observation factor (graph/targets.py),
analytic Jacobians against central differences: w.r.t. the landmark, every chain term (a real URDF camera
chain with angle and origin offsets), the intrinsics (each one free), for both distortion models, with the
camera frame optical or a REP 103 body frame, and for a point of an attached target (its own chain)."""

from pathlib import Path

import gtsam
import numpy as np
import pytest

from fg_calib import se3
from fg_calib.camera_model import Intrinsics, optical_rotation
from fg_calib.config import IntrinsicsConfig
from fg_calib.graph import keys
from fg_calib.graph.factors import ChainCache, build_chain_model, chain_pose
from fg_calib.graph.pixels import PixelMeasurement, intrinsics_variable
from fg_calib.graph.targets import TargetObservation, chain_target, point_target, target_factor
from fg_calib.robot import KinematicTree
from tests.helpers import analytic_jacobian, numeric_jacobian

DEMO = Path(__file__).resolve().parents[1] / "data" / "demo" / "robot.urdf"
MODELS = {
    "plumb_bob": (-0.28, 0.09, 0.0012, -0.0007, -0.015),
    "rational_polynomial": (0.35, -0.12, 0.0012, -0.0007, 0.02, 0.61, -0.07, 0.05),
}


@pytest.fixture(scope="module")
def tree():
    return KinematicTree.load(DEMO)


def _chain(tree, rng, frame="arm_camera_link"):
    origin_key = {"arm_camera_joint": keys.O(0), "joint3": keys.O(1), "chest_camera_joint": keys.O(8)}
    angle_key = {f"joint{i}": keys.A(i) for i in range(1, 7)}
    q = {f"joint{i}": float(rng.uniform(-1.0, 1.0)) for i in range(1, 7)}
    return build_chain_model(tree.chain(frame), q, tree, origin_key, angle_key)


def _values(rng, models):
    values = gtsam.Values()
    for m in models:
        for t in m.terms:
            if not values.exists(t.key):
                values.insert(t.key, gtsam.Pose3.Expmap(np.concatenate([rng.normal(0, 0.05, 3),
                                                                         rng.normal(0, 0.02, 3)]))
                              if t.kind == 0 else np.array([rng.normal(0, 0.05)]))
    return values


def _relative_error(factor, values) -> float:
    num, ana = numeric_jacobian(factor, values), analytic_jacobian(factor, values)
    assert np.abs(ana).max() > 1e-3  # the test moves something
    return float(np.linalg.norm(num - ana) / np.linalg.norm(ana))


@pytest.mark.parametrize("model", list(MODELS))
@pytest.mark.parametrize("optical", [False, True])
@pytest.mark.parametrize("seed", range(2))
def test_free_point_every_key_and_every_intrinsic(tree, model, optical, seed):
    rng = np.random.default_rng(seed)
    cam = _chain(tree, rng)
    values = _values(rng, [cam])
    rot = optical_rotation("arm_camera_link", optical)
    t, _ = chain_pose(cam, values)
    # 0.7 m in front, well off the axis (r² ≈ 0.2), so that every distortion column is large against the
    # central differences' rounding (≈ 1e-8 px)
    ahead = rot.T @ np.array([0.25, -0.2, 0.7])
    values.insert(keys.L(0), se3.apply(t, ahead) + rng.normal(0, 0.01, 3))
    intr = Intrinsics(600.0, 610.0, 320.5, 241.0, model, MODELS[model])
    names = intr.names
    var = intrinsics_variable(1, "arm", intr, IntrinsicsConfig(fx=1.0, fy=1.0, cx=0.0, cy=0.0,
                                                               distortion_model=model, free=names))
    assert var is not None and var.names == names
    values.insert(var.key, intr.vector() * (1.0 + rng.normal(0, 0.01, len(names))))
    z = np.array([300.0, 250.0])
    for variable in (None, var):
        meas = PixelMeasurement(z, np.zeros(3), intr, rot, variable)
        obs = TargetObservation(cam, point_target(keys.L(0)), meas, np.eye(2))
        f = target_factor(obs, gtsam.noiseModel.Unit.Create(2), ChainCache())
        assert _relative_error(f, values) < 1e-6
    # each intrinsic's own column against its central difference (relative to that column)
    f = target_factor(TargetObservation(cam, point_target(keys.L(0)), PixelMeasurement(z, np.zeros(3), intr, rot,
                                                                                          var), np.eye(2)),
                      gtsam.noiseModel.Unit.Create(2))
    num, ana = numeric_jacobian(f, values), analytic_jacobian(f, values)
    for i, name in enumerate(names):
        col = ana.shape[1] - len(names) + i
        assert np.linalg.norm(num[:, col] - ana[:, col]) < 1e-6 * max(np.linalg.norm(ana[:, col]), 1e-9), name


def test_residual_is_the_projection(tree):
    rng = np.random.default_rng(4)
    cam = _chain(tree, rng)
    values = _values(rng, [cam])
    t, _ = chain_pose(cam, values)
    intr = Intrinsics(500.0, 500.0, 320.0, 240.0, "plumb_bob", (0.0,) * 5)
    rot = optical_rotation("arm_camera_link", None)  # not *_optical_frame: a REP 103 body frame
    values.insert(keys.L(0), se3.apply(t, np.array([1.0, -0.1, 0.2])))  # 1 m ahead, 0.1 m right, 0.2 m up
    meas = PixelMeasurement(np.zeros(2), np.zeros(3), intr, rot)
    r, _ = TargetObservation(cam, point_target(keys.L(0)), meas, np.eye(2)).evaluate(values, False)
    # right of the axis (body −y) is image right (u > cx), up (body +z) is image up (v < cy)
    assert np.allclose(r, [320.0 + 500.0 * 0.1, 240.0 - 500.0 * 0.2])


def test_attached_target_point_through_both_chains(tree):
    """A stand camera sees a point of a target on the arm: the target's chain (joints and the target's own
    origin offset) enters the Jacobian with the opposite sign of the camera's."""
    rng = np.random.default_rng(7)
    cam = _chain(tree, rng, "chest_camera_link")
    tgt = _chain(tree, rng, "arm_camera_link")  # the arm's flange stands in for a target frame
    values = _values(rng, [cam, tgt])
    tc, _ = chain_pose(cam, values)
    tt, _ = chain_pose(tgt, values)
    m = se3.apply(se3.inverse(tt), se3.apply(tc, np.array([0.9, 0.05, -0.1]))) + rng.normal(0, 0.01, 3)
    intr = Intrinsics(600.0, 600.0, 320.0, 240.0, "plumb_bob", MODELS["plumb_bob"])
    meas = PixelMeasurement(np.array([310.0, 250.0]), m, intr, optical_rotation("chest_camera_link", None))
    f = target_factor(TargetObservation(cam, chain_target(tgt), meas, np.eye(2)), gtsam.noiseModel.Unit.Create(2))
    assert _relative_error(f, values) < 1e-6
