"""Every factor's analytic Jacobian against central differences, at random points."""

from pathlib import Path

import gtsam
import numpy as np
import pytest

from fg_calib.config import NoiseConfig
from fg_calib.graph import factors as factors_module
from fg_calib.graph import keys
from fg_calib.graph.factors import ChainCache, build_chain_model, chain_pose, observation_factor, view_covariance
from fg_calib.graph.params import ParamSpec, barrier_error, barrier_factor
from fg_calib.robot import KinematicTree, Offsets
from tests.helpers import analytic_jacobian, numeric_jacobian

DEMO = Path(__file__).resolve().parents[1] / "data" / "demo" / "robot.urdf"
UNIT3 = gtsam.noiseModel.Unit.Create(3)


def _random_pose(rng, rot=0.2, trans=0.05):
    return gtsam.Pose3.Expmap(np.concatenate([rng.normal(0, rot, 3), rng.normal(0, trans, 3)]))


@pytest.fixture(scope="module")
def tree():
    return KinematicTree.load(DEMO)


def _setup(tree, rng, with_angles=True, with_origin=True):
    chain = tree.chain("arm_camera_link")
    origin_key = {"arm_camera_joint": keys.O(0), "joint3": keys.O(1)} if with_origin else {}
    angle_key = {f"joint{i}": keys.A(i) for i in range(1, 7)} if with_angles else {}
    q = {f"joint{i}": float(rng.uniform(-1.2, 1.2)) for i in range(1, 7)}
    model = build_chain_model(chain, q, tree, origin_key, angle_key)
    values = gtsam.Values()
    for k in origin_key.values():
        values.insert(k, _random_pose(rng))
    for k in angle_key.values():
        values.insert(k, np.array([rng.normal(0, 0.1)]))
    return chain, q, model, values, origin_key, angle_key


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("radius_mode", ["fixed", "variable", "zero"])
@pytest.mark.parametrize("cached", [False, True])
def test_observation_factor_jacobians(tree, seed, radius_mode, cached):
    """With a ChainCache too: central differences move one variable at a time, so every evaluation
    meets a cache entry made at other values (it must miss, never return a stale chain)."""
    rng = np.random.default_rng(seed)
    _, _, model, values, _, _ = _setup(tree, rng)
    t, _ = chain_pose(model, values)
    lm = t[:3, 3] + t[:3, :3] @ np.array([0.6, 0.1, -0.2]) + rng.normal(0, 0.05, 3)
    values.insert(keys.L(0), lm)
    if radius_mode == "variable":
        values.insert(keys.R(0), np.array([0.035]))
        radius = keys.R(0)
    else:
        radius = 0.04 if radius_mode == "fixed" else 0.0
    f = observation_factor(UNIT3, keys.L(0), model, rng.normal(0, 0.5, 3), radius, ChainCache() if cached else None)
    a = analytic_jacobian(f, values)
    n = numeric_jacobian(f, values)
    assert a.shape == n.shape == (3, 3 + 2 * 6 + 6 + (1 if radius_mode == "variable" else 0))
    assert np.abs(a - n).max() < 1e-6


def test_chain_cache_shares_one_chain_and_never_goes_stale(tree, monkeypatch):
    """Two objects seen from one still segment share a chain model: with one cache, their residuals at
    changing values equal the uncached ones exactly, and each chain is evaluated once per values."""
    rng = np.random.default_rng(11)
    _, _, model, values, _, _ = _setup(tree, rng)
    evaluate = factors_module.evaluate_chain
    cache = ChainCache()
    t, _ = chain_pose(model, values)
    factors = []
    for i in range(2):
        values.insert(keys.L(i), t[:3, 3] + t[:3, :3] @ rng.normal([0.6, 0, 0], 0.1))
        z = rng.normal(0, 0.3, 3)
        factors.append((observation_factor(UNIT3, keys.L(i), model, z, 0.03, cache),
                        observation_factor(UNIT3, keys.L(i), model, z, 0.03)))
    evaluations = []
    monkeypatch.setattr(factors_module, "evaluate_chain", lambda *a: evaluations.append(1) or evaluate(*a))
    for step in range(4):
        for cached, plain in factors:
            assert np.array_equal(cached.unwhitenedError(values), plain.unwhitenedError(values))
        values.update(keys.A(3), np.array([0.01 * step]))  # every chain through joint 3 changes
    assert len(evaluations) == 4 + 8  # cached: once per values for both factors; uncached: every call


