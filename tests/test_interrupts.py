"""Ctrl-C / SIGTERM at several moments of a real `fgcalib run` (and `simulate`) process: exit 130, one
`error: interrupted` line, no staging folder left, the output folder absent or complete (issue 11,
"Interrupts"); SIGKILL leaves a staging folder that the next run removes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from fg_calib import export, manifest

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "configs" / "demo.yaml"


def config(tmp_path: Path) -> Path:
    data = yaml.safe_load(DEMO.read_text())
    data["robot"]["urdf"] = str((DEMO.parent / data["robot"]["urdf"]).resolve())
    data["bags"] = [{"path": str((ROOT / "data/demo/sim/scenes/scene_00[0-2].bag").resolve())}]
    data["output"] = {"dir": str(tmp_path / "out")}
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def start(tmp_path: Path, *args: str) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "fg_calib.cli", *args], cwd=tmp_path, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def staging(tmp_path: Path, name: str) -> list[Path]:
    return [p for p in tmp_path.iterdir() if p.name.startswith(f".{name}.tmp-") or p.name.startswith(f".{name}.old-")]


def wait_for_staging(proc: subprocess.Popen[str], tmp_path: Path, name: str) -> None:
    """Until the process has started writing its output (its staging folder exists)."""
    deadline = time.monotonic() + 60
    while not staging(tmp_path, name):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.005)


def assert_interrupted(proc: subprocess.Popen[str], tmp_path: Path, name: str) -> None:
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: interrupted"), err
    assert not staging(tmp_path, name)
    out = tmp_path / name
    if out.exists():  # complete: every file of the manifest is there
        m = manifest.read(out)
        assert m is not None and all((out / f).is_file() for f in m.files)


def run_until(tmp_path, delay: float | str) -> subprocess.Popen:
    """`fgcalib run` started and left running for ``delay`` s, or until it writes ("write")."""
    proc = start(tmp_path, "run", str(config(tmp_path)), "--quiet")
    if delay == "write":
        wait_for_staging(proc, tmp_path, "out")
    else:
        time.sleep(float(delay))
    return proc


# from 0.2 s: a signal in the interpreter's own start-up (site, before any fg_calib code) is Python's
@pytest.mark.parametrize("delay", [0.2, 0.5, 1.0, "write"])
def test_ctrl_c_during_run(tmp_path, delay):
    proc = run_until(tmp_path, delay)
    proc.send_signal(signal.SIGINT)
    assert_interrupted(proc, tmp_path, "out")
    if delay != "write":
        assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("delay", [0.5, "write"])
def test_ctrl_c_twice_20_ms_apart(tmp_path, delay):
    proc = run_until(tmp_path, delay)
    proc.send_signal(signal.SIGINT)
    time.sleep(0.02)
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    assert_interrupted(proc, tmp_path, "out")


def test_sigterm_during_run(tmp_path):
    proc = start(tmp_path, "run", str(config(tmp_path)), "--quiet")
    wait_for_staging(proc, tmp_path, "out")
    proc.send_signal(signal.SIGTERM)
    assert_interrupted(proc, tmp_path, "out")


def test_sigterm_during_simulate(tmp_path):
    proc = start(tmp_path, "simulate", str(ROOT / "data/demo/scenario.yaml"), "--out", str(tmp_path / "sim"),
                 "--quiet")
    wait_for_staging(proc, tmp_path, "sim")
    proc.send_signal(signal.SIGTERM)
    assert_interrupted(proc, tmp_path, "sim")
    assert not (tmp_path / "sim").exists()


def test_sigkill_leaves_a_staging_folder_the_next_run_removes(tmp_path):
    proc = start(tmp_path, "run", str(config(tmp_path)), "--quiet")
    wait_for_staging(proc, tmp_path, "out")
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    left = staging(tmp_path, "out")
    assert left and all(p.name.startswith(f".out.tmp-{proc.pid}-") for p in left)
    # the next run comes later: a kill between mkdtemp and the staging mark leaves an empty unmarked
    # folder, removed once it is older than export.UNMARKED_GRACE
    old = time.time() - 2 * export.UNMARKED_GRACE
    for p in left:
        os.utime(p, (old, old))
    assert sorted(export.clean_stale(tmp_path / "out")) == sorted(left)
    assert not staging(tmp_path, "out")


def children(pid: int) -> dict[int, str]:
    """The processes whose parent is ``pid``: pid -> command line."""
    out = {}
    for p in Path("/proc").iterdir():
        try:
            status = (p / "status").read_text() if p.name.isdigit() else ""
            if f"\nPPid:\t{pid}\n" in status:
                out[int(p.name)] = (p / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:  # gone meanwhile
            continue
    return out


@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="needs /proc")
@pytest.mark.parametrize("how", ["SIGINT to the process group", "SIGTERM"])
def test_interrupt_while_the_png_worker_draws(tmp_path, how):
    """Ctrl-C in a terminal reaches the PNG worker too (the whole process group): it ignores it and the
    run ends it; SIGTERM reaches the run only, which ends it. One error line either way."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "fg_calib.cli", "run", str(config(tmp_path)), "--quiet"],
                            cwd=tmp_path, env=env, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    deadline = time.monotonic() + 90
    while not (worker := [k for k, cmd in children(proc.pid).items() if "spawn_main" in cmd]):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.005)
    if how == "SIGTERM":
        proc.send_signal(signal.SIGTERM)
    else:
        os.killpg(proc.pid, signal.SIGINT)
    assert_interrupted(proc, tmp_path, "out")
    assert not (tmp_path / "out").exists()
    status = Path(f"/proc/{worker[0]}/status")
    assert not status.exists() or "\nState:\tZ" in status.read_text(), status.read_text()  # gone, or a zombie
