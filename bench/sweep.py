"""The same sweeps serially and on a Dask LocalCluster (fg_calib.sweep) on this machine: wall times, their
ratio, and whether the numbers are identical (issue 12, item 5: >= 1.7x on 2 cores).

* spread: ``fgcalib experiment spread`` (through fg_calib.experiment.run, end to end: reading the bags,
  the all-scenes solve and every scene alone by us and by the thesis's trf, writing) on a simulated
  scenario with --scenes scenes (the demo's robot and cameras); experiment.yaml compared byte for byte.
* fleet: ``fgcalib fleet`` (fg_calib.fleet.run_fleet) over --robots robots, each the same simulated robot
  on its own share of the scenes, with report.html as the command's default (--no-report: without);
  every robot's calibration.yaml compared (its numbers; timings and paths aside).

The simulation is not timed (--keep DIR keeps it for the next run). Prints the load average before and
after and the CPU seconds of each run (workers included): other processes on the machine slow both runs,
the parallel one more: with Linux's autogroup scheduling (/proc/sys/kernel/sched_autogroup_enabled)
each session gets an equal share of a busy machine, so the two workers share what the one serial
process would get, and pay their start-up (~2 s of imports each) at that share. The ratio is meant on
an otherwise quiet machine.

usage: python bench/sweep.py [--scenes 60] [--robots 6] [--scenes-per-robot K] [--workers 2]
                            [--only spread|fleet] [--no-report] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from fg_calib import experiment, fleet, sim, sweep

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "data" / "demo" / "scenario.yaml"


def simulated(folder: Path, scenes: int) -> Path:
    """The demo scenario with ``scenes`` scenes, simulated into ``folder`` (reused when there); its config."""
    cfg = folder / "data" / "config.yaml"
    if cfg.is_file():
        return cfg
    raw = yaml.safe_load(SCENARIO.read_text())
    raw["robot"]["urdf"] = str((SCENARIO.parent / raw["robot"]["urdf"]).resolve())
    raw["scenes"]["sample"]["count"] = scenes
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "scenario.yaml").write_text(yaml.safe_dump(raw, sort_keys=False))
    sim.simulate(folder / "scenario.yaml", folder / "data")
    return cfg


def robot_configs(cfg: Path, robots: int, folder: Path, each: int | None = None) -> list[Path]:
    """``robots`` configs of the simulated robot, each on ``each`` consecutive bags (default: its own share;
    more than that: the windows overlap, wrapping around)."""
    data = yaml.safe_load(cfg.read_text())
    bags = sorted((cfg.parent / data["bags"][0]["path"]).parent.glob("*.bag"))
    each = each or len(bags) // robots
    out = []
    for i in range(robots):
        mine = [bags[(i * len(bags) // robots + j) % len(bags)] for j in range(each)]
        one = dict(data, robot={**data["robot"], "urdf": str((cfg.parent / data["robot"]["urdf"]).resolve())},
                   bags=[{**data["bags"][0], "path": str(b)} for b in mine], output={"dir": str(folder / "unused")})
        path = folder / f"robot{i}.yaml"
        path.write_text(yaml.safe_dump(one, sort_keys=False))
        out.append(path)
    return out


def numbers(doc: Any) -> Any:
    """calibration.yaml without what differs between two identical runs (timings, paths, hashes)."""
    if isinstance(doc, dict):
        return {k: numbers(v) for k, v in doc.items() if k not in ("timings_s", "time_s", "inputs")}
    if isinstance(doc, list):
        return [numbers(v) for v in doc]
    return doc


def timed_spread(cfg: Path, out: Path, engine: sweep.Engine) -> tuple[float, float, float]:
    """(end-to-end s, s inside the map of solves, CPU s)."""
    marks: dict[str, float] = {}

    def progress(done: int, total: int) -> None:
        if done == 0:
            marks["first"] = time.perf_counter()
        if done == total:
            marks["last"] = time.perf_counter()

    start, c0 = time.perf_counter(), cpu()
    experiment.run("spread", cfg, out, experiment.Options(engine=engine), progress=progress)
    return time.perf_counter() - start, marks["last"] - marks["first"], cpu() - c0


def cpu() -> float:
    """CPU seconds of this process and its finished children (the LocalCluster's workers, once closed)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=60)
    ap.add_argument("--robots", type=int, default=6)
    ap.add_argument("--scenes-per-robot", type=int, help="fleet: default scenes / robots (larger: overlapping)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", choices=["spread", "fleet"])
    ap.add_argument("--no-report", dest="report", action="store_false", help="fleet: without report.html")
    ap.add_argument("--keep", type=Path, help="simulate into this folder (reused by the next run)")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="fgcalib-sweep-"))
    data = args.keep or work / "sim"
    try:
        cfg = simulated(data, args.scenes)
        print(f"{args.scenes} simulated scenes in {data}; {sweep.cores()} cores; load average {load()}")
        serial, parallel = sweep.Engine(1), sweep.Engine(args.workers)
        if args.only in (None, "spread"):
            t1, m1, c1 = timed_spread(cfg, work / "spread-serial", serial)
            t2, m2, c2 = timed_spread(cfg, work / "spread-dask", parallel)
            same = (work / "spread-serial" / "experiment.yaml").read_bytes() == \
                (work / "spread-dask" / "experiment.yaml").read_bytes()
            print(f"experiment spread ({args.scenes} scenes, {args.scenes + 1} solves + as many trf):")
            print(f"  serial {t1:.2f} s (solves {m1:.2f} s); {parallel.describe()} {t2:.2f} s (solves {m2:.2f} s, "
                  "cluster start-up included)")
            print(f"  speed-up {t1 / t2:.2f}x end to end, {m1 / m2:.2f}x the solves; experiment.yaml "
                  f"{'identical' if same else 'DIFFERENT'}; CPU s serial {c1:.1f}, dask {c2:.1f} (workers "
                  f"included); load average {load()}")
        if args.only in (None, "fleet"):
            configs = robot_configs(cfg, args.robots, work, args.scenes_per_robot)
            each = args.scenes_per_robot or args.scenes // args.robots
            t0, c0 = time.perf_counter(), cpu()
            fleet.run_fleet(configs, work / "fleet-serial", serial, report=args.report)
            t1, c1 = time.perf_counter() - t0, cpu() - c0
            t0, c0 = time.perf_counter(), cpu()
            fleet.run_fleet(configs, work / "fleet-dask", parallel, report=args.report)
            t2, c2 = time.perf_counter() - t0, cpu() - c0
            same = all(numbers(yaml.safe_load((work / "fleet-serial" / p.stem / "calibration.yaml").read_text()))
                       == numbers(yaml.safe_load((work / "fleet-dask" / p.stem / "calibration.yaml").read_text()))
                       for p in configs)
            print(f"fleet ({args.robots} robots of {each} scenes each, run + self-check"
                  f"{' + report' if args.report else ', no report'}):")
            print(f"  serial {t1:.2f} s; {parallel.describe(args.robots)} {t2:.2f} s; speed-up {t1 / t2:.2f}x; "
                  f"calibration.yaml numbers {'identical' if same else 'DIFFERENT'}; CPU s serial {c1:.1f}, dask "
                  f"{c2:.1f}; load average {load()}")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
