"""The view noise model's static share, the noise estimated from the data (noise_model.py), and the
residual diagnostics along and across the viewing ray."""

from __future__ import annotations

import dataclasses
import io

import gtsam
import numpy as np
import pytest

from fg_calib import analysis, calibration_file, console, noise_model, pipeline, report
from fg_calib.analysis import LinearModel
from fg_calib.config import NoiseConfig
from fg_calib.graph import keys, parameter_specs
from fg_calib.graph.factors import build_chain_model, observation_factor, view_covariance
from fg_calib.results import Prepared
from fg_calib.robot import KinematicTree, Offsets
from tests.helpers import numeric_jacobian
from tests.synth import DEMO_URDF, ROOT, THESIS_PARAMETERS, looking_poses, make_config, synth_dataset, table_objects

STEREO = NoiseConfig(model="stereo", sigma_lateral=0.003, range_a=0.002, range_b=0.004, view_sigma=0.0)


@pytest.fixture(scope="module")
def tree():
    return KinematicTree.load(DEMO_URDF)


# -- the view covariance --------------------------------------------------------------------------

def test_static_share_keeps_the_per_frame_shape_and_defaults_to_the_old_model():
    z = np.array([0.3, -0.2, 1.1])
    r = np.linalg.norm(z)
    u = z / r
    frame = 0.003**2 * (np.eye(3) - np.outer(u, u)) + (0.002 + 0.004 * r * r) ** 2 * np.outer(u, u)
    old = frame / 7 + 0.002**2 * np.eye(3)  # the model before static_share, bit for bit
    assert np.array_equal(view_covariance(NoiseConfig(), z, 7), old)
    half = dataclasses.replace(STEREO, static_share=0.4)
    np.testing.assert_allclose(view_covariance(half, z, 1), frame, rtol=1e-12)  # one frame: all of it
    np.testing.assert_allclose(view_covariance(half, z, 10**9), 0.4 * frame, rtol=1e-6)  # the static part stays
    split = dataclasses.replace(STEREO, static_share=0.6, static_share_across=0.1)
    cov = view_covariance(split, z, 5)
    a, c = (0.002 + 0.004 * r * r) ** 2, 0.003**2
    assert u @ cov @ u == pytest.approx(a * (0.6 + 0.4 / 5))
    e = np.cross(u, [1.0, 0.0, 0.0])
    e /= np.linalg.norm(e)
    assert e @ cov @ e == pytest.approx(c * (0.1 + 0.9 / 5))
    np.testing.assert_allclose(cov @ u, (u @ cov @ u) * u, atol=1e-18)  # the ray stays an eigenvector


def test_jacobians_do_not_depend_on_the_noise_shape(tree):
    """The factor's whitened Jacobian is the noise's square-root information times the same analytic
    Jacobian of the unwhitened error, whatever the static shares."""
    rng = np.random.default_rng(3)
    angle_key = {f"joint{i}": keys.A(i) for i in range(1, 7)}
    q = {j: float(rng.uniform(-1.0, 1.0)) for j in angle_key}
    model = build_chain_model(tree.chain("arm_camera_link"), q, tree, {"arm_camera_joint": keys.O(0)}, angle_key)
    values = gtsam.Values()
    values.insert(keys.O(0), gtsam.Pose3.Expmap(rng.normal(0, 0.05, 6)))
    for k in angle_key.values():
        values.insert(k, np.array([rng.normal(0, 0.02)]))
    cam = tree.fk("arm_camera_link", q)
    values.insert(keys.L(0), cam[:3, 3] + cam[:3, :3] @ np.array([0.5, 0.05, -0.1]))
    z = np.array([0.47, 0.04, -0.09])
    for noise in (NoiseConfig(), dataclasses.replace(STEREO, static_share=0.7, static_share_across=0.2)):
        cov = view_covariance(noise, z, 12)
        f = observation_factor(gtsam.noiseModel.Gaussian.Covariance(cov), keys.L(0), model, z, 0.035)
        a, _ = f.linearize(values).jacobian()
        sqrt_info = np.linalg.cholesky(np.linalg.inv(cov)).T
        np.testing.assert_allclose(a, sqrt_info @ numeric_jacobian(f, values), rtol=1e-5, atol=1e-4)


# -- the estimator on known components ------------------------------------------------------------

def _synthetic_model(rng: np.random.Generator, landmarks: int = 60, axes: int = 6):
    """A linear model of two cameras seeing each landmark 1-2 times each: cameras, landmark per
    observation, rays, ranges (m), frames, landmark and axis Jacobians."""
    cams, lms = [], []
    for j in range(landmarks):
        for c in (0, 1):
            for _ in range(int(rng.integers(1, 3))):
                cams.append(c)
                lms.append(j)
    n = len(cams)
    rays = rng.normal(size=(n, 3))
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    jl = np.array([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(n)])
    return (np.array(cams), np.array(lms), rays, rng.uniform(0.3, 1.5, n), rng.integers(3, 40, n), jl,
            rng.normal(size=(n, 3, axes)) * 0.3)


