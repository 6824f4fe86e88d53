"""noise.estimate on rigs without free objects (noise_model.py): the views of fixed and attached landmarks
count, per camera and measurement kind. A stand camera watching a marker target on the gripper, in 3-D and
in pixels (fg_calib.sim), and a wrist camera measuring a fixed board's 6-DOF pose (plain-file samples),
each configured with σ's wrong by x2 or x0.5: the estimate finds the simulator's σ's within the tolerance
the number of views gives, and the variance factor is then 1. Too few views to estimate: exit 2."""

from __future__ import annotations

import copy
import io
from pathlib import Path

import numpy as np
import pytest
import yaml

from fg_calib import analysis, cli, config, console, pipeline, report
from tests.test_pixel_targets import CUBE, MONO
from tests.test_pose_pipeline import board_config, board_samples
from tests.test_sim_targets import STAND, write

# the simulator's noise (test_sim_targets.COMMON): stereo σ_lat 1 mm, σ_range(r) = 1 mm + 2 mm/m²·r², and a
# per-view bias of 0.5 mm (isotropic: a static part along and across the ray)
SIM_STEREO = {"sigma_lateral": 0.001, "range_a": 0.001, "range_b": 0.002}
SIM_VIEW_SIGMA = 0.0005


def run(cfg_path: Path, noise: dict, name: str = "estimate") -> dict:
    """``fgcalib run`` of the config at ``cfg_path`` with its ``noise:`` keys replaced by ``noise`` (the
    config and the result folder ``name`` beside it)."""
    data = yaml.safe_load(cfg_path.read_text())
    data["noise"] = {**data.get("noise", {}), **noise}
    path = cfg_path.parent / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    out = cfg_path.parent / name
    assert cli.main(["run", str(path), "--out", str(out), "--no-check", "--no-report", "--quiet"]) == 0
    return yaml.safe_load((out / "calibration.yaml").read_text())


def marker_rig(tmp_path: Path, mono: bool) -> Path:
    """STAND with a four-point target on the gripper (its frame the flange's), simulated: its config."""
    from fg_calib.sim import simulate

    rig = copy.deepcopy(STAND)
    rig["markers"] = [{**rig["markers"][0], "xyz": [0.0, 0.0, 0.0], "points": CUBE}]
    if mono:
        rig["cameras"][0]["monocular"] = {**MONO, "pixel_sigma": 0.6, "pixel_view_sigma": 0.4}
    return simulate(write(tmp_path, rig), tmp_path / "sim").config


def test_marker_views_give_a_3d_cameras_noise(tmp_path):
    """3-D points of the gripper target, every configured σ twice the simulator's: the frames' scatter gives
    the i.i.d. σ's (dof Σ(n − 1) along, twice that across: 3 standard errors σ·3/√(2·dof)), the residuals
    the static ones (within 3 of their standard errors, which the redundancy sets), variance factor 1."""
    doc = run(marker_rig(tmp_path, mono=False),
              {"model": "stereo", "sigma_lateral": 0.002, "range_a": 0.002, "range_b": 0.004, "view_sigma": 0.001,
               "estimate": True})
    est = doc["noise_estimate"]
    cam = est["per_camera"]["chest"]
    assert est["converged"] and cam["estimated"] and cam["kind"] == "point"
    r = cam["range_m"]
    truth = {"iid_sigma_along": SIM_STEREO["range_a"] + SIM_STEREO["range_b"] * r * r,
             "iid_sigma_across": SIM_STEREO["sigma_lateral"]}
    dofs = cam["scatter_dof"]
    for key, dof in (("iid_sigma_along", dofs["along"]), ("iid_sigma_across", dofs["across"])):
        tol = 3.0 / np.sqrt(2.0 * dof)
        assert abs(cam[key]["value"] / truth[key] - 1) < tol, (key, cam[key], truth[key], tol)
        assert cam[key]["se"] == pytest.approx(truth[key] / np.sqrt(2.0 * dof), rel=0.2)
    for key in ("static_sigma_along", "static_sigma_across"):
        assert abs(cam[key]["value"] - SIM_VIEW_SIGMA) < 3 * cam[key]["se"], (key, cam[key])
    assert cam["redundancy"] > 0.9 * doc["residuals"]["dof"]  # the one camera: all the redundancy
    assert abs(doc["residuals"]["variance_factor"] - 1) < 0.05


def test_pixel_views_give_a_2d_cameras_noise(tmp_path):
    """The same target seen in pixels, configured pixel_sigma 1.2 px (the simulator's 0.6, x2) and
    pixel_view_sigma 0.2 (its 0.4, x0.5): the scatter gives pixel_sigma within 3·σ/√(2·dof), the
    residuals pixel_view_sigma within 3 standard errors; variance factor 1."""
    doc = run(marker_rig(tmp_path, mono=True), {"pixel_sigma": 1.2, "pixel_view_sigma": 0.2,
                                                          "estimate": True})
    cam = doc["noise_estimate"]["per_camera"]["chest"]
    assert cam["kind"] == "pixel" and cam["estimated"]
    tol = 3.0 / np.sqrt(2.0 * cam["scatter_dof"])
    assert abs(cam["pixel_sigma"]["value"] / 0.6 - 1) < tol, (cam["pixel_sigma"], tol)
    assert abs(cam["pixel_view_sigma"]["value"] - 0.4) < 3 * cam["pixel_view_sigma"]["se"], cam["pixel_view_sigma"]
    assert cam["noise"]["static_share"] == 0.0 and cam["noise"]["pixel_view_sigma"] > 0
    assert abs(doc["residuals"]["variance_factor"] - 1) < 0.05
    text, html = shown(doc)
    assert "chest (96 2-D views): pixel σ per frame" in text and "pixel σ per frame" in html