def test_chain_model_matches_fk_with_offsets(tree):
    """The folded chain F0·V1·…·Fk equals the robot's FK with the same offsets (independent path)."""
    rng = np.random.default_rng(7)
    _, q, model, values, origin_key, angle_key = _setup(tree, rng)
    offsets = Offsets(origin={j: values.atPose3(k).matrix() for j, k in origin_key.items()},
                      angle={j: float(values.atVector(k)[0]) for j, k in angle_key.items()})
    t, _ = chain_pose(model, values)
    assert np.abs(t - tree.fk("arm_camera_link", q, offsets)).max() < 1e-12


def test_prismatic_angle_offset_jacobian():
    tree = KinematicTree.load(Path(__file__).resolve().parents[1].parent / "shared" / "robots" / "panda.urdf") \
        if (Path(__file__).resolve().parents[1].parent / "shared" / "robots" / "panda.urdf").exists() else None
    if tree is None:
        pytest.skip("../shared/robots/panda.urdf is absent")
    rng = np.random.default_rng(3)
    chain = tree.chain("panda_leftfinger")
    q = {f"panda_joint{i}": float(rng.uniform(-1, 1)) for i in range(1, 8)} | {"panda_finger_joint1": 0.02}
    model = build_chain_model(chain, q, tree, {"panda_hand_joint": keys.O(0)},
                              {"panda_finger_joint1": keys.A(0), "panda_joint4": keys.A(1)})
    values = gtsam.Values()
    values.insert(keys.O(0), _random_pose(rng))
    values.insert(keys.A(0), np.array([0.01]))
    values.insert(keys.A(1), np.array([0.05]))
    values.insert(keys.L(0), np.array([0.5, 0.2, 0.3]))
    f = observation_factor(UNIT3, keys.L(0), model, np.zeros(3), 0.02)
    assert np.abs(analytic_jacobian(f, values) - numeric_jacobian(f, values)).max() < 1e-6


def _spec(kind, free, bound):
    dim = len(free)
    return ParamSpec(0, "j", kind, free, keys.O(0) if kind == "origin" else keys.A(0), "j",
                     np.full(dim, 0.1), np.asarray(bound, dtype=float), "fixed")


@pytest.mark.parametrize("seed", range(4))
def test_barrier_factor_jacobian_pose(seed):
    rng = np.random.default_rng(seed)
    spec = _spec("origin", ("x", "z", "roll", "yaw"), [0.02, 0.02, 0.1, 0.1])
    values = gtsam.Values()
    # large enough that some axes are past their bound, small enough to stay away from |x| == bound
    values.insert(spec.key, gtsam.Pose3.Expmap(rng.normal(0, 0.15, 6)))
    f = barrier_factor(spec)
    a, n = analytic_jacobian(f, values), numeric_jacobian(f, values, eps=1e-7)
    assert np.any(np.abs(a) > 0)
    assert np.abs(a - n).max() < 1e-6 * max(1.0, np.abs(a).max())


def test_barrier_is_zero_inside_and_steep_outside():
    spec = _spec("angle", ("angle",), [0.1])
    r_in, j_in = barrier_error(spec, np.array([0.09]))
    r_out, _ = barrier_error(spec, np.array([-0.101]))
    assert r_in[0] == 0.0 and np.all(j_in == 0.0)
    assert r_out[0] == pytest.approx(1.0)  # 1% of the bound past it = one sigma
    values = gtsam.Values()
    values.insert(spec.key, np.array([0.13]))
    f = barrier_factor(spec)
    assert np.abs(analytic_jacobian(f, values) - numeric_jacobian(f, values)).max() < 1e-6


