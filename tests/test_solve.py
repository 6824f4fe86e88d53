"""Solvers, robust kernels and noise models on synthetic data with a known answer."""

import dataclasses

import numpy as np
import pytest

from fg_calib import analysis, se3
from fg_calib.config import NoiseConfig
from fg_calib.graph.factors import view_covariance
from fg_calib.robot import KinematicTree, Offsets
from fg_calib.solve import solve
from tests.synth import ARM, DEMO_URDF, looking_poses, make_config, synth_problem, table_objects

TRUTH = Offsets(origin={"chest_camera_joint": se3.transform(translation=np.array([0.01, -0.02, 0.015])),
                        "arm_camera_joint": se3.xyz_rpy_to_matrix([0.004, -0.006, 0.008], [0.02, -0.01, 0.015])},
                angle=dict(zip(ARM[:5], [0.01, -0.02, 0.015, -0.01, 0.02])))
PARAMS = [{"joint": "chest_camera_joint", "offset": "origin", "free": ["x", "y", "z"]},
          {"joints": ARM[:5], "offset": "angle"},
          {"joint": "arm_camera_joint", "offset": "origin"}]


@pytest.fixture(scope="module")
def setup():
    tree = KinematicTree.load(DEMO_URDF)
    rng = np.random.default_rng(11)
    scenes = [(looking_poses(tree, 3, rng), table_objects(rng, 5)) for _ in range(5)]
    return tree, scenes


def _truth_vector(specs):
    out = []
    for s in specs:
        if s.kind == "angle":
            out.append([TRUTH.angle.get(s.joint, 0.0)])
        else:
            import gtsam

            out.append(gtsam.Pose3.Logmap(gtsam.Pose3(TRUTH.origin[s.joint]))[s.tangent])
    return np.concatenate(out)


@pytest.mark.parametrize("method", ["levenberg_marquardt", "dogleg", "gauss_newton"])
@pytest.mark.parametrize("robust", ["none", "huber", "cauchy"])
def test_noise_free_data_recovers_truth_exactly(setup, method, robust):
    tree, scenes = setup
    # wide priors (the bounds stay the thesis's): a MAP estimate is pulled towards the prior mean by
    # (posterior/prior variance) x offset, ~5e-5 here with the default sigmas, ~5e-9 with these
    cfg = make_config(PARAMS, solver={"method": method, "robust": robust},
                      priors={"translation": 5.0, "rotation": 30.0, "bound_translation": 0.05, "bound_rotation": 0.39})
    problem, specs = synth_problem(tree, cfg, scenes, TRUTH)
    res = solve(problem.graph, problem.initial, cfg.solver)
    est = np.concatenate([s.local(res.values) for s in specs])
    assert np.abs(est - _truth_vector(specs)).max() < 1e-7
    assert res.status == "converged"


def test_robust_kernel_rejects_a_gross_outlier(setup):
    """One view shifted by 10 cm (a mis-association the gate let through): Cauchy keeps the estimate
    near the clean solution, plain least squares does not."""
    from fg_calib.graph import build_problem, parameter_specs
    from tests.synth import synth_dataset

    tree, scenes = setup
    shift = {}
    for robust in ("none", "cauchy"):
        cfg = make_config(PARAMS, solver={"robust": robust})
        est = []
        for corrupt in (False, True):
            data, assoc = synth_dataset(tree, cfg, scenes, TRUTH, np.random.default_rng(5))
            if corrupt:
                v = assoc.landmarks[0].views[0]
                data.views[v] = dataclasses.replace(data.views[v], z=data.views[v].z + np.array([0.1, 0.0, 0.0]))
            specs = parameter_specs(cfg, tree)
            problem = build_problem(cfg, tree, data, assoc, specs)
            res = solve(problem.graph, problem.initial, cfg.solver)
            est.append(np.concatenate([s.local(res.values) for s in specs]))
        shift[robust] = np.abs(est[1] - est[0]).max()
    assert shift["none"] > 1e-3
    assert shift["cauchy"] < 0.1 * shift["none"]


def test_isotropic_noise_model():
    noise = NoiseConfig(model="isotropic", sigma=0.004, view_sigma=0.001)
    cov = view_covariance(noise, np.array([0.3, 0.4, 1.2]), 16)
    assert np.allclose(cov, (0.004**2 / 16 + 0.001**2) * np.eye(3))


