"""Every landmark and observation kind through ``fgcalib inspect CONFIG`` and ``fgcalib recalibrate --free``
once, end to end through the CLI, for the kinds other tests do not take through both: a fixed board seen in
3-D points and in pixels, a marker target on the gripper seen in pixels, free objects seen in pixels, a
fixed board's 6-DOF pose from a plain file, and pixels from a plain file. inspect names the landmark kinds
and their observations; recalibrate holds every parameter but the freed joint's and re-solves."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml

from fg_calib import cli
from fg_calib.sim import simulate
from tests.test_pixel_targets import CUBE, monocular
from tests.test_sim_targets import STAND, WRIST, write

SCENES = {"sample": {"count": 4, "poses": 3, "groups": {"A": {"centre": "above", "spread": 0.35},
                                                          "B": {"centre": "left", "spread": 0.35}}},
          "duration": 0.6, "move_time": 0.4, "settle": 0.1, "min_visible": 0, "max_tries": 400}


def _sim(tmp_path: Path, rig: dict) -> Path:
    rig = copy.deepcopy(rig)
    rig["scenes"] = SCENES
    return simulate(write(tmp_path, rig), tmp_path / "sim").config


def _free_pixels(tmp_path: Path) -> Path:
    from tests.test_monocular import scenario
    return scenario(tmp_path, "mono", 11, 4) / "config.yaml"


def _plain_pose(tmp_path: Path) -> Path:
    from tests.test_pose_pipeline import board_config, board_samples
    (tmp_path / "samples.yaml").write_text(yaml.safe_dump(board_samples(12)), encoding="utf-8")
    cfg = board_config("samples.yaml", parameters=[{"joint": "arm_camera_joint", "offset": "origin"},
                                                   {"joint": "joint6", "offset": "angle"}])
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(cfg), encoding="utf-8")
    return path


def _plain_pixels(tmp_path: Path) -> Path:
    from tests.test_plain_pixels import config, samples
    (tmp_path / "samples.yaml").write_text(yaml.safe_dump({"samples": samples(20)}))
    return config(tmp_path, tmp_path / "samples.yaml")


CASES = {  # kind -> (config maker, the joint to free, landmark kind inspect counts, observation kind)
    "fixed board, 3-D points": (lambda t: _sim(t, WRIST), "arm_camera_joint", "fixed", "point"),
    "fixed board, pixels": (lambda t: _sim(t, monocular(WRIST)), "arm_camera_joint", "fixed", "pixel"),
    "gripper marker target, pixels": (lambda t: _sim(t, monocular(STAND, xyz=[0.0, 0.0, 0.0], points=CUBE)),
                                      "chest_camera_joint", "attached", "pixel"),
    "free objects, pixels": (_free_pixels, "arm_camera_joint", "free", "pixel"),
    "fixed board, pose (plain file)": (_plain_pose, "joint6", "fixed", "pose"),
    "fixed board, pixels (plain file)": (_plain_pixels, "joint3", "fixed", "pixel"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_inspect_and_recalibrate(case, tmp_path, capsys):
    make, joint, kind, observation = CASES[case]
    path = make(tmp_path)
    cfg = yaml.safe_load(path.read_text())
    assert {c.get("observation", "point") for c in cfg["cameras"]} == {observation}

    assert cli.main(["inspect", str(path), "--json"]) == 0
    doc = yaml.safe_load(capsys.readouterr().out)
    kinds = doc["data"].get("landmark_kinds") or {"free": {"landmarks": doc["data"]["landmarks"],
                                                           "observations": doc["data"]["observations"]}}
    assert kinds[kind]["landmarks"] >= 1 and kinds[kind]["observations"] > 0, kinds
    assert not doc["problems"], doc["problems"]

    first, again = tmp_path / "first", tmp_path / "again"
    assert cli.main(["run", str(path), "--out", str(first), "--no-check", "--no-report", "--quiet"]) == 0
    assert cli.main(["recalibrate", str(path), "--from", str(first), "--free", joint, "--out", str(again),
                     "--no-report", "--quiet"]) == 0
    before = yaml.safe_load((first / "calibration.yaml").read_text())
    after = yaml.safe_load((again / "calibration.yaml").read_text())
    assert after["mode"] == "hold" and after["solver"]["status"] == "converged"
    for name, p in after["parameters"].items():
        assert p["held"] is (name != joint), (name, p["held"])
        if p["held"]:
            assert p["estimate"] == before["parameters"][name]["estimate"], name