def _components_draw(rng, model, truth):
    """Residuals drawn from the model with ``truth`` per camera (iid along, iid across, static along,
    static across), and the REML estimate of the static ones with the iid held known."""
    cams, lms, rays, r, frames, jl, jt = model
    a_var, c_var = noise_model.frame_variances(STEREO, r)
    known_a, known_c = np.zeros(len(r)), np.zeros(len(r))
    da, dc = np.zeros((len(r), 4)), np.zeros((len(r), 4))
    for c in (0, 1):
        m = cams == c
        ia, ic, _, _ = truth[c]
        known_a[m], known_c[m] = ia * a_var[m] / frames[m], ic * c_var[m] / frames[m]
        da[m, 2 * c], dc[m, 2 * c + 1] = a_var[m], c_var[m]
    theta = np.array([truth[0][2], truth[0][3], truth[1][2], truth[1][3]])
    la, lc = known_a + da @ theta, known_c + dc @ theta
    uu = rays[:, :, None] * rays[:, None, :]
    cov = la[:, None, None] * uu + lc[:, None, None] * (np.eye(3) - uu)
    noise = np.einsum("nij,nj->ni", np.linalg.cholesky(cov), rng.standard_normal((len(r), 3)))
    p = jt.shape[2]
    lin = LinearModel(-noise, jl, jt, lms, cov, 1e-2 * np.eye(p), np.zeros(p), [])
    return noise_model.variance_components(lin, rays, (known_a, known_c), (da, dc), np.full(4, 0.5))


def test_reml_recovers_known_components_with_honest_standard_errors():
    rng = np.random.default_rng(0)
    model = _synthetic_model(rng)
    truth = {0: (0.7, 0.7, 0.3, 0.5), 1: (0.4, 0.8, 0.6, 0.2)}
    want = np.array([0.3, 0.5, 0.6, 0.2])
    draws = [_components_draw(rng, model, truth) for _ in range(30)]
    theta = np.array([d.theta for d in draws])
    se = np.array([np.sqrt(np.diag(d.covariance)) for d in draws]).mean(axis=0)
    assert all(d.iterations < 30 for d in draws)
    # unbiased (within 3 standard errors of a mean of 30), and the reported se is the spread
    assert np.all(np.abs(theta.mean(axis=0) - want) < 3 * se / np.sqrt(len(draws))), (theta.mean(axis=0), se)
    assert np.all((theta.std(axis=0) > 0.7 * se) & (theta.std(axis=0) < 1.4 * se)), (theta.std(axis=0), se)


def test_scatter_gives_the_iid_part():
    rng = np.random.default_rng(1)
    n = 400
    z = rng.normal(size=(n, 3)) + np.array([0.0, 0.0, 1.5])
    r = np.linalg.norm(z, axis=1)
    frames = rng.integers(2, 30, n)
    a_var, c_var = noise_model.frame_variances(STEREO, r)
    along = 0.6 * a_var * rng.chisquare(frames - 1)
    across = 0.9 * c_var * rng.chisquare(2 * (frames - 1))
    obs = noise_model.Observations.of(z, np.zeros(n, int), frames, list(along), list(across))
    got = noise_model.scatter_scales(obs, [STEREO])[0]
    assert got is not None and got.dof_along == int(np.sum(frames - 1)) and got.dof_across == 2 * got.dof_along
    assert abs(got.along - 0.6) < 3 * got.se(0.6, got.dof_along)
    assert abs(got.across - 0.9) < 3 * got.se(0.9, got.dof_across)
    none = noise_model.Observations.of(z, np.zeros(n, int), frames, [None] * n, [None] * n)
    assert noise_model.scatter_scales(none, [STEREO]) == [None]  # no scatter kept: nothing to say


# -- a whole run on synthetic views ---------------------------------------------------------------

