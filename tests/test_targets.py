"""graph/targets.py: the generic observation factor's analytic Jacobians against central differences, for
every target kind (attached point with estimated target axes, fixed point, fixed rigid target, a free
point), with angle offsets on both chains (a shared joint among them) and a prismatic term."""

import gtsam
import numpy as np
import pytest

from fg_calib import se3
from fg_calib.graph import keys
from fg_calib.graph.factors import POSE, PRISMATIC, REVOLUTE, ChainCache, ChainModel, ChainTerm, observation_factor
from fg_calib.graph.targets import (
    PointMeasurement,
    TargetObservation,
    chain_target,
    point_target,
    pose_target,
    relative_pose,
    target_factor,
)
from tests.helpers import analytic_jacobian, numeric_jacobian

SHARED = keys.A(1)  # a joint on both chains (before they branch): one joint, one axis
SHARED_AXIS = np.array([0.0, 0.6, 0.8])


def _pose(rng, rot=0.6, trans=0.3):
    return se3.xyz_rpy_to_matrix(rng.normal(0, trans, 3), rng.normal(0, rot, 3))


def _axis(rng):
    a = rng.normal(size=3)
    return a / np.linalg.norm(a)


def _chain(rng, terms):
    return ChainModel(tuple(_pose(rng) for _ in range(len(terms) + 1)), tuple(terms))


def _values(rng, models, extra=()):
    values = gtsam.Values()
    for m in models:
        for t in m.terms:
            if values.exists(t.key):
                continue
            if t.kind == POSE:
                values.insert(t.key, gtsam.Pose3.Expmap(np.concatenate([rng.normal(0, 0.1, 3),
                                                                         rng.normal(0, 0.05, 3)])))
            else:
                values.insert(t.key, np.array([rng.normal(0, 0.2)]))
    for key, value in extra:
        values.insert(key, value)
    return values


def _camera(rng):
    return _chain(rng, [ChainTerm(REVOLUTE, SHARED, SHARED_AXIS), ChainTerm(PRISMATIC, keys.A(2), _axis(rng)),
                        ChainTerm(REVOLUTE, keys.A(3), _axis(rng)), ChainTerm(POSE, keys.O(4), np.zeros(3))])


def _check(obs, values):
    unit = gtsam.noiseModel.Unit.Create(obs.measurement.dim)
    f = target_factor(obs, unit, ChainCache())
    num, ana = numeric_jacobian(f, values), analytic_jacobian(f, values)
    assert np.linalg.norm(num - ana) < 1e-6 * np.linalg.norm(ana)
    assert np.abs(ana).max() > 1e-3  # the test moves something


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("radius", ["fixed", "variable"])
def test_attached_point_with_free_target_axes(seed, radius):
    rng = np.random.default_rng(seed)
    cam = _camera(rng)
    tgt = _chain(rng, [ChainTerm(REVOLUTE, SHARED, SHARED_AXIS), ChainTerm(PRISMATIC, keys.A(5), _axis(rng)),
                       ChainTerm(REVOLUTE, keys.A(6), _axis(rng)), ChainTerm(POSE, keys.O(7), np.zeros(3))])
    extra = [(keys.R(0), np.array([0.02]))] if radius == "variable" else []
    values = _values(rng, [cam, tgt], extra)
    m = rng.normal(0, 0.1, 3)
    meas = PointMeasurement(rng.normal(0, 0.5, 3), m, 0.03, keys.R(0) if radius == "variable" else None)
    _check(TargetObservation(cam, chain_target(tgt), meas, np.eye(3)), values)


def test_shared_prefix_cancels():
    """A joint both chains pass through first moves camera and target alike: G does not depend on it."""
    rng = np.random.default_rng(7)
    first = _pose(rng)
    cam = ChainModel((first, _pose(rng)), (ChainTerm(REVOLUTE, SHARED, np.array([0.0, 0.0, 1.0])),))
    tgt = ChainModel((first, _pose(rng)), (ChainTerm(REVOLUTE, SHARED, np.array([0.0, 0.0, 1.0])),))
    values = _values(rng, [cam, tgt])
    rel = relative_pose(cam, chain_target(tgt), values, True)
    assert np.abs(rel.jacobians[SHARED]).max() < 1e-12


@pytest.mark.parametrize("seed", range(4))
def test_fixed_point(seed):
    rng = np.random.default_rng(seed)
    cam = _camera(rng)
    values = _values(rng, [cam], [(keys.T(0), rng.normal(0, 1.0, 3))])
    meas = PointMeasurement(rng.normal(0, 0.5, 3), np.zeros(3), 0.02)
    _check(TargetObservation(cam, point_target(keys.T(0)), meas, np.eye(3)), values)


@pytest.mark.parametrize("seed", range(4))
def test_fixed_rigid_target(seed):
    rng = np.random.default_rng(seed)
    cam = _camera(rng)
    values = _values(rng, [cam], [(keys.T(1), gtsam.Pose3(_pose(rng)))])
    meas = PointMeasurement(rng.normal(0, 0.5, 3), rng.normal(0, 0.1, 3))
    _check(TargetObservation(cam, pose_target(keys.T(1)), meas, np.eye(3)), values)


@pytest.mark.parametrize("seed", range(3))
def test_free_point_matches_todays_factor(seed):
    """A Point3 target through the generic factor is today's observation factor, residual and Jacobian."""
    rng = np.random.default_rng(seed)
    cam = _camera(rng)
    lm = rng.normal(0, 1.0, 3)
    values = _values(rng, [cam], [(keys.L(0), lm), (keys.R(0), np.array([0.03]))])
    z = rng.normal(0, 0.5, 3)
    unit = gtsam.noiseModel.Unit.Create(3)
    ours = target_factor(TargetObservation(cam, point_target(keys.L(0)), PointMeasurement(z, np.zeros(3), 0.0,
                                                                                           keys.R(0)), np.eye(3)), unit)
    today = observation_factor(unit, keys.L(0), cam, z, keys.R(0))
    assert np.allclose(ours.unwhitenedError(values), today.unwhitenedError(values), atol=1e-14)
    a, b = analytic_jacobian(ours, values), analytic_jacobian(today, values)
    order_ours, order_today = list(ours.keys()), list(today.keys())
    cols_ours = _columns(order_ours, values)
    cols_today = _columns(order_today, values)
    for k in order_today:
        assert np.allclose(a[:, cols_ours[k]], b[:, cols_today[k]], atol=1e-12)
    _check(TargetObservation(cam, point_target(keys.L(0)), PointMeasurement(z, np.zeros(3), 0.0, keys.R(0)),
                             np.eye(3)), values)


def _columns(order, values):
    zero, out, pos = values.zeroVectors(), {}, 0
    for k in order:
        n = len(zero.at(k))
        out[k] = slice(pos, pos + n)
        pos += n
    return out
