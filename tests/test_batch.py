"""graph/batch.py: the segment factors' shared evaluation gives each factor what it computes on its own (1e-12),
only inside the prepare window and only for that very Values object; the solve takes the same steps with it."""

from functools import partial
from pathlib import Path

import gtsam
import numpy as np
import pytest

from fg_calib.graph import keys
from fg_calib.graph import segment as segment_module
from fg_calib.graph.batch import SegmentBatch
from fg_calib.graph.factors import build_chain_model, chain_pose
from fg_calib.graph.segment import CurvatureSwitch, Kernel, segment_evaluate, segment_factor, segment_views
from fg_calib.robot import KinematicTree
from fg_calib.solve import LAMBDA_INITIAL, LevenbergMarquardt, solve
from tests.helpers import analytic_jacobian, numeric_jacobian
from tests.synth import ARM, DEMO_URDF, looking_poses, make_config, synth_problem, table_objects

PANDA = Path(__file__).resolve().parents[2] / "shared" / "robots" / "panda.urdf"


@pytest.fixture(scope="module")
def tree():
    return KinematicTree.load(DEMO_URDF)


def _segments(tree, rng, n_segments=4):
    """Segments of two chain structures (the arm camera with an origin and angle offsets, the chest camera
    with an origin offset), each seeing 3 landmarks in 5 views (one landmark twice), a radius variable for
    some views and fixed offsets for the others, random whitening; and values away from zero."""
    values = gtsam.Values()
    values.insert(keys.O(0), gtsam.Pose3.Expmap(rng.normal(0, 0.05, 6)))
    values.insert(keys.O(1), gtsam.Pose3.Expmap(rng.normal(0, 0.05, 6)))
    for i, _ in enumerate(ARM):
        values.insert(keys.A(i), np.array([rng.normal(0, 0.02)]))
    values.insert(keys.R(0), np.array([0.035]))
    arm = {"origin": {"arm_camera_joint": keys.O(0)}, "angle": {j: keys.A(i) for i, j in enumerate(ARM)}}
    chest = {"origin": {"chest_camera_joint": keys.O(1)}, "angle": {}}
    out, lm = [], 0
    for s in range(n_segments):
        frame, ks = ("arm_camera_link", arm) if s % 2 == 0 else ("chest_camera_link", chest)
        q = {j: float(rng.uniform(-1.0, 1.0)) for j in ARM}
        model = build_chain_model(tree.chain(frame), q, tree, ks["origin"], ks["angle"])
        t, _ = chain_pose(model, values)
        for i in range(3):
            values.insert(keys.L(lm + i), t[:3, 3] + t[:3, :3] @ rng.normal([0.6, 0, 0], 0.1))
        white = [gtsam.noiseModel.Gaussian.Covariance(np.diag(rng.uniform(1e-5, 4e-5, 3)) + 2e-6).R()
                 for _ in range(5)]
        out.append(segment_views(model, [keys.L(lm + i % 3) for i in range(5)], rng.normal(0, 0.3, (5, 3)), white,
                                 [keys.R(0) if i % 2 else 0.02 for i in range(5)]))
        lm += 3
    return out, values


def _graph(segments, kernel, curvature=None):
    batch = SegmentBatch(segments, kernel, curvature)
    graph = gtsam.NonlinearFactorGraph()
    plain = gtsam.NonlinearFactorGraph()
    for i, views in enumerate(segments):
        graph.add(segment_factor(views, kernel, None, curvature, partial(batch.serve, i)))
        plain.add(segment_factor(views, kernel, None, curvature))
    return batch, graph, plain


def _count_own(monkeypatch):
    calls = []
    monkeypatch.setattr(segment_module, "segment_evaluate", lambda *a: calls.append(1) or segment_evaluate(*a))
    return calls


def _close(a, b):
    scale = max(1.0, float(np.abs(b).max()))
    return np.abs(np.asarray(a) - np.asarray(b)).max() <= 1e-12 * scale


