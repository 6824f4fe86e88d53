"""fg_calib.sim markers: a stand camera watching a marker on the gripper (no wrist camera) and a wrist camera
seeing a fixed board (no stand camera), simulated and calibrated through ``fgcalib run``; the gauges those
rigs bring are named in observability."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml

from fg_calib import cli, config, pipeline
from fg_calib.sim import SimError, load_scenario, simulate
from tests.helpers import observable_vs_truth
from tests.test_sim import BASE

ROOT = Path(__file__).resolve().parents[1]
ARM = [f"joint{i}" for i in range(1, 7)]
ABOVE = {"joint1": 0.04, "joint2": -1.29, "joint3": 0.45, "joint4": 0.10, "joint5": 1.40, "joint6": 0.95}
LEFT = {"joint1": 0.80, "joint2": -0.55, "joint3": 0.65, "joint4": -0.53, "joint5": 1.06, "joint6": 1.10}
JOINT_TRUTH = [0.01, -0.015, 0.012, -0.01, 0.015, -0.012]

COMMON = {
    "robot": {"urdf": str(ROOT / "data" / "demo" / "robot.urdf"), "base_frame": "robot_base_link"},
    "poses": {"above": ABOVE, "left": LEFT},
    "scenes": {"sample": {"count": 8, "poses": 3, "groups": {"A": {"centre": "above", "spread": 0.35},
                                                               "B": {"centre": "left", "spread": 0.35}}},
               "duration": 0.6, "move_time": 0.4, "settle": 0.1, "min_visible": 0, "max_tries": 400},
    "objects": {"classes": {"apple": {"radius": 0.035, "count": 0}}, "region": {"x": [0.25, 0.5], "y": [-0.25, 0.25]}},
    "noise": {"stereo": {"sigma_lateral": 0.001, "range_a": 0.001, "range_b": 0.002}, "view_sigma": 0.0005,
              "joint_sigma": 0.00005},
    "detector": {"drop": 0.0, "label_flip": 0.0, "false_positive": 0.0},
    "joint_rate": 20,
    "seed": 5,
}

STAND = {
    "cameras": [{"name": "chest", "frame": "chest_camera_link", "topic": "/chest", "fov": [1.9, 1.1],
                 "range": [0.3, 2.5], "rate": 10}],
    "truth": [{"joint": "chest_camera_joint", "offset": "origin",
               "value": {"x": 0.01, "y": -0.015, "z": 0.012, "roll": 0.01, "pitch": -0.015, "yaw": 0.02}},
              {"joints": ARM, "offset": "angle", "value": JOINT_TRUTH}],
    "calibrate": [{"joint": "chest_camera_joint", "offset": "origin"}, {"joints": ARM, "offset": "angle"}],
    "markers": [{"name": "led", "kind": "attached", "link": "end_link", "xyz": [0.05, 0.03, 0.02]}],
}

BOARD_POINTS = [{"label": f"b{i}", "xyz": xyz} for i, xyz in
                enumerate([[-0.06, -0.05, 0.0], [0.06, -0.05, 0.0], [0.06, 0.05, 0.0], [-0.06, 0.05, 0.0],
                           [0.0, 0.02, 0.0]])]
WRIST = {
    "cameras": [{"name": "arm", "frame": "arm_camera_link", "topic": "/arm", "fov": [1.5, 1.0],
                 "range": [0.1, 1.5], "rate": 10}],
    "truth": [{"joints": ARM, "offset": "angle", "value": JOINT_TRUTH},
              {"joint": "arm_camera_joint", "offset": "origin",
               "value": {"x": 0.008, "y": -0.01, "z": 0.009, "roll": 0.02, "pitch": -0.015, "yaw": 0.025}}],
    "calibrate": [{"joints": ARM, "offset": "angle"}, {"joint": "arm_camera_joint", "offset": "origin"}],
    "markers": [{"name": "board", "kind": "fixed", "xyz": [0.38, 0.0, 0.0], "rpy": [0.0, 0.0, 0.3],
                 "points": BOARD_POINTS, "known": False,
                 "truth": {"x": 0.01, "y": -0.01, "yaw": 0.02}}],
}


def write(tmp_path: Path, rig: dict, name: str = "scenario.yaml", **changes) -> Path:
    data = {**copy.deepcopy(COMMON), **copy.deepcopy(rig), **changes}
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def calibrate(tmp_path: Path, rig: dict) -> tuple[dict, dict]:
    res = simulate(write(tmp_path, rig), tmp_path / "sim")
    out = tmp_path / "out"
    assert cli.main(["run", str(res.config), "--out", str(out), "--no-check", "--no-report"]) == 0
    return (yaml.safe_load((out / "calibration.yaml").read_text()), yaml.safe_load(res.truth.read_text()))


def within_3_sigma(doc: dict, truth: dict) -> list[str]:
    rows = observable_vs_truth(doc, truth["parameters"])
    for name, est, true, sigma in rows:
        assert abs(est - true) <= 3 * sigma + 1e-9, (name, est, true, sigma)
    return [name for name, *_ in rows]


def test_stand_camera_and_gripper_marker(tmp_path):
    """No wrist camera: the stand camera watching an LED on the gripper calibrates the arm (joints 2-6, the
    stand mount); joint1's offset and the mount turning with it about joint1's axis are the named gauge."""
    doc, truth = calibrate(tmp_path, STAND)
    assert truth["markers"][0]["name"] == "led" and truth["markers"][0]["link"] == "end_link"
    checked = within_3_sigma(doc, truth)
    assert {f"joint{i}.angle" for i in range(2, 7)} <= set(checked)
    notes = [d["note"] for d in doc["unobservable"]]
    assert len(notes) == 1 and "absorbs joint1's angle offset" in notes[0], notes
    assert "lock joint1" in doc["unobservable"][0]["suggestion"]
    assert doc["residuals"]["targets"]["led"]["kind"] == "attached"


def test_wrist_camera_and_fixed_board(tmp_path):
    """No stand camera: the wrist camera seeing a board of unknown pose on the table calibrates the wrist
    mount and the joint offsets it can; joint1 turns the board with it (named), joint6 the mount (named)."""
    doc, truth = calibrate(tmp_path, WRIST)
    board = truth["markers"][0]
    assert board["kind"] == "fixed" and len(board["points"]) == 5
    checked = within_3_sigma(doc, truth)
    assert {f"joint{i}.angle" for i in range(2, 6)} <= set(checked)
    assert {"arm_camera_joint.x", "arm_camera_joint.z", "arm_camera_joint.yaw"} <= set(checked)
    notes = " | ".join(d["note"] for d in doc["unobservable"])
    assert "fixed landmark(s) board absorbs joint1's angle offset" in notes, notes
    assert "absorbs joint6's angle offset" in notes, notes
    # the board's pose is estimated: close to its true pose
    est = doc["fixed_landmarks"]["board"]
    assert max(abs(a - b) for a, b in zip(est["xyz"], board["pose"]["xyz"])) < 0.02


def test_generated_config_has_the_landmarks(tmp_path):
    res = simulate(write(tmp_path, STAND, seed=1, scenes={**COMMON["scenes"], "sample": {
        **COMMON["scenes"]["sample"], "count": 1, "poses": 1}}), tmp_path / "sim")
    cfg = config.load(res.config)
    (led,) = cfg.landmarks
    assert (led.name, led.kind, led.link, led.labels, led.xyz) == ("led", "attached", "end_link", ("led",),
                                                                  (0.05, 0.03, 0.02))
    assert len(cfg.cameras) == 1


def test_bad_markers(tmp_path):
    with pytest.raises(SimError, match=r"markers\[0\]\.link: the URDF .* has no link 'end_lnk'"):
        simulate(write(tmp_path, {**STAND, "markers": [{**STAND["markers"][0], "link": "end_lnk"}]}), tmp_path / "o")
    with pytest.raises(SimError, match=r"cameras: name at least two cameras"):
        load_scenario(write(tmp_path, {**STAND, "markers": []}, name="two.yaml"))


def test_recalibrate_with_an_attached_landmark(tmp_path):
    """recalibrate --free on a rig whose camera sees only an attached marker (its position estimated too):
    the freed mount is solved again, the marker's row is held like any parameter."""
    rig = {**STAND, "markers": [{**STAND["markers"][0], "free": ["x", "y", "z"], "truth": {"x": 0.004, "z": -0.003}}]}
    res = simulate(write(tmp_path, rig), tmp_path / "sim")
    first, again = tmp_path / "out", tmp_path / "again"
    assert cli.main(["run", str(res.config), "--out", str(first), "--no-check", "--no-report", "--quiet"]) == 0
    doc = yaml.safe_load((first / "calibration.yaml").read_text())
    led = doc["parameters"]["led_joint"]
    assert led["kind"] == "origin" and led["free"] == ["x", "y", "z"]
    assert abs(led["estimate"]["x"] - 0.004) < 3 * led["sigma"]["x"] + 1e-9
    assert cli.main(["recalibrate", str(res.config), "--from", str(first), "--free", "chest_camera_joint",
                     "--out", str(again), "--no-report", "--quiet"]) == 0
    doc2 = yaml.safe_load((again / "calibration.yaml").read_text())
    assert doc2["mode"] == "hold" and doc2["parameters"]["led_joint"]["held"] is True
    assert doc2["parameters"]["chest_camera_joint"]["held"] is False
    assert "led_joint" not in (again / "calibrated.urdf").read_text()