def shown(doc: dict) -> tuple[str, str]:
    """What the terminal and report.html say of ``doc``'s noise_estimate."""
    con = console.terminal()
    con.file = io.StringIO()
    console.print_noise_estimate(doc, con)
    return " ".join(con.file.getvalue().split()), report.noise_estimate_html(doc)


# -- 6-DOF poses of a fixed board --------------------------------------------------------------------

POSE_POSITION, POSE_ROTATION = 0.0005, 0.002  # m, rad: the truth


def noisy_board_samples(n: int, seed: int = 5) -> dict:
    """test_pose_pipeline's board seen by the wrist camera from ``n`` random arm poses, with pose noise of
    POSE_ROTATION / POSE_POSITION."""
    return board_samples(n, seed, (POSE_ROTATION, POSE_POSITION))


def pose_rig(tmp_path: Path, n: int) -> Path:
    (tmp_path / "samples.yaml").write_text(yaml.safe_dump(noisy_board_samples(n)), encoding="utf-8")
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(board_config("samples.yaml")), encoding="utf-8")
    return path


def test_pose_views_give_position_and_rotation_sigmas(tmp_path):
    """60 poses (360 rows, 12 unknowns: 174 redundant rows per part), configured pose_position 1 mm (x2)
    and pose_rotation 1 mrad (x0.5): each σ within 3·σ/√(2·174) = 16 % of the truth, its standard error
    that figure, variance factor 1, and the mount's σ's follow the estimated noise."""
    path = pose_rig(tmp_path, 60)
    doc = run(path, {"pose_position": 0.001, "pose_rotation": 0.001, "estimate": True})
    cam = doc["noise_estimate"]["per_camera"]["arm"]
    assert cam["kind"] == "pose" and cam["views"] == 60
    redundant = (6 * 60 - 12) / 2
    for key, truth in (("pose_position", POSE_POSITION), ("pose_rotation", POSE_ROTATION)):
        assert abs(cam[key]["value"] / truth - 1) < 3 / np.sqrt(2 * redundant), (key, cam[key])
        assert cam[key]["se"] == pytest.approx(cam[key]["value"] / np.sqrt(2 * redundant), rel=0.2)
        assert cam["noise"][key] == pytest.approx(cam[key]["value"])
    assert cam["redundancy"] == pytest.approx(6 * 60 - 12, rel=1e-3)
    assert abs(doc["residuals"]["variance_factor"] - 1) < 1e-3
    # the same data with the true σ's typed in: the same posterior within the σ's own uncertainty
    told = run(path, {"pose_position": POSE_POSITION, "pose_rotation": POSE_ROTATION}, "told")
    for axis, sigma in told["parameters"]["arm_camera_joint"]["sigma"].items():
        assert doc["parameters"]["arm_camera_joint"]["sigma"][axis] == pytest.approx(sigma, rel=0.2)
    text, html = shown(doc)
    assert "arm (60 pose views): position σ" in text and "mrad" in text and "pose position σ" in html


def test_the_linear_model_holds_the_target_views(tmp_path):
    """analysis.linear_model of a rig of pose views only: 6 rows each, the board's six axes as columns
    after the mount's; each row whitened is the factor's own linearisation (robust: none)."""
    run_ = pipeline.calibrate(pipeline.prepare(config.load(pose_rig(tmp_path, 8))))
    problem, values = run_.problem, run_.solution.values
    lin = analysis.linear_model(problem, values)
    assert lin.residuals.shape == (8, 6) and not problem.observations
    assert [a.name for a in lin.axes][-6:] == [f"landmark.board.{a}" for a in ("x", "y", "z", "roll", "pitch", "yaw")]
    assert np.all(lin.landmarks == len(problem.landmark_keys)) and not lin.landmark_jacobians.any()
    for k, (f, obs) in enumerate(zip(problem.target_factors, problem.targets)):
        factor = problem.data_graph.at(f)
        a, b = factor.linearize(values).jacobian()
        start, offset, keys = 0, {}, factor.keys()
        for key in keys:
            offset[key], start = start, start + len(values.zeroVectors().at(key))
        np.testing.assert_allclose(obs.sqrt_info @ lin.residuals[k], -b, rtol=1e-9, atol=1e-9)
        for j, axis in enumerate(lin.axes):
            np.testing.assert_allclose(obs.sqrt_info @ lin.axis_jacobians[k, :, j], a[:, offset[axis.key] + axis.index],
                                       rtol=1e-9, atol=1e-6)


def test_too_few_views_to_estimate_is_one_error_line(tmp_path, capsys):
    """3 poses: 18 rows for 12 unknowns (the board's pose, the mount) leave 6 redundant rows, 3 for each of
    the two σ's (noise_model.MIN_REDUNDANCY is 5): exit 2, naming the camera and the key to change."""
    path = pose_rig(tmp_path, 3)
    data = yaml.safe_load(path.read_text())
    data["noise"] = {"estimate": True}
    path.write_text(yaml.safe_dump(data))
    assert cli.main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet", "--no-report", "--no-check"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: camera arm: too few views to estimate its noise"), err
    assert "cameras[0].noise: {estimate: false}" in err[0] and not (tmp_path / "out").exists()
