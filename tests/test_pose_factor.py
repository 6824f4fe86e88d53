"""The 6-DOF pose observation (graph/poses.py): residual and analytic Jacobians against central differences."""

from pathlib import Path

import gtsam
import numpy as np
import pytest

from fg_calib.graph import keys
from fg_calib.graph.factors import PRISMATIC, REVOLUTE, ChainCache, ChainModel, ChainTerm, build_chain_model, chain_pose
from fg_calib.graph.poses import PoseMeasurement, inverse, pose_differences, pose_factor, relative_poses
from fg_calib.graph.targets import TargetObservation, chain_target, pose_target, target_factor
from fg_calib.robot import KinematicTree
from tests.helpers import analytic_jacobian, numeric_jacobian

DEMO = Path(__file__).resolve().parents[1] / "data" / "demo" / "robot.urdf"
UNIT6 = gtsam.noiseModel.Unit.Create(6)


def _random_pose(rng, rot=0.2, trans=0.05):
    return gtsam.Pose3.Expmap(np.concatenate([rng.normal(0, rot, 3), rng.normal(0, trans, 3)]))


def _relative_error(a, n):
    return np.abs(a - n).max() / max(np.abs(n).max(), 1.0)


@pytest.fixture(scope="module")
def tree():
    return KinematicTree.load(DEMO)


def _chains(tree, rng):
    """Camera: the chest camera (its mount a Pose3); target: a frame on the arm's camera mount (the arm's
    angle offsets, a Pose3 on joint3 and the mount's Pose3). No variable shared."""
    q = {f"joint{i}": float(rng.uniform(-1.2, 1.2)) for i in range(1, 7)}
    cam = build_chain_model(tree.chain("chest_camera_link"), q, tree, {"chest_camera_joint": keys.O(0)}, {})
    tgt = build_chain_model(tree.chain("arm_camera_link"), q, tree,
                            {"arm_camera_joint": keys.O(1), "joint3": keys.O(2)},
                            {f"joint{i}": keys.A(i) for i in range(1, 7)})
    values = gtsam.Values()
    for k in (keys.O(0), keys.O(1), keys.O(2)):
        values.insert(k, _random_pose(rng))
    for i in range(1, 7):
        values.insert(keys.A(i), np.array([rng.normal(0, 0.1)]))
    return cam, tgt, values


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("cached", [False, True])
def test_attached_target_jacobians(tree, seed, cached):
    rng = np.random.default_rng(seed)
    cam, tgt, values = _chains(tree, rng)
    c, _ = chain_pose(cam, values)
    t, _ = chain_pose(tgt, values)
    z = (inverse(c) @ t) @ _random_pose(rng, 0.05, 0.02).matrix()  # a measurement near the prediction
    f = pose_factor(UNIT6, cam, tgt, None, z, ChainCache() if cached else None)
    a, n = analytic_jacobian(f, values), numeric_jacobian(f, values)
    assert a.shape == n.shape == (6, 6 + 6 + 6 + 6)
    assert _relative_error(a, n) < 1e-6


@pytest.mark.parametrize("seed", range(3))
def test_fixed_target_jacobians(tree, seed):
    """A board on the table (a fixed landmark's Pose3) seen by the arm camera: its angle offsets, its mount."""
    rng = np.random.default_rng(10 + seed)
    _, cam, values = _chains(tree, rng)
    c, _ = chain_pose(cam, values)
    board = gtsam.Pose3(c) * gtsam.Pose3(gtsam.Rot3.Rodrigues(*rng.normal(0, 1, 3)), rng.normal([0, 0, 0.6], 0.1))
    values.insert(keys.L(0), board)
    z = (inverse(c) @ board.matrix()) @ _random_pose(rng, 0.1, 0.03).matrix()
    f = pose_factor(UNIT6, cam, None, keys.L(0), z)
    a, n = analytic_jacobian(f, values), numeric_jacobian(f, values)
    assert a.shape == (6, 6 + 6 + 6 + 6)
    assert _relative_error(a, n) < 1e-6


