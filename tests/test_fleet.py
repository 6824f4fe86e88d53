"""``fgcalib fleet`` through the CLI: two robots (the demo robot on parts of its data) on a LocalCluster give
what ``fgcalib run`` gives each;
bad input in any config is one error line before any work; a robot whose data fails is marked failed
(exit 2) and the others are kept; Ctrl-C stops the cluster and leaves no folder."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from fg_calib import fleet, manifest
from fg_calib.cli import main
from fg_calib.errors import FleetError

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "configs" / "demo.yaml"


def robot_config(path: Path, scenes: str = "[0-6]", **changes) -> Path:
    """The demo robot on some of its bags (paths absolute), as a config at ``path``."""
    data = yaml.safe_load(DEMO.read_text())
    data["robot"]["urdf"] = str((DEMO.parent / data["robot"]["urdf"]).resolve())
    data["bags"] = [{"path": str(ROOT / f"data/demo/sim/scenes/scene_00{scenes}.bag"), "scene_gap": 1.0}]
    data["output"] = {"dir": str(path.parent / "unused")}
    data.update(changes)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data))
    return path


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: "), err
    return err


def test_a_fleet_of_two_on_a_local_cluster_equals_fgcalib_run(tmp_path, capsys):
    # two robots whose configs have the same file name: named after their folders
    first = robot_config(tmp_path / "a" / "robot.yaml", "[0-4]")
    small = robot_config(tmp_path / "b" / "robot.yaml", "[4-9]")
    out = tmp_path / "fleet"
    assert main(["fleet", str(first), str(small), "--out", str(out), "--workers", "2", "--no-report"]) == 0
    table = capsys.readouterr().err
    assert "a Dask LocalCluster of 2 worker processes" in table and f"wrote {out}" in table
    doc = yaml.safe_load((out / "fleet.yaml").read_text())
    assert [r["name"] for r in doc["robots"]] == ["a-robot", "b-robot"] and doc["failed"] == 0
    for r in doc["robots"]:
        assert r["status"] == "ok" and r["iterations"] > 0 and 0 < r["held_out_median"] < 0.01, r
        assert r["verdict"] and isinstance(r["verdict_ok"], bool)
    assert manifest.read(out).kind == "fleet" and manifest.read(out / "a-robot").kind == "run"
    # the robot calibrated in a worker process is the one `fgcalib run` calibrates here, to the last bit
    assert main(["run", str(small), "--out", str(tmp_path / "alone"), "--no-report", "--quiet"]) == 0
    mine, alone = (yaml.safe_load((d / "calibration.yaml").read_text()) for d in (out / "b-robot", tmp_path / "alone"))
    for key in ("parameters", "cross_camera", "self_check", "residuals"):
        assert mine[key] == alone[key], key
    # run again: the earlier fleet folder is replaced as a whole
    assert main(["fleet", str(small), "--out", str(out), "--no-report", "--no-check", "--quiet"]) == 0
    assert sorted(p.name for p in out.iterdir()) == [manifest.NAME, "fleet.yaml", "robot"]


def test_a_robot_whose_data_fails_is_marked_and_the_others_are_kept(tmp_path, capsys):
    good = robot_config(tmp_path / "good.yaml", "[0-2]")
    cams = yaml.safe_load(DEMO.read_text())["cameras"]
    deaf = robot_config(tmp_path / "deaf.yaml", "[0-2]", cameras=[{**cams[0], "topic": "/nobody"}, cams[1]])
    out = tmp_path / "fleet"
    assert main(["fleet", str(good), str(deaf), "--out", str(out), "--workers", "1", "--no-report", "--no-check",
                 "--quiet"]) == 2
    err = one_error_line(capsys)
    assert err.startswith("error: 1 of 2 robots failed: deaf: ") and "/nobody" in err
    doc = yaml.safe_load((out / "fleet.yaml").read_text())
    assert [r["status"] for r in doc["robots"]] == ["ok", "failed"]
    assert (out / "good" / "calibration.yaml").is_file() and not (out / "deaf").exists()


def test_bad_input_in_any_config_is_one_line_and_nothing_is_written(tmp_path, capsys):
    good = robot_config(tmp_path / "good.yaml", "[0-2]")
    broken = robot_config(tmp_path / "broken.yaml", "[0-2]", solver={"method": "newton"})
    out = tmp_path / "fleet"
    cases = [([str(good), str(broken)], "broken.yaml"),
             ([str(good), str(good)], "given twice"),
             ([str(good), str(tmp_path / "missing.yaml")], "missing.yaml"),
             ([str(good), "--workers", "x"], "--workers"),
             ([str(good), str(robot_config(tmp_path / "odd.yaml", "[0-2]",
                                           parameters=[{"joint": "no_such_joint", "offset": "origin"}]))],
              "no_such_joint")]
    for args, says in cases:
        assert main(["fleet", *args, "--out", str(out), "--quiet"]) == 2, args
        assert says in one_error_line(capsys), args
        assert not out.exists() and not list(tmp_path.glob(".fleet.*")), args
    # the output folder must not hold an input
    assert main(["fleet", str(good), "--out", str(tmp_path), "--quiet"]) == 2
    assert "contains the input" in one_error_line(capsys)


def test_names_from_stems_with_the_folder_in_front_when_stems_are_equal(tmp_path):
    a, b, c = tmp_path / "a" / "config.yaml", tmp_path / "b" / "config.yaml", tmp_path / "demo.yaml"
    assert fleet.names([a, b, c]) == ["a-config", "b-config", "demo"]
    with pytest.raises(FleetError, match="rename one"):
        fleet.names([a, tmp_path / "x" / "a" / "config.yaml"])


def _alive(pgid: int) -> list[int]:
    """Processes of the group that are still running (zombies excluded)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            out.append(int(stat.parent.name))
    return out


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the process table from /proc")
def test_ctrl_c_stops_the_cluster_and_leaves_no_folder(tmp_path):
    cfgs = [str(robot_config(tmp_path / f"r{i}.yaml", "[0-6]")) for i in range(2)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    # its own process group, as a terminal's foreground job: Ctrl-C reaches the workers too
    proc = subprocess.Popen([sys.executable, "-m", "fg_calib.cli", "fleet", *cfgs, "--out", str(tmp_path / "out"),
                             "--workers", "2", "--quiet"], cwd=tmp_path, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.monotonic() + 60
    while len(_alive(proc.pid)) < 3:  # the command and its two workers (the cluster is up)
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    time.sleep(1.0)  # the workers are calibrating
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.strip() == "error: interrupted (SIGINT)", err
    assert not (tmp_path / "out").exists() and not list(tmp_path.glob(".out.*"))
    deadline = time.monotonic() + 10
    while _alive(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(proc.pid)
