"""Graph variables (ParamSpec's manifold operations) and the sparse marginal information."""

from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np
import pytest

from fg_calib import analysis
from fg_calib.graph import parameter_specs
from fg_calib.graph.marginals import marginal_information, touched_keys
from fg_calib.graph.params import with_zero
from fg_calib.robot import KinematicTree
from tests.synth import ARM, DEMO_URDF, THESIS_PARAMETERS, looking_poses, make_config, synth_problem, table_objects

PARAMETERS = [{"joint": "chest_camera_joint", "offset": "origin", "free": ["y", "yaw"]},
              {"joints": ARM[:2], "offset": "angle"},
              {"joint": "arm_camera_joint", "offset": "origin"}]


@pytest.fixture(scope="module")
def tree():
    return KinematicTree.load(DEMO_URDF)


def test_param_spec_round_trips(tree):
    rng = np.random.default_rng(0)
    specs = parameter_specs(make_config(PARAMETERS), tree)
    values = gtsam.Values()
    locals_ = {s.name: rng.normal(0.0, 0.1, len(s.free)) for s in specs}
    for s in specs:
        s.insert(values, locals_[s.name])
    for s in specs:
        assert np.allclose(s.local(values), locals_[s.name], rtol=0, atol=1e-12)
        value = s.value(values)
        assert value.shape == ((4, 4) if s.kind == "origin" else (1,))
        assert np.allclose(s.logmap_of(value), s.logmap(values), rtol=0, atol=1e-12)
        assert np.allclose(s.local_of(value), locals_[s.name], rtol=0, atol=1e-12)
        xi = s.logmap(values)
        assert np.allclose(xi[s.locked], 0.0, atol=1e-12)  # insert() leaves the locked axes at zero
        assert sorted([*s.tangent, *s.locked]) == list(range(s.dim))
    zero = with_zero(gtsam.Values(), specs)
    for s in specs:
        assert np.array_equal(s.logmap(zero), np.zeros(s.dim))
        assert np.array_equal(s.value(zero), np.eye(4) if s.kind == "origin" else np.zeros(1))


def test_local_derivative_is_the_derivative_under_right_retraction(tree):
    rng = np.random.default_rng(1)
    for s in parameter_specs(make_config(PARAMETERS), tree):
        values = gtsam.Values()
        s.insert(values, rng.normal(0.0, 0.3, len(s.free)))
        xi = s.logmap(values)
        base = s.value(values)
        eps = 1e-7
        numeric = np.zeros((s.dim, s.dim))
        for j in range(s.dim):
            step = np.zeros(s.dim)
            step[j] = eps
            moved = base @ gtsam.Pose3.Expmap(step).matrix() if s.kind == "origin" else base + step
            numeric[:, j] = (s.logmap_of(moved) - xi) / eps
        assert np.allclose(s.local_derivative(xi), numeric[s.tangent], atol=1e-6)
        assert np.allclose(s.local_derivative(xi, s.locked), numeric[s.locked], atol=1e-6)


def _dense_schur(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, keep: list[int],
                 others: list[int]) -> np.ndarray:
    """The reference: one dense Hessian of everything, Schur complement of the ``others``."""
    ordering = gtsam.Ordering()
    for k in keep + others:
        ordering.push_back(k)
    h, _ = graph.linearize(values).hessian(ordering)
    zero = values.zeroVectors()
    n = sum(len(zero.at(k)) for k in keep)
    return h[:n, :n] - h[:n, n:] @ np.linalg.solve(h[n:, n:], h[n:, :n])