def test_shared_variable_and_prismatic_terms():
    """A variable on both chains (a shared joint's angle offset) gets the sum of both blocks; prismatic and
    revolute angle offsets on arbitrary axes."""
    rng = np.random.default_rng(5)

    def fixed(n):
        return tuple(_random_pose(rng, 1.0, 0.3).matrix() for _ in range(n))

    axis = rng.normal(size=3)
    shared = ChainTerm(REVOLUTE, keys.A(0), axis / np.linalg.norm(axis))
    slide = ChainTerm(PRISMATIC, keys.A(1), np.array([0.0, 0.0, 1.0]))
    cam = ChainModel(fixed(3), (shared, ChainTerm(0, keys.O(0), np.zeros(3))))
    tgt = ChainModel(fixed(4), (shared, slide, ChainTerm(0, keys.O(1), np.zeros(3))))
    values = gtsam.Values()
    values.insert(keys.A(0), np.array([0.3]))
    values.insert(keys.A(1), np.array([0.02]))
    values.insert(keys.O(0), _random_pose(rng))
    values.insert(keys.O(1), _random_pose(rng))
    c, _ = chain_pose(cam, values)
    t, _ = chain_pose(tgt, values)
    z = inverse(c) @ t @ _random_pose(rng, 0.1, 0.05).matrix()
    f = pose_factor(UNIT6, cam, tgt, None, z)
    assert list(f.keys()) == [keys.A(0), keys.O(0), keys.A(1), keys.O(1)]
    assert _relative_error(analytic_jacobian(f, values), numeric_jacobian(f, values)) < 1e-6


def test_residual_is_zero_at_the_measurement_and_the_metrics():
    """r = 0 when z is the prediction; a known error gives its position and angle differences."""
    rng = np.random.default_rng(2)
    cam = ChainModel((np.eye(4), np.eye(4)), (ChainTerm(0, keys.O(0), np.zeros(3)),))
    values = gtsam.Values()
    values.insert(keys.O(0), _random_pose(rng, 0.5, 1.0))
    board = _random_pose(rng, 1.0, 1.0)
    values.insert(keys.L(0), board)
    c, _ = chain_pose(cam, values)
    z = relative_poses([c], [board.matrix()])[0]
    f = pose_factor(UNIT6, cam, None, keys.L(0), z)
    assert np.abs(f.unwhitenedError(values)).max() < 1e-12
    err = gtsam.Pose3(gtsam.Rot3.Rodrigues(0.0, 0.0, 1e-4), np.array([0.0, 0.003, 0.004])).matrix()
    pos, ang = pose_differences(z[None], (z @ err)[None])
    assert pos[0] == pytest.approx(np.linalg.norm(z[:3, :3] @ [0.0, 0.003, 0.004]), rel=1e-12)
    assert ang[0] == pytest.approx(1e-4, rel=1e-9)


@pytest.mark.parametrize("attached", [True, False])
def test_pose_measurement_in_the_generic_factor(tree, attached):
    """PoseMeasurement plugged into graph/targets.py's factor: the same residual as pose_factor, and its
    Jacobians against central differences (an attached target's chain, or a fixed target's Pose3)."""
    rng = np.random.default_rng(21 if attached else 22)
    cam, tgt, values = _chains(tree, rng)
    if attached:
        target = chain_target(tgt)
        t, _ = chain_pose(tgt, values)
    else:
        t = _random_pose(rng, 1.0, 0.5).matrix()
        values.insert(keys.T(0), gtsam.Pose3(t))
        target = pose_target(keys.T(0))
    c, _ = chain_pose(cam, values)
    z = inverse(c) @ t @ _random_pose(rng, 0.05, 0.02).matrix()
    f = target_factor(TargetObservation(cam, target, PoseMeasurement(z), np.eye(6)), UNIT6)
    plain = pose_factor(UNIT6, cam, tgt if attached else None, None if attached else keys.T(0), z)
    assert np.abs(f.unwhitenedError(values) - plain.unwhitenedError(values)).max() < 1e-12
    a, n = analytic_jacobian(f, values), numeric_jacobian(f, values)
    assert a.shape == n.shape == (6, 6 + (6 + 6 + 6 if attached else 6))  # camera mount; target chain or Pose3
    assert _relative_error(a, n) < 1e-6