def test_stereo_covariance_shape():
    noise = NoiseConfig(model="stereo", sigma_lateral=0.003, range_a=0.002, range_b=0.004, view_sigma=0.0)
    z = np.array([2.0, 0.0, 0.0])
    cov = view_covariance(noise, z, 4)
    assert cov[0, 0] == pytest.approx((0.002 + 0.004 * 4) ** 2 / 4)
    assert cov[1, 1] == pytest.approx(0.003**2 / 4)
    with_view = view_covariance(NoiseConfig(view_sigma=0.002), z, 10**6)
    assert with_view[1, 1] == pytest.approx(0.002**2, rel=1e-3)  # the per-view part does not average down


def _segment_setup(tree, rng, n_views=5):
    """A chain with origin and angle terms, n_views views of 3 landmarks (one seen twice), a fixed
    radius for some views and a radius variable for the others, random per-view whitening."""
    from fg_calib.graph.segment import segment_views

    _, _, model, values, _, _ = _setup(tree, rng)
    t, _ = chain_pose(model, values)
    for i in range(3):
        values.insert(keys.L(i), t[:3, 3] + t[:3, :3] @ rng.normal([0.6, 0, 0], 0.1))
    values.insert(keys.R(0), np.array([0.035]))
    lm = [keys.L(i % 3) for i in range(n_views)]
    radii = [keys.R(0) if i % 2 else 0.02 for i in range(n_views)]
    z = rng.normal(0, 0.3, (n_views, 3))
    covs = [np.diag(rng.uniform(1e-5, 4e-5, 3)) + 2e-6 * np.ones((3, 3)) for _ in range(n_views)]
    white = [gtsam.noiseModel.Gaussian.Covariance(c).R() for c in covs]
    return segment_views(model, lm, z, white, radii), values, covs


def test_segment_factor_jacobians(tree):
    """The grouped factor's analytic Jacobian (whitened, no robust kernel) against central differences."""
    from fg_calib.graph.segment import Kernel, segment_factor

    for seed in range(3):
        views, values, _ = _segment_setup(tree, np.random.default_rng(seed))
        f = segment_factor(views, Kernel("none"), ChainCache())
        a, n = analytic_jacobian(f, values), numeric_jacobian(f, values)
        assert a.shape == n.shape == (15, 3 * 3 + 2 * 6 + 6 + 1)
        assert np.abs(a - n).max() < 1e-6 * max(1.0, np.abs(n).max())


@pytest.mark.parametrize("kind", ["none", "huber", "cauchy"])
def test_segment_factor_weighs_each_view_like_gtsam_robust(tree, kind):
    """Against one observation factor per view with GTSAM's own Robust(kernel, Gaussian(Σ)) noise model,
    at a point where some views lie beyond the kernel's threshold and others inside: the same graph error
    and the same linearised system (Hessian and gradient) to 1e-9."""
    from fg_calib.graph.build import robust
    from fg_calib.graph.segment import Kernel, segment_factor

    views, values, covs = _segment_setup(tree, np.random.default_rng(4))
    white = [w @ r for w, r in zip(views.sqrt_info, _residuals(views, values))]
    k = float(np.median(np.linalg.norm(white, axis=1)))  # half the views beyond k
    grouped = gtsam.NonlinearFactorGraph()
    grouped.add(segment_factor(views, Kernel(kind, k)))
    per_view = gtsam.NonlinearFactorGraph()
    for i, cov in enumerate(covs):
        radius = views.radius_keys[i] if views.radius_keys[i] is not None else float(views.radius[i])
        per_view.add(observation_factor(robust(gtsam.noiseModel.Gaussian.Covariance(cov), kind, k),
                                        views.landmark_keys[i], views.model, views.z[i], radius))
    assert abs(grouped.error(values) - per_view.error(values)) <= 1e-9 * per_view.error(values)
    order = gtsam.Ordering()
    for key in views.keys:
        order.push_back(key)
    h1, g1 = grouped.linearize(values).hessian(order)
    h2, g2 = per_view.linearize(values).hessian(order)
    assert np.abs(h1 - h2).max() <= 1e-9 * np.abs(h2).max()
    assert np.abs(g1 - g2).max() <= 1e-9 * np.abs(g2).max()


def _residuals(views, values):
    from fg_calib.graph.segment import segment_evaluate

    return segment_evaluate(views, values, False).residual