def _prepared(tree, share: float, noise: dict, seed: int = 0, truth: NoiseConfig = STEREO) -> Prepared:
    """The demo robot's cameras seeing 11 scenes of 4 objects (arm: 3 poses, 20 frames a view; chest: the
    scene, 60 frames), stereo noise ``truth`` of which ``share`` is static per view, the frames' scatter
    kept; the config's ``noise:`` as given."""
    rng = np.random.default_rng(seed)
    cfg = make_config(THESIS_PARAMETERS, noise=noise, solver={"robust": "huber"})
    scenes = [(looking_poses(tree, 3, rng), table_objects(rng, 4)) for _ in range(11)]
    data, assoc = synth_dataset(tree, cfg, scenes, Offsets({}, {f"joint{i}": 0.01 for i in range(1, 7)}))
    views = []
    for v in data.views:
        n = 20 if v.camera == 1 else 60
        a, c = noise_model.frame_variances(truth, np.array([np.linalg.norm(v.z)]))
        u = v.z / np.linalg.norm(v.z)
        frame = a[0] * np.outer(u, u) + c[0] * (np.eye(3) - np.outer(u, u))
        iid = rng.multivariate_normal(np.zeros(3), (1 - share) * frame, size=n)
        z = v.z + rng.multivariate_normal(np.zeros(3), share * frame) + iid.mean(axis=0)
        dev = iid - iid.mean(axis=0)
        along = float(np.sum((dev @ u) ** 2))
        views.append(dataclasses.replace(v, z=z, n=n, scatter_along=along,
                                         scatter_across=float(np.sum(dev**2)) - along))
    data.views = views
    return Prepared(cfg, tree, parameter_specs(cfg, tree), data, assoc)


def test_a_misfit_warns_by_name_and_the_estimate_fits(tree, capsys):
    """Stereo noise (depth σ 8 mm at 0.85 m), 70 % static, against settings with the right per-frame σ's
    but the default split (the isotropic view_sigma 2 mm, nothing static): the chest camera's depth is
    over-trusted, its residuals along the ray dwarf those across it, and the warning names the setting.
    With noise.estimate the static share is found (within 0.1), the two figures agree and the variance
    factor is 1."""
    deep = dataclasses.replace(STEREO, range_b=0.008)
    misfit = pipeline.calibrate(_prepared(tree, 0.7, {"model": "stereo", "range_b": 0.008}, truth=deep))
    rows = calibration_file.residual_breakdown(misfit)["per_camera"]
    chest = rows["chest"]
    assert chest["whitened_rms_along_ray"] > noise_model.RAY_MISFIT_RATIO * chest["whitened_rms_across_ray"], chest
    warnings = noise_model.ray_warnings(rows, misfit.prepared.cfg)
    assert any("raise noise.static_share or range_b for camera chest" in w and "noise.estimate: true" in w
               for w in warnings), warnings

    run = pipeline.calibrate(_prepared(tree, 0.7, {"model": "stereo", "range_b": 0.008, "estimate": True},
                                       truth=deep))
    est = run.noise_estimate
    assert est is not None and est.converged and est.rounds <= noise_model.OUTER_ROUNDS
    for cam in est.cameras:
        share, _ = _pooled(cam)
        assert abs(share - 0.7) < 0.1, (cam.name, cam.static_share_along, cam.static_share_across)
        assert abs(cam.iid_along.value - 0.3) < 4 * cam.iid_along.se
    assert abs(run.posterior.variance_factor - 1.0) < 0.05
    rows = calibration_file.residual_breakdown(run)["per_camera"]
    assert not noise_model.ray_warnings(rows, run.prepared.cfg)
    for r in rows.values():
        ratio = r["whitened_rms_along_ray"] / r["whitened_rms_across_ray"]
        assert noise_model.RAY_MISFIT_RATIO > ratio > 1.0 / noise_model.RAY_MISFIT_RATIO, r

    # the linear model the estimate worked on: the factors' Jacobians with noise and robust weight divided out
    lin = analysis.linear_model(run.problem, run.solution.values)
    for i in (0, len(run.problem.observations) - 1):
        jac = numeric_jacobian(run.problem.observation_factor(i), run.solution.values)
        np.testing.assert_allclose(lin.landmark_jacobians[i], jac[:, :3], rtol=1e-5, atol=1e-7)

    # what the user reads: the terminal and the report (the calibration.yaml block is est.as_dict())
    doc = {"noise_estimate": est.as_dict(), "residuals": calibration_file.residual_breakdown(run)}
    con = console.terminal()
    con.file = io.StringIO()
    console.print_noise_estimate(doc, con)
    console.print_residuals(doc, con)
    text = con.file.getvalue()
    assert "noise estimated from the data" in text and "static share" in text and "along the ray" in text
    html = report.noise_estimate_html(doc)
    assert "chest" in html and "static share along" in html
    block = est.as_dict()["per_camera"]["chest"]
    assert set(block["static_share_along"]) == {"value", "se"} and block["noise"]["view_sigma"] == 0.0


def _pooled(cam: noise_model.CameraNoise) -> tuple[float, float]:
    a, c = cam.static_share_along, cam.static_share_across
    w = np.array([1 / a.se**2, 1 / c.se**2])
    return float(w @ [a.value, c.value] / w.sum()), float(1 / np.sqrt(w.sum()))


