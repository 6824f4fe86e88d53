"""The held-out self-check of fixed and attached landmarks (selfcheck.check_targets, ``self_check.targets``): on a
simulated stand camera watching a marker on the gripper it passes with the true URDF and fails with a wrong
one (a link 2 cm off that the calibration does not free: the held-out residuals exceed what the noise and
the covariance predict); ``fgcalib run`` on such a marker-only rig prints and writes it (and draws its
figure); a pose landmark's summary line is in mm and degrees; on the real industrial_calibration data (skips
without ../shared, or FG_CALIB_SHARED) it agrees with ``run --pose-folds interleaved``."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest
import yaml

from fg_calib import cli, config, pipeline, pose_check, selfcheck, verdict
from fg_calib.sim import simulate
from tests.test_pose_pipeline import board_config, board_samples
from tests.test_sim import BASE
from tests.test_sim_targets import COMMON, STAND, write

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("FG_CALIB_SHARED", ROOT.parent / "shared"))
INDUSTRIAL = SHARED / "data" / "external" / "industrial_calibration_kinematic" / "measurements.yaml"
LINK3 = 'xyz="0.03 -0.0115 0.264"'  # joint3's origin in the demo URDF: not calibrated on the STAND rig


@pytest.fixture(scope="module")
def marker_rig(tmp_path_factory) -> Path:
    """A stand camera seeing an LED on the gripper (8 scenes of 3 poses; no free objects): its config."""
    tmp = tmp_path_factory.mktemp("marker")
    return simulate(write(tmp, STAND), tmp / "sim").config


def test_true_urdf_passes_and_a_wrong_urdf_fails(marker_rig, tmp_path):
    cfg = config.load(marker_rig)
    good = selfcheck.check_targets(pipeline.calibrate(pipeline.prepare(cfg)))
    assert good is not None and good.method == "k-fold" and good.folds == 5
    (point,) = good.measures
    assert point.name == "point_mm" and point.held_out.count == 24
    # a right model: held out a little worse than in-sample, about what the noise and the covariance predict
    assert point.in_sample.rms < point.held_out.rms < 1.3 * point.in_sample.rms
    assert 0.7 < point.held_out.rms / point.expected_rms < 1.3
    assert good.generalises and "the calibration generalises" in good.reading
    assert point.nominal.rms > 10 * point.held_out.rms

    urdf = Path(cfg.robot.urdf).read_text(encoding="utf-8")
    assert urdf.count(LINK3) == 1
    wrong = tmp_path / "wrong.urdf"
    wrong.write_text(urdf.replace(LINK3, 'xyz="0.03 -0.0115 0.284"'), encoding="utf-8")
    run = pipeline.calibrate(pipeline.prepare(dataclasses.replace(cfg, robot=dataclasses.replace(cfg.robot,
                                                                                                  urdf=wrong))))
    bad = selfcheck.check_targets(run)
    assert bad is not None and not bad.generalises
    (point,) = bad.measures
    # not over-fitted (held-out ≈ in-sample): the model cannot fit these data, which only the prediction tells
    assert not point.overfits and not point.fits and point.held_out.rms > 1.5 * point.expected_rms
    assert "the model does not fit" in bad.reading
    print(f"\nheld-out RMS / expected: true URDF {good.measures[0].held_out.rms:.2f} / "
          f"{good.measures[0].expected_rms:.2f} mm; wrong URDF {point.held_out.rms:.2f} / {point.expected_rms:.2f} mm")


def test_fgcalib_run_on_a_marker_only_rig_prints_and_writes_the_self_check(marker_rig, tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main(["run", str(marker_rig), "--out", str(out)]) == 0
    printed = " ".join(capsys.readouterr().err.split())  # the summary goes to stderr, wrapped at 160 columns
    assert "self-check of the landmarks (5-fold over 8 scenes)" in printed
    assert "target points held-out RMS" in printed and "expected from the noise and the covariance" in printed
    doc = yaml.safe_load((out / "calibration.yaml").read_text(encoding="utf-8"))
    t = doc["self_check"]["targets"]
    assert "held_out" not in doc["self_check"]  # no free objects: no cross-camera self-check
    assert t["generalises"] is True and t["method"] == "k-fold" and len(t["scenes"]) == 8
    m = t["measures"]["point_mm"]
    assert m["unit"] == "mm" and m["observations"] == 24 and m["fits"] and not m["overfits"]
    assert m["held_out"]["rms"] > m["in_sample"]["rms"]
    assert doc["timings_s"]["self_check"] > 0
    v = verdict.verdict(doc)
    assert v.ok and v.headline.startswith("landmarks held out (RMS, nominal -> calibrated): points ")
    assert (out / "target_residuals_point_mm.svg").is_file() and (out / "target_residuals_point_mm.png").is_file()
    page = (out / "report.html").read_text(encoding="utf-8")
    assert 'id="target_residuals_point_mm"' in page and "Fixed and attached landmarks" in page
    assert not (out / "cross_camera_per_scene.svg").exists()
    # no free objects: the summary says there is no cross-camera distance instead of printing "nan mm"
    assert "No free objects seen by two cameras: no cross-camera distance." in page and "nan mm" not in page
    # no empty free-object tables: a sentence pointing at the landmarks' residuals instead
    assert "No views of free objects" in page and "<h3>worst views</h3>" not in page
    assert "effect on the objects not computed" not in page


def test_a_rig_with_free_objects_and_a_marker_reports_both(tmp_path):
    rig = {"cameras": BASE["cameras"], "truth": BASE["truth"], "calibrate": BASE["calibrate"],
           "markers": [{**STAND["markers"][0], "cameras": ["chest"]}],
           "objects": {**COMMON["objects"], "classes": {"apple": {"radius": 0.035, "count": 2}}}}
    res = simulate(write(tmp_path, rig), tmp_path / "sim")
    out = tmp_path / "out"
    assert cli.main(["run", str(res.config), "--out", str(out), "--no-report", "--quiet"]) == 0
    doc = yaml.safe_load((out / "calibration.yaml").read_text(encoding="utf-8"))
    sc = doc["self_check"]
    assert sc["generalises"] and sc["held_out"]["median"] < sc["nominal"]["median"]  # the free objects'
    assert sc["targets"]["generalises"] and sc["targets"]["method"] == sc["method"] == "k-fold"
    assert len(sc["targets"]["scenes"]) == len(sc["scenes"]) == 8
    headline = doc["verdict"]["headline"]
    assert headline.startswith("improved from")
    assert "; landmarks held out (RMS, nominal -> calibrated): points" in headline


def test_a_pose_landmark_prints_position_in_mm_and_orientation_in_degrees(tmp_path, capsys):
    """The summary line of a pose target was its m/rad residual RMS ×1000 as "mm"; now its position (mm) and
    orientation (degrees) apart, the same numbers as residuals.pose. The fixed board is re-estimated per fold."""
    (tmp_path / "samples.yaml").write_text(yaml.safe_dump(board_samples()), encoding="utf-8")
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(board_config("samples.yaml")), encoding="utf-8")
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--out", str(out), "--no-report"]) == 0
    doc = yaml.safe_load((out / "calibration.yaml").read_text(encoding="utf-8"))
    board, pose = doc["residuals"]["targets"]["board"], doc["residuals"]["pose"]["arm"]
    assert board["unit"] == "m, rad"
    assert board["position_mm"]["rms_before"] == pytest.approx(pose["position_mm"]["before"]["rms"], rel=1e-9)
    assert board["orientation_deg"]["rms"] == pytest.approx(pose["orientation_deg"]["after"]["rms"], rel=1e-9)
    printed = " ".join(capsys.readouterr().err.split())  # the summary goes to stderr, wrapped at 160 columns
    line = printed[printed.index("landmark board"):].split(" (whitened")[0]
    p, o = board["position_mm"], board["orientation_deg"]
    assert f"position {p['rms_before']:.2f} mm -> {p['rms']:.3f} mm" in line
    assert f"orientation {o['rms_before']:.3f}° -> {o['rms']:.4f}°" in line
    assert f"{board['rms_before'] * 1000:.2f} mm" not in line  # the old mixed figure
    t = doc["self_check"]["targets"]
    assert t["method"] == "k-fold-segments" and set(t["measures"]) == {"position_mm", "orientation_deg"}
    assert t["measures"]["position_mm"]["held_out"]["count"] == 25 and t["generalises"] is True


@pytest.mark.skipif(not INDUSTRIAL.is_file(), reason="../shared/data/external is absent (FG_CALIB_SHARED)")
def test_industrial_calibration_gets_a_self_check(tmp_path):
    """205 real target poses of one recording: folds of its samples, interleaved, as --pose-folds interleaved
    (the same held-out poses up to the solver's tolerance: the check warm-starts, --pose-folds starts nominal)."""
    doc = yaml.safe_load((ROOT / "configs" / "industrial_calibration.yaml").read_text(encoding="utf-8"))
    doc["robot"]["urdf"] = str(ROOT / "configs" / doc["robot"]["urdf"])
    doc["bags"][0]["path"] = str(INDUSTRIAL)
    path = tmp_path / "industrial.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    run = pipeline.calibrate(pipeline.prepare(config.load(path)))
    check = selfcheck.check_targets(run)
    assert check is not None and check.method == "k-fold-segments" and check.folds == 5 and check.generalises
    pos, ang = check.measures
    assert (pos.name, ang.name) == ("position_mm", "orientation_deg")
    assert pos.held_out.mean <= 0.55 and ang.held_out.mean <= 0.055
    assert pos.held_out.mean >= pos.in_sample.mean and ang.held_out.mean >= ang.in_sample.mean
    folds = pose_check.cross_validate(run.prepared, "interleaved")
    assert np.allclose(check.held_out_errors["position_mm"], folds.position * 1000, rtol=1e-3, atol=1e-4)
    print(f"\nindustrial_calibration held-out / in-sample mean: position {pos.held_out.mean:.4f} / "
          f"{pos.in_sample.mean:.4f} mm, orientation {ang.held_out.mean:.5f} / {ang.in_sample.mean:.5f} deg; RMS "
          f"expected {pos.expected_rms:.3f} mm, {ang.expected_rms:.4f} deg")


def test_the_verdict_names_a_landmark_misfit():
    doc = {"self_check": {"targets": {"measures": {"point_mm": {
        "unit": "mm", "held_out": {"rms": 4.11}, "in_sample": {"rms": 3.9}, "nominal": {"rms": 27.0},
        "expected_rms": 2.49, "overfits": False, "fits": False, "outlier_scenes": []}}}}}
    v = verdict.verdict(doc)
    assert not v.ok
    assert v.headline.startswith("landmarks do not generalise: points: held-out 4.11 mm is 1.7× what the noise")
