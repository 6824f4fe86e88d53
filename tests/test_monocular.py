"""Monocular cameras end to end (issue 10, 2-D pixel observations): the demo's robot with a monocular stand
camera and a monocular wrist camera, 2-D detections only (vision_msgs/Detection2DArray + sensor_msgs/CameraInfo,
free objects), simulated, calibrated through the CLI, checked against the simulator's truth: every observable
estimate within 3 σ, the noise model fits, and on held-out scenes of the same truth the calibration places the
views' rays as close as the true URDF does (held-out metric: the median over landmarks of the mean closest
distance between their views' rays, association.cross_camera_distances; floor: the true URDF on the same
detections). Also the bad-input errors of the 2-D path, through the CLI."""

from __future__ import annotations

import dataclasses
import re
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml

from fg_calib import analysis, calibration_file, config, pipeline, selfcheck
from fg_calib.association import Association, cross_camera_distances
from fg_calib.cli import main
from fg_calib.robot import NO_OFFSETS, KinematicTree
from tests.helpers import observable_vs_truth

ROOT = Path(__file__).resolve().parents[1]
MONO = {"width": 640, "height": 480, "distortion_model": "plumb_bob", "distortion": [-0.1, 0.02, 0.0005, -0.0003],
        "pixel_sigma": 0.5, "pixel_view_sigma": 0.3}


def scenario(tmp: Path, name: str, seed: int, count: int, monocular: tuple[str, ...] = ("chest", "arm"),
             **mono) -> Path:
    """The demo's scenario with the cameras named in ``monocular`` 2-D (the others stay stereo)."""
    sc = yaml.safe_load((ROOT / "data" / "demo" / "scenario.yaml").read_text())
    sc["robot"]["urdf"] = str(ROOT / "data" / "demo" / "robot.urdf")
    for cam in sc["cameras"]:
        cam.update(fov=[1.2, 0.9], rate=10)
        if cam["name"] in monocular:
            cam["monocular"] = {**MONO, **mono}
    sc["scenes"]["sample"].update(count=count, poses=[3, 4])
    sc["scenes"].update(duration=0.8, move_time=0.5, settle=0.1)
    sc["detector"] = {"surface": True, "drop": 0.05, "label_flip": 0.0, "false_positive": 0.02}
    sc.update(seed=seed, output={**sc["output"], "dir": str(tmp / name), "storage": "mcap"})
    (tmp / f"{name}.yaml").write_text(yaml.safe_dump(sc))
    assert main(["simulate", str(tmp / f"{name}.yaml"), "--quiet"]) == 0
    return tmp / name


@pytest.fixture(scope="module")
def train(tmp_path_factory):
    return scenario(tmp_path_factory.mktemp("mono"), "train", 2025, 12)


