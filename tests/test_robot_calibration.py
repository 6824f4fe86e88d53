"""Peer known answers: robot_calibration's head-camera-sees-gripper-LED tests (mikeferguson/robot_calibration,
``error_block_tests.cpp`` and ``error_block_tests2.cpp``; ../shared/data/external/README.md).

The URDF, the joint values and the LED points are read out of the C++ files at test time (nothing of
them is copied here). Each of the three samples becomes a still hold in a ROS bag (joint states and the
LED's 3-D detections in the head camera's optical frame); the LED is an attached landmark on
``gripper_led_frame`` (its origin: robot_calibration's feature point (0, 0, 0)). Asserted: the nominal
data has zero cost, and the −0.05 m reading error on the prismatic ``arm_lift_joint`` is recovered as an
angle offset of 0.05 ± 0.001 m by ``fgcalib run``.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from fg_calib import cli, config, pipeline
from fg_calib.bags.writer import BagWriter
from fg_calib.graph import build_problem

SHARED = Path(os.environ.get("FG_CALIB_SHARED", Path(__file__).resolve().parents[1].parent / "shared"))
TESTS = SHARED / "data" / "external" / "robot_calibration_tests"
CAMERA_FRAME = "head_camera_rgb_optical_frame"
NOMINAL, READING_ERROR = TESTS / "error_block_tests.cpp", TESTS / "error_block_tests2.cpp"

pytestmark = pytest.mark.skipif(not NOMINAL.exists() or not READING_ERROR.exists(),
                                reason="../shared/data/external/robot_calibration_tests is absent")


def urdf_of(source: str) -> str:
    """The inline ``robot_description``: its string literals joined."""
    body = source.split("std::string robot_description =", 1)[1].split(";", 1)[0]
    return "".join(re.findall(r'"((?:[^"\\]|\\.)*)"', body))


def samples_of(source: str) -> list[tuple[dict[str, float], np.ndarray]]:
    """The CalibrationData messages the test pushes: (joint positions, the camera's LED point (m)) each,
    by replaying the test body's assignments. The name list repeats arm_lift_joint (index 0 and 9): its
    first entry is the reading (robot_calibration's chain takes the first match; the error is added there)."""
    body = source.split("TEST(", 1)[1]
    names: dict[int, str] = {}
    positions: dict[int, float] = {}
    point = np.zeros(3)
    out = []
    for line in body.splitlines():
        line = line.split("//", 1)[0].strip()
        if m := re.match(r'msg\.joint_states\.name\[(\d+)\] = "([^"]+)";', line):
            names[int(m[1])] = m[2]
        elif m := re.match(r"msg\.joint_states\.position\[(\d+)\] = ([-+0-9.eE]+);", line):
            positions[int(m[1])] = float(m[2])
        elif m := re.match(r"msg\.observations\[0\]\.features\[0\]\.point\.([xyz]) = ([-+0-9.eE]+);", line):
            point["xyz".index(m[1])] = float(m[2])
        elif line == "data.push_back(msg);":
            q: dict[str, float] = {}
            for i in sorted(names):
                q.setdefault(names[i], positions[i])
            out.append((q, point.copy()))
    return out


def write_inputs(source: str, folder: Path) -> Path:
    """The URDF, a bag of the samples (each a 1 s still hold, 2 s apart) and a config; returns the config."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "maxwell.urdf").write_text(urdf_of(source), encoding="utf-8")
    with BagWriter(folder / "led.bag", "ros1") as bag:
        for k, (q, led) in enumerate(samples_of(source)):
            start = 1.0 + 3.0 * k
            for t in np.arange(start, start + 1.2, 0.02):
                bag.write_joint_state(float(t), list(q), np.array(list(q.values())))
            for t in np.arange(start + 0.1, start + 1.1, 0.1):
                bag.write_detections("/head_camera/led", float(t), CAMERA_FRAME, ["led"], led[None, :])
    doc = {
        "robot": {"urdf": "maxwell.urdf", "base_frame": "base_link"},
        "bags": [{"path": "led.bag"}],
        "cameras": [{"name": "head", "frame": CAMERA_FRAME, "topic": "/head_camera/led"}],
        "landmarks": [{"name": "led", "kind": "attached", "link": "gripper_led_frame", "labels": ["led"]}],
        "parameters": [{"joint": "arm_lift_joint", "offset": "angle"}],
        "objects": {"surface_offset": 0.0},
        "priors": {"translation": 0.2},  # the 0.05 m error sits at the default 0.05 m bound
        "noise": {"model": "isotropic", "sigma": 0.002, "view_sigma": 0.001},
        "solver": {"robust": "none"},
        "output": {"dir": "out"},
    }
    (folder / "config.yaml").write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    return folder / "config.yaml"


def test_the_cpp_files_parse():
    """Three samples of ten joints (arm_lift_joint once) in each, as the tests' comments count them."""
    for path, lift in ((NOMINAL, 0.0), (READING_ERROR, -0.05)):
        samples = samples_of(path.read_text())
        assert len(samples) == 3
        assert all(len(q) == 9 and q["arm_lift_joint"] == lift for q, _ in samples)
        assert "gripper_led_frame" in urdf_of(path.read_text())


def test_nominal_data_has_zero_cost(tmp_path):
    """error_block_tests.cpp: the nominal URDF explains the LED points exactly (their initial cost ~1e-25)."""
    cfg = config.load(write_inputs(NOMINAL.read_text(), tmp_path))
    prep = pipeline.prepare(cfg)
    assert not prep.assoc.landmarks and len(prep.assoc.targets) == 3
    problem = build_problem(cfg, prep.tree, prep.data, prep.assoc, prep.specs)
    assert len(problem.targets) == 3
    residuals = np.concatenate(problem.target_residuals(problem.initial))
    assert residuals.size == 9
    assert 0.5 * float(residuals @ residuals) < 1e-12
    assert problem.graph.error(problem.initial) < 1e-12


def test_lift_reading_error_recovered(tmp_path, capsys):
    """error_block_tests2.cpp: −0.05 m read on arm_lift_joint; the calibration's offset is 0.05 ± 0.001."""
    path = write_inputs(READING_ERROR.read_text(), tmp_path)
    assert cli.main(["run", str(path), "--out", str(tmp_path / "out")]) == 0
    doc = yaml.safe_load((tmp_path / "out" / "calibration.yaml").read_text())
    offset = doc["parameters"]["arm_lift_joint"]["estimate"]
    assert abs(offset - 0.05) < 0.001
    assert doc["solver"]["status"] == "converged"
    # the calibrated URDF has the offset baked in and no landmark joint
    urdf = (tmp_path / "out" / "calibrated.urdf").read_text()
    assert "led_joint" not in urdf