def _assert_same(graph, plain, values):
    for i in range(graph.size()):
        a, b = graph.at(i).linearize(values).jacobian()
        pa, pb = plain.at(i).linearize(values).jacobian()
        assert a.shape == pa.shape and _close(a, pa) and _close(b, pb)
        assert _close(graph.at(i).error(values), plain.at(i).error(values))


@pytest.mark.parametrize("kind,curved", [("none", False), ("huber", False), ("cauchy", False), ("huber", True)])
def test_served_results_equal_the_factors_own(tree, monkeypatch, kind, curved):
    """Inside the window, for the values prepared: every factor's Jacobian, rows and error equal the factor
    evaluating itself (1e-12), with no evaluation of its own (a cache hit), for kernels and the curvature rows."""
    segments, values = _segments(tree, np.random.default_rng(3))
    residuals = np.concatenate([segment_evaluate(v, values, False).residual for v in segments])
    k = float(np.median(np.linalg.norm(residuals, axis=1))) * 200.0  # some views beyond k (whitened), some inside
    switch = CurvatureSwitch()
    switch.set(curved)
    batch, graph, plain = _graph(segments, Kernel(kind, k), switch)
    own = _count_own(monkeypatch)
    expected = [(plain.at(i).linearize(values).jacobian(), plain.at(i).error(values)) for i in range(plain.size())]
    own.clear()
    with batch.prepared(values, True):
        got = [(graph.at(i).linearize(values).jacobian(), graph.at(i).error(values)) for i in range(graph.size())]
        error = graph.error(values)
    assert not own  # every call served from the batch
    for ((a, b), e), ((pa, pb), pe) in zip(got, expected):
        assert _close(a, pa) and _close(b, pb) and _close(e, pe)
    with batch.prepared(values, False):
        error_only = graph.error(values)
    assert not own
    assert _close(error, plain.error(values)) and _close(error_only, plain.error(values))


def test_other_values_and_calls_outside_the_window_evaluate_themselves(tree, monkeypatch):
    """A cache miss gives the uncached numbers: another point, a copy of the prepared values (another object),
    the prepared values outside the window, a linearisation in an error-only window, the curvature switched."""
    segments, values = _segments(tree, np.random.default_rng(5))
    switch = CurvatureSwitch()
    batch, graph, plain = _graph(segments, Kernel("huber", 1.0), switch)
    moved = gtsam.Values(values)
    moved.update(keys.A(2), np.array([0.05]))  # every arm chain changes
    own = _count_own(monkeypatch)
    with batch.prepared(values, True):
        _assert_same(graph, plain, moved)
        _assert_same(graph, plain, gtsam.Values(values))
        switch.set(True)
        _assert_same(graph, plain, values)
        switch.set(False)
    n = len(own)
    assert n == 3 * 4 * len(segments)  # each check: linearize + error of both graphs
    _assert_same(graph, plain, values)
    assert len(own) == n + 4 * len(segments)
    with batch.prepared(values, False):
        a, _ = graph.at(0).linearize(values).jacobian()
        assert _close(a, plain.at(0).linearize(values).jacobian()[0])
    assert len(own) == n + 4 * len(segments) + 2


def test_served_jacobian_against_central_differences(tree):
    """The served Jacobian (whitened, no kernel) against central differences of the factor (which evaluate at
    retracted values, other objects: the factor's own path)."""
    segments, values = _segments(tree, np.random.default_rng(7))
    batch, graph, _ = _graph(segments, Kernel("none"))
    for i in range(graph.size()):
        with batch.prepared(values, True):
            a = analytic_jacobian(graph.at(i), values)
        n = numeric_jacobian(graph.at(i), values)
        assert a.shape == n.shape
        assert np.abs(a - n).max() < 1e-6 * max(1.0, np.abs(n).max())


