"""Bad input for pose observations through the CLI: one `error:` line naming the file and the entry, exit 2."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from fg_calib import cli

ROOT = Path(__file__).resolve().parents[1]
URDF = ROOT / "configs" / "industrial_calibration.urdf"
POSE = {"x": 0.1, "y": -0.2, "z": 0.9, "qw": 1.0, "qx": 0.0, "qy": 0.0, "qz": 0.0}


def _setup(tmp_path, entries, label="target", landmarks=True, mapping=True):
    data = tmp_path / "measurements.yaml"
    data.write_text(yaml.safe_dump(entries), encoding="utf-8")
    bag = {"path": data.name, "format": "measurements", "scene_gap": None}
    if mapping:
        bag["mapping"] = {"joints": {"target_joints": ["j1", "j2"]},
                          "observations": [{"key": "pose", "kind": "pose", "topic": "/m", "label": label}]}
    cfg = {"robot": {"urdf": str(URDF), "base_frame": "positioner_base"}, "bags": [bag],
           "cameras": [{"name": "metrology", "frame": "metrology_camera", "topic": "/m", "observation": "pose"}],
           "parameters": [{"joint": "metrology_camera_joint", "offset": "origin"}],
           "solver": {"robust": "none"}}
    if landmarks:
        cfg["landmarks"] = [{"name": "target", "kind": "attached", "link": "ic_positioner_flange",
                             "labels": ["target"], "xyz": [0.17, -0.65, 0.5], "free": ["x", "y", "z"]}]
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(cfg), encoding="utf-8")
    return path, data


def _entries(n=12, **change):
    rng = np.random.default_rng(0)
    out = {}
    for i in range(n):
        out[str(1000 + 10 * i)] = {"target_joints": [float(v) for v in rng.uniform(-1, 1, 2)], "pose": dict(POSE)}
    first = out["1000"]
    first["pose"].update(change.pop("pose", {}))
    first.update(change)
    return out


def _error(capsys, path, tmp_path):
    code = cli.main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet", "--no-report"])
    err = capsys.readouterr().err.strip()
    return code, err


@pytest.mark.parametrize("change, expected", [
    ({"pose": {"qw": 0.9}}, "entry '1000': pose: the quaternion (qw, qx, qy, qz) = (0.9, 0.0, 0.0, 0.0) has norm "
                            "0.9, off unit by 0.1 (tolerance 0.001)"),
    ({"pose": {"z": float("nan")}}, "entry '1000': pose.z is nan, not a finite number"),
    ({"target_joints": [0.1]}, "entry '1000': target_joints has 1 positions, the mapping names 2 joints"),
])
def test_bad_pose_entries(tmp_path, capsys, change, expected):
    path, data = _setup(tmp_path, _entries(**change))
    code, err = _error(capsys, path, tmp_path)
    assert code == 2 and err.count("\n") == 0, err
    assert err.startswith(f"error: {data}: ") and expected in err, err


def test_a_pose_label_no_landmark_has(tmp_path, capsys):
    path, data = _setup(tmp_path, _entries(), label="board")
    code, err = _error(capsys, path, tmp_path)
    assert code == 2 and err.count("\n") == 0, err
    assert "measured the pose of label 'board' on topic /m, which no landmark has (landmarks' labels: target)" in err


def test_pose_camera_without_landmarks(tmp_path, capsys):
    path, _ = _setup(tmp_path, _entries(), landmarks=False)
    code, err = _error(capsys, path, tmp_path)
    assert code == 2 and "which no landmark has (landmarks' labels: none" in err and err.count("\n") == 0, err


def test_measurements_need_a_mapping(tmp_path, capsys):
    path, _ = _setup(tmp_path, _entries(), mapping=False)
    code, err = _error(capsys, path, tmp_path)
    assert code == 2 and "bags[0].mapping: format measurements needs a mapping" in err and err.count("\n") == 0, err


def test_an_unknown_joint_in_the_mapping(tmp_path, capsys):
    path, data = _setup(tmp_path, _entries())
    cfg = yaml.safe_load(path.read_text())
    cfg["bags"][0]["mapping"]["joints"] = {"target_joints": ["j1", "joint_2"]}
    path.write_text(yaml.safe_dump(cfg))
    code, err = _error(capsys, path, tmp_path)
    assert code == 2 and f"{data}: entry '1000': joint 'joint_2' is not a joint of the robot" in err, err


def test_good_entries_calibrate(tmp_path, capsys):
    """The same small file with consistent poses runs (the bad-input tests fail for the reason they name)."""
    entries = _entries()
    path, _ = _setup(tmp_path, entries)
    code, err = _error(capsys, path, tmp_path)
    assert code == 0, err
    doc = yaml.safe_load((tmp_path / "out" / "calibration.yaml").read_text())
    assert doc["residuals"]["pose"]["metrology"]["observations"] == 12


def test_inspect_reads_a_measurement_file(tmp_path, capsys):
    path, _ = _setup(tmp_path, _entries())
    assert cli.main(["inspect", str(path), "--json"]) == 0
    out = capsys.readouterr().out
    doc = yaml.safe_load(out)
    bag = doc["bags"][0]
    assert bag["storage"] == "plain" and bag["topics"]["/m"]["count"] == 12, bag