def test_the_warning_names_the_setting_to_change():
    cfg = make_config(THESIS_PARAMETERS, cameras=[
        {"name": "chest", "frame": "chest_camera_link", "topic": "/chest"},
        {"name": "arm", "frame": "arm_camera_link", "topic": "/arm", "noise": {"model": "isotropic"}}])

    def row(along: float, across: float, n: int = 40) -> dict:
        return {"observations": n, "whitened_rms_along_ray": along, "whitened_rms_across_ray": across}

    fits = noise_model.ray_warnings({"chest": row(1.1, 0.9), "arm": row(0.8, 1.1)}, cfg)
    assert fits == []
    deep = noise_model.ray_warnings({"chest": row(1.85, 0.77)}, cfg)
    assert len(deep) == 1 and "camera chest" in deep[0] and "raise noise.static_share or range_b" in deep[0]
    assert "set noise.estimate: true" in deep[0]
    wide = noise_model.ray_warnings({"chest": row(0.6, 1.2)}, cfg)
    assert "raise sigma_lateral" in wide[0]
    iso = noise_model.ray_warnings({"arm": row(2.0, 1.0)}, cfg)
    assert "noise.model: stereo" in iso[0] and "camera arm" in iso[0]
    assert noise_model.ray_warnings({"chest": row(3.0, 1.0, n=5)}, cfg) == []  # too few views to tell
    assert noise_model.ray_warnings({"chest": row(3.0, 1.0)}, cfg, variance_factor=20.0) == []  # not noise
    estimated = dataclasses.replace(cfg, noise=dataclasses.replace(cfg.noise, estimate=True))
    assert "even with noise.estimate" in noise_model.ray_warnings({"chest": row(2.0, 1.0)}, estimated)[0]


# -- simulated bags -------------------------------------------------------------------------------

@pytest.mark.parametrize("share", [0.3, 0.7])
def test_the_estimate_on_simulated_data(tmp_path, share):
    """A small version of bench/noise_mc.py: the demo scenario (5 scenes, 1 s holds) with a static share
    the config does not mention; noise.estimate finds it within 0.1 (both cameras pooled) and the
    variance factor is 1."""
    from tests.noise_draws import DEMO_SCENARIO, draw

    d = draw(DEMO_SCENARIO, tmp_path, share, 7, {"scenes": {"duration": 1.0, "sample": {
        "count": 5, "poses": [2, 3], "groups": {"A": {"centre": "above", "spread": 0.15},
                                                "B": {"centre": "from_left", "spread": 0.15}}}}})
    w = np.array([1 / se**2 for *_, se in d.shares.values()])
    pooled = float(w @ [p for _, _, p, _ in d.shares.values()] / w.sum())
    print(f"static share {share}: estimated {pooled:.3f} ({d.shares}), variance factor {d.variance_factor:.3f}, "
          f"NEES {d.nees:.1f} (k = {d.dof})")
    assert abs(pooled - share) < 0.1
    assert abs(d.variance_factor - 1.0) < 0.05 and d.converged


def test_run_writes_the_estimate_everywhere(tmp_path, capsys):
    """``fgcalib run`` with noise.estimate on the demo: calibration.yaml's noise_estimate and per-camera
    along/across figures, the terminal and ``inspect RESULT_DIR`` show the estimate (report.html's table:
    the misfit test above)."""
    import yaml

    from fg_calib.cli import main

    demo = ROOT / "configs" / "demo.yaml"
    data = yaml.safe_load(demo.read_text())
    data["robot"]["urdf"] = str((demo.parent / data["robot"]["urdf"]).resolve())
    data["bags"][0]["path"] = str((demo.parent / data["bags"][0]["path"]).resolve())
    data["noise"]["estimate"] = True
    cfg = tmp_path / "estimate.yaml"
    cfg.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    assert main(["run", str(cfg), "--out", str(out), "--no-check", "--no-report"]) == 0
    text = capsys.readouterr().err
    doc = yaml.safe_load((out / "calibration.yaml").read_text())
    est = doc["noise_estimate"]
    assert est["converged"] and set(est["per_camera"]) == {"chest", "arm"}
    for cam in est["per_camera"].values():
        assert cam["estimated"] and 0 < cam["static_share_along"]["value"] < 1 and cam["iid_sigma_across"]["se"] > 0
    assert abs(doc["residuals"]["variance_factor"] - 1) < 0.05
    assert all({"whitened_rms_along_ray", "whitened_rms_across_ray"} <= set(c)
               for c in doc["residuals"]["per_camera"].values())
    assert "noise estimated from the data" in text and "static share" in text
    assert main(["inspect", str(out)]) == 0
    assert "noise estimated from the data" in capsys.readouterr().err