def test_still_camera_views_follow_what_they_see(tmp_path):
    """A still stand camera seeing free objects and a gripper LED: its views of the objects span the scene
    (the arm moving does not cut them), its views of the LED one per arm pose."""
    data = copy.deepcopy(BASE)
    data["markers"] = [{"name": "led", "kind": "attached", "link": "end_link", "xyz": [0.05, 0.03, 0.02],
                        "cameras": ["chest"]}]
    data["scenes"] = {**data["scenes"], "explicit": [{"poses": ["above", "left"]}, {"poses": ["left", "above"]}]}
    data["detector"] = {"drop": 0.0, "label_flip": 0.0, "false_positive": 0.0}
    path = tmp_path / "mixed.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    res = simulate(path, tmp_path / "sim")
    prep = pipeline.prepare(config.load(res.config))
    chest = [v for v in prep.data.views if prep.data.cameras[v.camera].name == "chest"]
    for scene in (0, 1):
        objects = [v for v in chest if v.scene == scene and v.landmark is None]
        led = [v for v in chest if v.scene == scene and v.landmark == "led"]
        assert objects and len({v.segment for v in objects}) == 1
        assert len(led) == 2 and len({v.segment for v in led}) == 2
        assert not {v.segment for v in led} & {v.segment for v in objects}
    assert len(prep.assoc.targets) == 2 and prep.assoc.landmarks
