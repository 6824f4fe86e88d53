"""What the progress display costs: ``fgcalib inspect`` and ``run`` in a terminal vs piped.

    python bench/progress.py [--scenes 200] [--data DIR] [--commands inspect,run] [--code ROOT]

The dataset (``fgcalib simulate`` of data/demo/scenario.yaml with ``scenes.sample.count`` scenes, one bag
per scene) is written once into ``--data`` (default /tmp/fg_calib-bench-progress/sim<N>) and reused.
Each command runs twice: piped (stdout and stderr to files) and in a terminal (a detached tmux session of
120 x 40 on its own socket). While the terminal run goes, the pane is captured every 0.5 s: the figures
are the number of distinct frames seen (the display updates) and the most progress lines on screen at
once (the display stays bounded). ``--code`` runs another checkout's fg_calib (e.g. an export of the
previous commit) on the same data, for before/after figures. Nothing is asserted: this prints figures.
"""

from __future__ import annotations

import argparse
import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
SOCKET = f"fg_calib-bench-progress-{os.getpid()}"  # our own tmux server: other sessions are not touched
WIDTH, HEIGHT = 120, 40
BAR = "━"  # rich's bar character: a line holding it is a progress line
BOX = set("┏┳┓┡╇┩┗┻┛")  # unless it is a table's border (the summaries' tables)


def dataset(data: Path, scenes: int, code: Path) -> Path:
    """The simulated dataset's config.yaml (simulated now unless ``data`` already holds one)."""
    config = data / "config.yaml"
    if config.exists():
        return config
    sc = yaml.safe_load((ROOT / "data" / "demo" / "scenario.yaml").read_text())
    sc["robot"]["urdf"] = str(ROOT / "data" / "demo" / "robot.urdf")
    sc["scenes"]["sample"]["count"] = scenes
    data.parent.mkdir(parents=True, exist_ok=True)
    scenario = data.parent / f"scenario{scenes}.yaml"
    scenario.write_text(yaml.safe_dump(sc))
    start = time.perf_counter()
    subprocess.run(fgcalib(code, "simulate", str(scenario), "--out", str(data), "--quiet"), check=True)
    print(f"simulated {scenes} scenes into {data} in {time.perf_counter() - start:.1f} s", flush=True)
    return config


def fgcalib(code: Path, *args: str) -> list[str]:
    # run from ``code`` (the commands' paths are absolute): ``python -m`` puts the working directory ahead
    # of PYTHONPATH, so from another checkout it would import that one's fg_calib
    return ["env", "-C", str(code), f"PYTHONPATH={code}", sys.executable, "-m", "fg_calib.cli", *args]


def command(name: str, config: Path, out: Path) -> list[str]:
    return ["inspect", str(config)] if name == "inspect" else ["run", str(config), "--out", str(out)]


def piped(cmd: list[str], log: Path) -> float:
    start = time.perf_counter()
    with open(log.with_suffix(".out"), "wb") as out, open(log.with_suffix(".err"), "wb") as err:
        subprocess.run(cmd, stdout=out, stderr=err, check=False)
    return time.perf_counter() - start


def tmux(*args: str) -> str:
    return subprocess.run(["tmux", "-L", SOCKET, *args], capture_output=True, text=True, check=False).stdout


def in_terminal(cmd: list[str], log: Path) -> tuple[float, int, int]:
    """(seconds, distinct frames, most progress lines at once) of ``cmd`` in a 120 x 40 tmux pane."""
    stamp = log.with_suffix(".time")
    stamp.unlink(missing_ok=True)
    # the child times itself: tmux's start-up and our polling are not the command's
    timed = [sys.executable, __file__, "--child", str(stamp), "--", *cmd]
    tmux("new-session", "-d", "-s", "bench", "-x", str(WIDTH), "-y", str(HEIGHT),
         f"{shlex.join(timed)}; tmux -L {SOCKET} wait-for -S done; sleep 30")
    frames: set[str] = set()
    most = 0
    while not stamp.exists():
        pane = tmux("capture-pane", "-p", "-t", "bench")
        frames.add(pane)
        most = max(most, sum(BAR in line and not BOX & set(line) for line in pane.splitlines()))
        time.sleep(0.5)
    log.with_suffix(".pane").write_text(tmux("capture-pane", "-p", "-S", "-", "-t", "bench"))
    tmux("kill-server")
    return float(stamp.read_text()), len(frames), most


def child(stamp: Path, cmd: list[str]) -> int:
    start = time.perf_counter()
    rc = subprocess.run(cmd, check=False).returncode
    stamp.write_text(f"{time.perf_counter() - start}\n")
    return rc


def main() -> None:
    if len(sys.argv) > 2 and sys.argv[1] == "--child":
        sys.exit(child(Path(sys.argv[2]), sys.argv[4:]))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=200)
    ap.add_argument("--data", type=Path, help="dataset folder (default /tmp/fg_calib-bench-progress/sim<N>)")
    ap.add_argument("--commands", default="inspect,run")
    ap.add_argument("--code", type=Path, default=ROOT, help="the checkout whose fg_calib runs (default: this one)")
    args = ap.parse_args()
    if shutil.which("tmux") is None:
        sys.exit("tmux is not installed: the terminal runs need it")
    data = args.data or Path("/tmp/fg_calib-bench-progress") / f"sim{args.scenes}"
    config = dataset(data, args.scenes, args.code.resolve())
    logs = data.parent / "logs"
    logs.mkdir(exist_ok=True)
    print(f"code {args.code}; {config}")
    print(f"{'command':8} {'piped s':>8} {'terminal s':>10} {'ratio':>6} {'frames':>7} {'max bar lines':>14}")
    for name in args.commands.split(","):
        cmd = fgcalib(args.code.resolve(), *command(name, config, data.parent / f"out-{name}"))
        t_pipe = piped(cmd, logs / f"{name}-piped")
        cmd = fgcalib(args.code.resolve(), *command(name, config, data.parent / f"out-{name}-tty"))
        t_tty, frames, most = in_terminal(cmd, logs / f"{name}-tty")
        print(f"{name:8} {t_pipe:8.1f} {t_tty:10.1f} {t_tty / t_pipe:6.2f} {frames:7d} {most:14d}", flush=True)
    print(f"logs (piped stderr, the terminal's scrollback): {logs}")


if __name__ == "__main__":
    main()
