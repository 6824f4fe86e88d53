"""2-D pixel views of attached and fixed landmarks end to end (issue 10): a monocular stand camera watching a
marker target of several labelled points on the gripper, and a monocular wrist camera seeing a board on the
table, simulated (the markers rendered as Detection2DArray points), calibrated through ``fgcalib run`` and
checked against the simulator's truth within 3 sigma."""

from __future__ import annotations

import copy

import pytest
import yaml

from tests.test_sim_targets import BOARD_POINTS, STAND, WRIST, calibrate, within_3_sigma, write

MONO = {"width": 640, "height": 480, "distortion_model": "plumb_bob", "distortion": [-0.1, 0.02, 0.0005, -0.0003],
        "pixel_sigma": 0.5, "pixel_view_sigma": 0.2}
CUBE = [{"label": f"m{i}", "xyz": xyz} for i, xyz in
        enumerate([[0.05, 0.03, 0.02], [0.05, -0.03, 0.02], [0.05, 0.0, 0.06], [0.02, 0.03, -0.02]])]


def monocular(rig: dict, **marker) -> dict:
    out = copy.deepcopy(rig)
    for cam in out["cameras"]:
        cam["monocular"] = dict(MONO)
    out["markers"] = [{**out["markers"][0], **marker}]
    return out


def test_monocular_stand_camera_and_gripper_marker_target(tmp_path, capsys):
    """A four-point marker target on the gripper seen in pixels by the stand camera only: the arm's joints
    2-6 and the stand mount within 3 sigma; joint1 with the mount about its axis is the named gauge."""
    rig = monocular(STAND, xyz=[0.0, 0.0, 0.0], points=CUBE)
    doc, truth = calibrate(tmp_path, rig)
    cfg = yaml.safe_load((tmp_path / "sim" / "config.yaml").read_text())
    assert cfg["cameras"][0]["observation"] == "pixel" and len(cfg["landmarks"][0]["points"]) == 4
    led = doc["residuals"]["targets"]["led"]
    assert doc["data"]["observations"] == 0 and led["unit"] == "px" and led["rms"] < 1.0 < led["rms_before"]
    checked = within_3_sigma(doc, truth)
    assert {f"joint{i}.angle" for i in range(2, 7)} <= set(checked)
    notes = [d["note"] for d in doc["unobservable"]]
    assert any("absorbs joint1's angle offset" in n for n in notes), notes
    assert led["kind"] == "attached"
    printed = " ".join((lambda c: c.out + c.err)(capsys.readouterr()).split())
    # the terminal gives the error per observation (a pixel residual's length, as the self-check): exactly √2 x
    # `rms`, which is per coordinate
    px = led["pixel_px"]
    assert f"landmark led (attached): {led['observations']} observations, residual RMS {px['rms_before']:.2f} px " \
        f"-> {px['rms']:.3f} px per observation" in printed, printed
    assert px["rms"] == pytest.approx(2**0.5 * led["rms"], rel=1e-9)


def test_monocular_wrist_camera_and_fixed_board(tmp_path):
    """The wrist camera seeing a board of unknown pose in pixels: the wrist mount and joints 2-5 within
    3 sigma, the board placed near its true pose; and with the board's pose known (given, held) as well."""
    (tmp_path / "free").mkdir()
    (tmp_path / "known").mkdir()
    doc, truth = calibrate(tmp_path / "free", monocular(WRIST))
    board = truth["markers"][0]
    checked = within_3_sigma(doc, truth)
    assert {f"joint{i}.angle" for i in range(2, 6)} <= set(checked)
    assert {"arm_camera_joint.x", "arm_camera_joint.z"} <= set(checked)
    est = doc["fixed_landmarks"]["board"]
    assert max(abs(a - b) for a, b in zip(est["xyz"], board["pose"]["xyz"])) < 0.02

    known = monocular(WRIST, known=True, truth=None, points=BOARD_POINTS)
    doc, truth = calibrate(tmp_path / "known", known)
    assert "free" not in yaml.safe_load((tmp_path / "known" / "sim" / "config.yaml").read_text())["landmarks"][0]
    checked = within_3_sigma(doc, truth)
    assert {f"joint{i}.angle" for i in range(1, 6)} <= set(checked)  # a known board fixes joint1 too
    assert {"arm_camera_joint.x", "arm_camera_joint.z"} <= set(checked), checked


def test_markers_render_as_pixel_detections(tmp_path):
    from fg_calib import config, pipeline
    from fg_calib.sim import simulate

    res = simulate(write(tmp_path, monocular(STAND, xyz=[0.0, 0.0, 0.0], points=CUBE)), tmp_path / "sim")
    prep = pipeline.prepare(config.load(res.config))
    views = prep.data.views
    assert views and {v.kind for v in views} == {"pixel"} and {v.landmark for v in views} == {"led"}
    assert {v.z.shape for v in views} == {(2,)}