@pytest.mark.parametrize("surface", [0.0, "estimate"])
def test_sparse_marginal_information_equals_the_dense_schur_complement(tree, surface):
    rng = np.random.default_rng(2)
    cfg = make_config(THESIS_PARAMETERS, objects={"surface_offset": surface})
    scenes = [(looking_poses(tree, 2, rng), table_objects(rng, 4)) for _ in range(3)]
    problem, specs = synth_problem(tree, cfg, scenes, rng=np.random.default_rng(3))
    values = problem.initial
    keep = problem.parameter_keys
    ref = _dense_schur(problem.data_graph, values, keep, problem.landmark_keys)
    info = marginal_information(problem.data_graph, values, keep)
    assert info.matrix.shape == ref.shape
    assert np.abs(info.matrix - ref).max() <= 1e-9 * np.abs(ref).max()
    # with priors: several graphs are their union
    full = _dense_schur(problem.graph, values, keep, problem.landmark_keys)
    both = marginal_information([problem.data_graph, problem.prior_graph], values, keep).matrix
    assert np.abs(both - full).max() <= 1e-9 * np.abs(full).max()
    # axes: the sub-block (the other axes of a kept variable are conditioned on)
    axes = analysis.calibration_axes(problem)
    pairs = [(a.key, a.index) for a in axes]
    idx = [info.offsets[k] + i for k, i in pairs]
    assert np.array_equal(info.block(pairs), info.matrix[np.ix_(idx, idx)])
    schur, _ = analysis.schur_information(problem, values, axes)
    assert np.abs(schur - ref[np.ix_(idx, idx)]).max() <= 1e-9 * np.abs(ref).max()
    if surface == "estimate":  # a radius eliminated along with the landmarks
        radius = list(problem.radius_keys.values())
        pkeys = [s.key for s in specs]
        ref_r = _dense_schur(problem.data_graph, values, pkeys, problem.landmark_keys + radius)
        got = marginal_information(problem.data_graph, values, pkeys).matrix
        assert np.abs(got - ref_r).max() <= 1e-9 * np.abs(ref_r).max()


def test_untouched_keys_get_zero_information(tree):
    rng = np.random.default_rng(4)
    cfg = make_config(THESIS_PARAMETERS)
    problem, specs = synth_problem(tree, cfg, [(looking_poses(tree, 2, rng), table_objects(rng, 3))])
    extra = parameter_specs(make_config([{"joint": "joint3", "offset": "origin"}]), tree)[0]
    extra = replace(extra, key=int(gtsam.symbol("o", 99)))
    assert extra.key not in touched_keys(problem.data_graph)
    values = with_zero(problem.initial, [extra])
    keep = [specs[0].key, extra.key, specs[-1].key]
    info = marginal_information(problem.data_graph, values, keep)
    o = info.offsets[extra.key]
    assert info.matrix.shape == (18, 18) and o == 6
    assert not info.matrix[o:o + 6].any() and not info.matrix[:, o:o + 6].any()
    ref = _dense_schur(problem.data_graph, problem.initial, [keep[0], keep[2]], problem.landmark_keys)
    sel = [*range(6), *range(12, 18)]
    assert np.abs(info.matrix[np.ix_(sel, sel)] - ref).max() <= 1e-9 * np.abs(ref).max()


def test_problem_reads_landmarks_and_radii(tree):
    rng = np.random.default_rng(5)
    cfg = make_config(THESIS_PARAMETERS, objects={"surface_offset": "estimate"})
    problem, _ = synth_problem(tree, cfg, [(looking_poses(tree, 2, rng), table_objects(rng, 3))])
    values = problem.initial
    pos = problem.landmark_positions(values)
    assert pos.shape == (len(problem.landmark_keys), 3)
    assert np.array_equal(pos[1], values.atPoint3(problem.landmark_keys[1]))
    assert problem.radii(values) == {lab: float(values.atVector(k)[0]) for lab, k in problem.radius_keys.items()}
    marg = gtsam.Marginals(problem.graph, values)
    k = problem.landmark_keys[0]
    assert analysis.landmark_sigmas(problem, values)[0] == pytest.approx(
        np.sqrt(np.trace(marg.marginalCovariance(k)) / 3), rel=1e-12)
    assert len(problem.radius_priors.keys()) == len(problem.radius_keys)