def test_variance_factor_scales_sigmas_when_noise_is_underestimated(setup):
    """Data drawn with 3x the configured noise: the variance factor is ~9 and the reported sigmas of
    observable axes match those of a solve that knew the true noise; prior-only directions are not
    inflated."""
    from fg_calib.graph import build_problem, parameter_specs
    from tests.synth import synth_dataset

    tree, scenes = setup
    quiet = make_config(PARAMS + [{"joint": "chest_camera_left_joint", "offset": "origin", "free": ["y"]}])
    loud = dataclasses.replace(quiet, noise=dataclasses.replace(quiet.noise, sigma_lateral=0.009, range_a=0.006,
                                                                range_b=0.012, view_sigma=0.006))
    data, assoc = synth_dataset(tree, loud, scenes, TRUTH, np.random.default_rng(9))
    posts = {}
    for name, cfg in (("quiet", quiet), ("loud", loud)):
        problem = build_problem(cfg, tree, data, assoc, parameter_specs(cfg, tree))
        res = solve(problem.graph, problem.initial, cfg.solver)
        posts[name] = analysis.posterior(problem, res.values)
    assert 6.0 < posts["quiet"].variance_factor < 12.0
    assert 0.6 < posts["loud"].variance_factor < 1.4
    names = [a.name for a in posts["quiet"].axes]
    ratio = posts["quiet"].sigma / posts["loud"].sigma
    observable = [i for i, n in enumerate(names) if not n.startswith("chest_camera_left_joint")]
    assert np.all(np.abs(ratio[observable] - 1.0) < 0.2), dict(zip(names, np.round(ratio, 3)))
    # a joint on no camera chain keeps its prior sigma (0.05 m), not prior x sqrt(variance factor)
    assert posts["quiet"].sigma[names.index("chest_camera_left_joint.y")] == pytest.approx(0.05, rel=1e-3)


def _outlier_problem(tree, scenes, cfg):
    """Noisy data with two views shifted by 3 cm (beyond the kernel), built with ``cfg``."""
    from fg_calib.graph import build_problem, parameter_specs
    from tests.synth import synth_dataset

    data, assoc = synth_dataset(tree, cfg, scenes, TRUTH, np.random.default_rng(8))
    for lm in assoc.landmarks[:2]:
        v = lm.views[0]
        data.views[v] = dataclasses.replace(data.views[v], z=data.views[v].z + np.array([0.0, 0.03, 0.0]))
    specs = parameter_specs(cfg, tree)
    return build_problem(cfg, tree, data, assoc, specs), specs


def test_levenberg_marquardt_takes_gtsams_steps(setup):
    """solve's Python-stepped LM against GTSAM's LevenbergMarquardtOptimizer on the same graph: the
    same error, damping and values after every iteration (robust kernel active)."""
    import gtsam

    from fg_calib.solve import LAMBDA_INITIAL, LevenbergMarquardt

    tree, scenes = setup
    problem, _ = _outlier_problem(tree, scenes, make_config(PARAMS, solver={"robust": "huber"}))
    params = gtsam.LevenbergMarquardtParams()
    params.setlambdaInitial(LAMBDA_INITIAL)
    theirs = gtsam.LevenbergMarquardtOptimizer(problem.graph, problem.initial, params)
    ours = LevenbergMarquardt(problem.graph, problem.initial, LAMBDA_INITIAL)
    for _ in range(6):
        theirs.iterate()
        ours.iterate()
        assert abs(ours.error() - theirs.error()) <= 1e-12 * theirs.error()
        assert ours.lambda_() == pytest.approx(theirs.lambda_(), rel=1e-12)
        assert np.abs(theirs.values().localCoordinates(ours.values()).vector()).max() < 1e-12


def test_robust_curvature_reaches_the_irls_minimum_in_fewer_iterations(setup):
    """solver.robust_curvature: the same estimate as IRLS (to 1e-6, IRLS's own distance from its limit),
    a graph error no higher, fewer iterations; the switch is off again after the solve."""
    tree, scenes = setup
    out = {}
    for curvature in (False, True):
        cfg = make_config(PARAMS, solver={"robust": "huber", "robust_curvature": curvature})
        problem, specs = _outlier_problem(tree, scenes, cfg)
        res = solve(problem.graph, problem.initial, cfg.solver, None, problem.settled)
        assert res.status == "converged"
        assert (problem.curvature is not None) == curvature and not (problem.curvature and problem.curvature.on)
        out[curvature] = (np.concatenate([s.local(res.values) for s in specs]), res.final_error, res.iterations)
    assert np.abs(out[True][0] - out[False][0]).max() < 1e-6
    assert out[True][1] <= out[False][1] * (1 + 1e-12)
    assert out[True][2] < out[False][2]