def test_prismatic_term_served_like_the_factors_own():
    if not PANDA.exists():
        pytest.skip("../shared/robots/panda.urdf is absent")
    tree = KinematicTree.load(PANDA)
    rng = np.random.default_rng(3)
    values = gtsam.Values()
    values.insert(keys.O(0), gtsam.Pose3.Expmap(rng.normal(0, 0.05, 6)))
    values.insert(keys.A(0), np.array([0.01]))
    values.insert(keys.A(1), np.array([0.05]))
    segments = []
    for s in range(3):
        q = {f"panda_joint{i}": float(rng.uniform(-1, 1)) for i in range(1, 8)} | {"panda_finger_joint1": 0.02}
        model = build_chain_model(tree.chain("panda_leftfinger"), q, tree, {"panda_hand_joint": keys.O(0)},
                                  {"panda_finger_joint1": keys.A(0), "panda_joint4": keys.A(1)})
        t, _ = chain_pose(model, values)
        values.insert(keys.L(s), t[:3, 3] + t[:3, :3] @ np.array([0.5, 0.1, 0.0]))
        segments.append(segment_views(model, [keys.L(s)] * 2, rng.normal(0, 0.3, (2, 3)), [np.eye(3) * 100.0] * 2,
                                      [0.02, 0.02]))
    batch, graph, plain = _graph(segments, Kernel("none"))
    with batch.prepared(values, True):
        _assert_same(graph, plain, values)
        a = analytic_jacobian(graph.at(1), values)
    assert np.abs(a - numeric_jacobian(graph.at(1), values)).max() < 1e-6 * np.abs(a).max()


@pytest.fixture(scope="module")
def synthetic(tree):
    rng = np.random.default_rng(11)
    scenes = [(looking_poses(tree, 3, rng), table_objects(rng, 4)) for _ in range(3)]
    params = [{"joint": "chest_camera_joint", "offset": "origin", "free": ["x", "y", "z"]},
              {"joints": ARM[:5], "offset": "angle"}, {"joint": "arm_camera_joint", "offset": "origin"}]
    return scenes, params


@pytest.mark.parametrize("curvature", [False, True])
def test_solve_with_prepare_takes_the_same_steps(tree, synthetic, curvature):
    """solve with Problem.prepare against without: the same iterations, error and values (1e-12), radii
    estimated, a robust kernel active (and its curvature rows); LM's error and damping per iteration."""
    scenes, params = synthetic
    cfg = make_config(params, solver={"robust": "huber", "robust_k": 1.0, "robust_curvature": curvature},
                      objects={"surface_offset": "estimate"})
    problem, _ = synth_problem(tree, cfg, scenes, rng=np.random.default_rng(2))
    assert problem.batch is not None and problem.radius_keys
    plain = solve(problem.graph, problem.initial, cfg.solver, None, problem.settled)
    fast = solve(problem.graph, problem.initial, cfg.solver, None, problem.settled, problem.prepare)
    assert fast.iterations == plain.iterations > 1
    assert abs(fast.final_error - plain.final_error) <= 1e-12 * plain.final_error
    assert np.abs(plain.values.localCoordinates(fast.values).vector()).max() < 1e-12
    ours = LevenbergMarquardt(problem.graph, problem.initial, LAMBDA_INITIAL, problem.prepare)
    theirs = LevenbergMarquardt(problem.graph, problem.initial, LAMBDA_INITIAL)
    for _ in range(3):
        ours.iterate()
        theirs.iterate()
        assert abs(ours.error() - theirs.error()) <= 1e-12 * theirs.error()
        assert ours.lambda_() == pytest.approx(theirs.lambda_(), rel=1e-12)


def test_problem_residuals_and_jacobians_in_one_pass(tree, synthetic):
    """Problem.observation_residuals and segment_jacobians (batched) equal segment_evaluate per segment."""
    scenes, params = synthetic
    cfg = make_config(params, objects={"surface_offset": "estimate"})
    problem, _ = synth_problem(tree, cfg, scenes, rng=np.random.default_rng(4))
    values = problem.initial
    res = problem.observation_residuals(values)
    for views, rows, jac in zip(problem.segments, problem.segment_rows, problem.segment_jacobians(values)):
        own = segment_evaluate(views, values, True)
        assert _close(res[rows], own.residual) and _close(jac.residual, own.residual)
        for a, b in ((jac.d_landmark, own.d_landmark), (jac.d_terms, own.d_terms), (jac.d_radius, own.d_radius)):
            assert a.shape == b.shape and _close(a, b)