def test_monocular_stand_and_wrist_cameras(train, tmp_path):
    cfg = yaml.safe_load((train / "config.yaml").read_text())
    assert [c["observation"] for c in cfg["cameras"]] == ["pixel", "pixel"]
    assert main(["run", str(train / "config.yaml"), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    doc = yaml.safe_load((tmp_path / "out" / "calibration.yaml").read_text())
    page = (tmp_path / "out" / "report.html").read_text()
    assert "2-D (pixel) observations: chest" in page and not (tmp_path / "out" / "residuals.svg").exists()
    truth = yaml.safe_load((train / "truth.yaml").read_text())["parameters"]
    rows = observable_vs_truth(doc, truth)
    assert len(rows) >= 12
    for name, est, true, sigma in rows:
        assert abs(est - true) <= 3 * sigma, f"{name}: {est} vs truth {true} (σ {sigma})"
    assert 0.5 <= doc["residuals"]["variance_factor"] <= 1.5
    pixels = doc["residuals"]["pixels"]
    assert set(pixels) == {"chest", "arm"} and all(p["rms_px"] < 1.0 < p["rms_before_px"] for p in pixels.values())
    assert doc["intrinsics"]["arm"]["source"].startswith("camera_info /yolo_arm_detection/camera_info")
    assert doc["data"]["observations"] == 0  # no 3-D views: every observation is a pixel one

    held_sim = scenario(tmp_path, "held", 3025, 6)
    held_cfg = config.load(held_sim / "config.yaml")
    true_tree = KinematicTree.load(held_sim / "truth.urdf", held_cfg.robot.base_frame)
    held = pipeline.prepare(held_cfg, model=true_tree)  # associated under the truth: the same landmarks for both
    ours = np.median(cross_camera_distances(held.data, held.assoc, KinematicTree.load(tmp_path / "out" /
                                                                                      "calibrated.urdf"),
                                            NO_OFFSETS, {}))
    floor = np.median(cross_camera_distances(held.data, held.assoc, true_tree, NO_OFFSETS, {}))
    nominal = np.median(cross_camera_distances(held.data, held.assoc, held.tree, NO_OFFSETS, {}))
    assert ours <= 1.2 * floor < nominal


def _config(sim: Path, tmp: Path, name: str, **camera) -> Path:
    """The simulated config with every camera's keys updated by ``camera`` (intrinsics merged)."""
    cfg = yaml.safe_load((sim / "config.yaml").read_text())
    for c in cfg["cameras"]:
        c.update({k: v for k, v in camera.items() if k != "intrinsics"})
        c["intrinsics"] = {**c["intrinsics"], **camera.get("intrinsics", {})}
    cfg["robot"]["urdf"] = str(sim / "nominal.urdf")
    cfg["bags"] = [{**b, "path": str(sim / b["path"])} for b in cfg["bags"]]
    path = tmp / name
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_refined_focal_lengths(train, tmp_path):
    """The focal lengths given 1.5 % off (475 px for the true 467.7): both cameras' fx, fy refined, the
    offsets still within 3 σ of the truth, the focal lengths within 3 σ of the true ones."""
    path = _config(train, tmp_path, "focal.yaml", intrinsics={
        "camera_info": None, "fx": 475.0, "fy": 475.0, "cx": 319.5, "cy": 239.5, "distortion": MONO["distortion"],
        "free": ["fx", "fy"]})
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet", "--no-report", "--no-check"]) == 0
    doc = yaml.safe_load((tmp_path / "out" / "calibration.yaml").read_text())
    truth = yaml.safe_load((train / "truth.yaml").read_text())["parameters"]
    for name, est, true, sigma in observable_vs_truth(doc, truth):
        assert abs(est - true) <= 3 * sigma, f"{name}: {est} vs truth {true} (σ {sigma})"
    true_f = 320.0 / np.tan(0.6)  # the scenario's default: the 1.2 rad fov fills the 640 px width
    for cam in ("chest", "arm"):
        refined = doc["intrinsics"][cam]["refined"]
        assert set(refined) == {"fx", "fy"}
        for r in refined.values():
            assert abs(r["estimate"] - true_f) <= 3 * r["sigma"]
            assert r["sigma"] < abs(475.0 - true_f)  # the data pin it tighter than the error it had
    assert doc["intrinsics"]["arm"]["source"] == "config"


@pytest.mark.parametrize(("change", "message"), [
    ({"intrinsics": {"camera_info": "/nowhere/camera_info"}},
     r"camera 'chest': cameras\[0\]\.intrinsics\.camera_info: no sensor_msgs/CameraInfo on topic "
     r"'/nowhere/camera_info'"),
    ({"intrinsics": {"camera_info": None, "fx": 500.0, "fy": 500.0, "cx": 320.0, "cy": 240.0,
                     "distortion_model": "equidistant"}},
     r"cameras\[0\]\.intrinsics\.distortion_model: unknown distortion_model 'equidistant'"),
    ({"observation": "point", "intrinsics": None},
     r"topic /yolo_chest_detection carries 2-D detections .* cameras\[0\]\.observation is 'point'"),
])
def test_bad_input_is_one_line(train, tmp_path, capsys, change, message):
    path = _config(train, tmp_path, "bad.yaml", **{k: v for k, v in change.items() if k != "intrinsics"},
                   intrinsics=change.get("intrinsics") or {})
    if change.get("intrinsics", {}) is None:  # no intrinsics at all
        cfg = yaml.safe_load(path.read_text())
        for c in cfg["cameras"]:
            c.pop("intrinsics")
        path.write_text(yaml.safe_dump(cfg))
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("error: ") and re.search(message, err), err


def test_mixed_rig_stereo_stand_and_monocular_wrist(tmp_path):
    """One stereo camera (3-D points) and one monocular camera (pixels) in one graph: each object's 3-D and
    2-D views associated together (point-to-ray distances), every observable estimate within 3 σ."""
    sim = scenario(tmp_path, "mixed", 2025, 10, monocular=("arm",))
    cfg = config.load(sim / "config.yaml")
    assert [c.observation for c in cfg.cameras] == ["point", "pixel"]
    run = pipeline.calibrate(pipeline.prepare(cfg))
    p = run.problem
    assert len(p.observations) >= 30 and len(p.pixels) >= 60
    # most landmarks hold the stereo camera's view and the wrist camera's (the others: wrist-only 2-D ones)
    kinds = [{run.prepared.data.views[v].kind for v in lm.views} for lm in run.prepared.assoc.landmarks]
    assert sum(k == {"point", "pixel"} for k in kinds) >= 0.8 * len(kinds)
    assert 0.5 <= run.posterior.variance_factor <= 1.5
    truth = yaml.safe_load((sim / "truth.yaml").read_text())["parameters"]
    for name, est, true, sigma in observable_vs_truth(calibration_file.document(run), truth):
        assert abs(est - true) <= 3 * sigma, f"{name}: {est} vs truth {true} (σ {sigma})"


def test_inspect_names_the_intrinsics_source_and_frame_convention(train, capsys):
    assert main(["inspect", str(train / "config.yaml")]) == 0
    printed = capsys.readouterr()
    out = " ".join((printed.out + printed.err).split())
    assert ("camera 'arm' (2-D views): intrinsics from camera_info /yolo_arm_detection/camera_info (scene_000): "
            "plumb_bob fx 467.743") in out
    assert "frame arm_camera_link: REP 103 body (x forward, y left, z up: intrinsics.optical: false)" in out


def test_refined_intrinsics_used_after_the_solve(train, tmp_path, monkeypatch):
    """The focal lengths recorded 2 % off (CameraInfo's fx, fy given as 1.02 x the truth), fx, fy refined: the
    estimates within 3 σ of the truth; calibration.yaml carries them as a camera_info YAML (K, D, R, P) with
    their sigmas; the in-sample and held-out figures project the views with the refined intrinsics, and are
    better than with the recorded ones (the held-out check before the fix: the recorded intrinsics under the
    calibrated URDF)."""
    true_f = float(320.0 / np.tan(0.6))
    path = _config(train, tmp_path, "off.yaml", intrinsics={
        "camera_info": None, "fx": 1.02 * true_f, "fy": 1.02 * true_f, "cx": 319.5, "cy": 239.5,
        "distortion": MONO["distortion"], "free": ["fx", "fy"]})
    run = pipeline.calibrate(pipeline.prepare(config.load(path)))
    doc = calibration_file.document(run)
    for cam in ("chest", "arm"):
        block = doc["intrinsics"][cam]
        est = {n: (r["estimate"], r["sigma"]) for n, r in block["refined"].items()}
        for n in ("fx", "fy"):
            assert abs(est[n][0] - true_f) <= 3 * est[n][1], f"{cam}.{n}: {est[n]} vs truth {true_f}"
        info, sigma = block["camera_info"], block["camera_info_sigma"]
        k = info["camera_matrix"]["data"]
        assert (k[0], k[4], k[2], k[5], k[8]) == (est["fx"][0], est["fy"][0], 319.5, 239.5, 1.0)
        assert info["projection_matrix"]["data"] == k[:3] + [0.0] + k[3:6] + [0.0] + k[6:] + [0.0]
        assert info["distortion_coefficients"]["data"] == [*MONO["distortion"], 0.0]
        assert info["distortion_model"] == "plumb_bob" and info["camera_name"] == cam
        assert sigma["camera_matrix"]["data"][0] == est["fx"][1] and sigma["camera_matrix"]["data"][2] == 0.0
        assert block["values"]["fx"] == est["fx"][0]
    recorded_in = float(np.median(cross_camera_distances(run.prepared.data, run.prepared.assoc, run.prepared.tree,
                                                         run.offsets, run.radii)))
    refined_in = float(np.median(run.cross_after))
    assert refined_in < 0.5 * recorded_in, (refined_in, recorded_in)
    held = selfcheck.check(run)
    assert held is not None
    monkeypatch.setattr(selfcheck, "solved_data", lambda data, problem, values: data)  # the recorded intrinsics
    recorded = selfcheck.check(run)
    assert recorded is not None
    assert held.held_out.median < 0.6 * recorded.held_out.median, (held.held_out.median, recorded.held_out.median)
    assert held.in_sample.median < 0.5 * recorded.in_sample.median  # the scenes as recorded (with rejects)


def test_recalibrate_projects_with_the_earlier_refined_intrinsics(train, tmp_path):
    """A run refining fx, fy (recorded 2 % off), then recalibrate on the same data: the new data is associated
    and solved with the earlier run's refined intrinsics (their values, and the means of their priors), not the
    recorded ones."""
    true_f = float(320.0 / np.tan(0.6))
    path = _config(train, tmp_path, "off.yaml", intrinsics={
        "camera_info": None, "fx": 1.02 * true_f, "fy": 1.02 * true_f, "cx": 319.5, "cy": 239.5,
        "distortion": MONO["distortion"], "free": ["fx", "fy"]})
    first, again = tmp_path / "first", tmp_path / "again"
    assert main(["run", str(path), "--out", str(first), "--no-check", "--no-report", "--quiet"]) == 0
    assert main(["recalibrate", str(path), "--from", str(first), "--free", "arm_camera_joint", "--out", str(again),
                 "--no-report", "--quiet"]) == 0
    before = yaml.safe_load((first / "calibration.yaml").read_text())["intrinsics"]
    after = yaml.safe_load((again / "calibration.yaml").read_text())["intrinsics"]
    for cam in ("chest", "arm"):
        assert after[cam]["source"] == "config, refined earlier"
        for n in ("fx", "fy"):
            assert after[cam]["refined"][n]["prior"] == before[cam]["refined"][n]["estimate"]
            # the same data: the estimate stays where the earlier run put it
            assert abs(after[cam]["refined"][n]["estimate"] - before[cam]["refined"][n]["estimate"]) \
                <= before[cam]["refined"][n]["sigma"]


def test_principal_point_resting_on_one_landmark_is_named(train, tmp_path):
    """fx, fy, cx, cy of both cameras refined from the true values (issue 10's 23 σ run): in scene 0 the stand
    camera's view of one apple and the wrist camera's view of another cross by chance and become one landmark;
    with the stand mount's rotation locked, (cy, fy, mount z) is a near-gauge for objects on the table, so that one
    wrong match pulls cy ≈ 22 px (24 σ) and the mount's z 4 cm off with no visible residual. The run names it: a
    warning that cy rests on that landmark (σ ×7 without it), the direction, and what to lock. Without the
    landmark every estimate is within 3 σ and nothing is named."""
    true_f = float(320.0 / np.tan(0.6))
    path = _config(train, tmp_path, "centre.yaml", intrinsics={
        "camera_info": None, "fx": true_f, "fy": true_f, "cx": 319.5, "cy": 239.5,
        "distortion": MONO["distortion"], "free": ["fx", "fy", "cx", "cy"]})
    run = pipeline.calibrate(pipeline.prepare(config.load(path)))
    doc = calibration_file.document(run)
    cy = doc["intrinsics"]["chest"]["refined"]["cy"]
    assert abs(cy["estimate"] - 239.5) > 10 * cy["sigma"]  # the situation reproduced
    named = [w for w in doc.get("warnings", []) if "rests on one landmark" in w]
    assert len(named) == 1 and named[0].startswith("intrinsics.chest.cy rests on one landmark (scene 0 "), named
    assert "chest_camera_joint.z" in named[0] and "drop it from cameras[0].intrinsics.free" in named[0]
    levs = analysis.intrinsics_leverage(run.problem, run.solution.values, run.posterior)
    assert [lev.axis for lev in levs] == ["intrinsics.chest.cy"] and levs[0].sigma_without > 5 * levs[0].sigma

    wrong = run.prepared.assoc.landmarks[levs[0].landmark]
    kept = [dataclasses.replace(lm, index=i) for i, lm in enumerate(
        lm for lm in run.prepared.assoc.landmarks if lm.views != wrong.views)]
    again = pipeline.calibrate(dataclasses.replace(run.prepared, assoc=Association(kept, Counter(), [])))
    clean = calibration_file.document(again)
    assert not [w for w in clean.get("warnings", []) if "rests on one landmark" in w]
    truth = yaml.safe_load((train / "truth.yaml").read_text())["parameters"]
    for name, est, true, sigma in observable_vs_truth(clean, truth):
        assert abs(est - true) <= 3 * sigma, f"{name}: {est} vs truth {true} (σ {sigma})"
    for n, r in clean["intrinsics"]["chest"]["refined"].items():
        assert abs(r["estimate"] - {"fx": true_f, "fy": true_f, "cx": 319.5, "cy": 239.5}[n]) <= 3 * r["sigma"], n