def test_data_information_is_reused_only_for_the_same_values(tree, synthetic):
    """Problem.data_information: marginal_information of the data graph; the memo answers only for values
    equal to the last ones (a change made in place to the very same object is seen)."""
    from fg_calib.graph.marginals import marginal_information

    scenes, params = synthetic
    problem, specs = synth_problem(tree, make_config(params), scenes, rng=np.random.default_rng(6))
    values = gtsam.Values(problem.initial)
    keys_ = [s.key for s in specs]
    first = problem.data_information(values, keys_)
    assert problem.data_information(gtsam.Values(values), keys_) is first
    assert np.array_equal(first.matrix, marginal_information(problem.data_graph, values, keys_).matrix)
    values.update(specs[1].key, np.array([0.01]))  # in place: the same object, other numbers
    moved = problem.data_information(values, keys_)
    assert moved is not first
    assert np.abs(moved.matrix - marginal_information(problem.data_graph, values, keys_).matrix).max() \
        <= 1e-12 * np.abs(moved.matrix).max()
    assert problem.data_information(values, keys_[:2]) is not moved  # other keys


def test_chain_models_in_one_pass_equal_one_by_one(tree):
    """factors.build_chain_models: per joint vector exactly build_chain_model's fixed parts and terms (the
    demo's arm chain; the panda's, with a prismatic finger, when ../shared has it)."""
    from fg_calib.graph.factors import build_chain_models

    rng = np.random.default_rng(9)
    cases = [(tree, "arm_camera_link", ARM, {"arm_camera_joint": keys.O(0)}, {j: keys.A(i) for i, j in enumerate(ARM)})]
    if PANDA.exists():
        panda = KinematicTree.load(PANDA)
        cases.append((panda, "panda_leftfinger", [f"panda_joint{i}" for i in range(1, 8)] + ["panda_finger_joint1"],
                      {"panda_hand_joint": keys.O(0)}, {"panda_finger_joint1": keys.A(0), "panda_joint4": keys.A(1)}))
    for t, frame, joints, origin_key, angle_key in cases:
        qs = [{j: float(rng.uniform(-1.0, 1.0)) * (0.02 if "finger" in j else 1.0) for j in joints} for _ in range(4)]
        chain = t.chain(frame)
        for one, model in zip([build_chain_model(chain, q, t, origin_key, angle_key) for q in qs],
                              build_chain_models(chain, qs, t, origin_key, angle_key)):
            assert len(one.fixed) == len(model.fixed)
            assert all(np.array_equal(a, b) for a, b in zip(one.fixed, model.fixed))
            assert [(a.kind, a.key) for a in one.terms] == [(b.kind, b.key) for b in model.terms]
            assert all(np.array_equal(a, b) for a, b in zip(one.skews2, model.skews2))


@pytest.mark.parametrize("model,static,across,view_sigma", [("isotropic", 0.0, None, 0.0), ("stereo", 0.0, None, 0.002),
                                                            ("stereo", 0.3, 0.1, 0.0), ("isotropic", 0.2, 0.5, 0.001)])
def test_view_covariances_stacked_equal_one_by_one(model, static, across, view_sigma):
    from fg_calib.config import NoiseConfig
    from fg_calib.graph.factors import view_covariance, view_covariances

    noise = NoiseConfig(model=model, sigma=0.004, sigma_lateral=0.003, range_a=0.002, range_b=0.004,
                        static_share=static, static_share_across=across, view_sigma=view_sigma)
    rng = np.random.default_rng(1)
    z, n = rng.normal([1.0, 0.0, 0.0], 0.6, (40, 3)), rng.integers(0, 30, 40)
    assert np.array_equal(view_covariances(noise, z, n), [view_covariance(noise, a, int(b)) for a, b in zip(z, n)])
