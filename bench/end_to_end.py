"""`fgcalib run` on the demo end to end, this tree against a baseline git ref, in the same run.

    python bench/end_to_end.py [--ref bf3e79c] [--repeat 5] [--config configs/demo.yaml]

The baseline is checked out with `git worktree add --detach` into a temporary folder (removed at the
end). Each tree runs as `python -m fg_calib.cli run CONFIG --out DIR --quiet` subprocesses with
PYTHONPATH set to that tree and the venv's editable install of fg_calib masked (ISOLATE: the package and
all its modules come from that tree, or the run stops), alternating between the trees so that a load
spike from elsewhere hits both; min of --repeat, wall clock and CPU (user + system). Printed: the seconds
of each (with the report and the default self-check, and with --no-report --no-check), the ratios; then a
per-stage breakdown (min of --repeat fresh processes per tree: imports, robot, read, associate, build,
solve, covariance, self-check, writing the folder, report.html alone); `fgcalib --help`. Nothing is
asserted: this prints figures for the closing note.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# The venv's editable install of fg_calib puts a finder on sys.meta_path that serves any fg_calib module
# missing from the tree on PYTHONPATH from the installed tree instead (a baseline then imports today's
# modules: fg_calib.report_png at bf3e79c). Every subprocess runs this first: it drops that finder, then
# imports fg_calib and exits if the package does not come from the tree under test (PYTHONPATH).
ISOLATE = (
    "import os, sys\n"
    "sys.meta_path[:] = [f for f in sys.meta_path if not getattr(f, '__module__', '').startswith('__editable__')]\n"
    "import fg_calib\n"
    "tree = os.path.realpath(os.environ['PYTHONPATH'])\n"
    "if not os.path.realpath(fg_calib.__file__).startswith(tree + os.sep):\n"
    "    sys.exit(f'fg_calib came from {fg_calib.__file__}, not from the tree under test {tree}')\n")
# `python -m fg_calib.cli`, isolated
CLI = ISOLATE + "import runpy\nrunpy.run_module('fg_calib.cli', run_name='__main__', alter_sys=True)\n"
STAGES = ("imports", "robot", "read", "associate", "build", "solve", "covariance", "self_check", "write",
          "report")


def _child(config: str) -> None:
    """In a fresh process (PYTHONPATH = the tree under test): each stage of `run` timed (wall clock, and
    process CPU for the coarse stages), one JSON line."""
    wall, cpu = [time.perf_counter()], [time.process_time()]

    def mark() -> None:
        wall.append(time.perf_counter())
        cpu.append(time.process_time())

    from fg_calib import calibration_file, pipeline, report, result_folder, selfcheck
    from fg_calib import config as config_mod

    mark()
    cfg = config_mod.load(Path(config))
    prep = pipeline.prepare(cfg)
    mark()
    run = pipeline.calibrate(prep)
    mark()
    run.self_check = selfcheck.check(run)
    mark()
    work = Path(tempfile.mkdtemp(prefix="fgcalib-e2e-"))
    result_folder.write_result(run, work / "out", report=False)
    mark()
    doc = calibration_file.document(run)
    (work / "report").mkdir()
    mark()
    report.write_report(run, doc, work / "report")  # at bf3e79c with its PNGs, here report.html + SVGs
    mark()
    try:  # this tree: the PNGs drawn by pngplot (a tree without it drew them in write_report)
        from fg_calib import pngplot, report_png
    except ImportError:
        pngplot = None
    if pngplot is not None:
        pngplot.Renderer(processes=0).finish(report_png.late(run, doc))  # in-process, matplotlib's import included
    mark()
    overlap = overlap_cpu = 0.0
    if pngplot is not None:  # as `fgcalib run` does it: the worker drawing while the self-check runs
        t, c, kids = time.perf_counter(), time.process_time(), _children_cpu()
        with pngplot.Renderer(processes=1) as pngs:
            pngs.start(report_png.early(run))
            selfcheck.check(run)
            pngs.finish(report_png.late(run, doc, pngs.done))
        overlap, overlap_cpu = time.perf_counter() - t, time.process_time() - c + _children_cpu() - kids
    shutil.rmtree(work)
    stages = {k: run.timings.get(k, 0.0) for k in ("robot", "read", "associate", "build", "solve", "covariance")}
    rest = (wall[3] - wall[1]) - sum(stages.values())  # config loading, scene assembly, second look
    step = {k: (wall[i + 1] - wall[i], cpu[i + 1] - cpu[i]) for i, k in
            enumerate(("imports", "prepare", "calibrate", "self_check", "write", "document", "report", "pngs"))}
    print(json.dumps({"imports": step["imports"][0], **stages, "other": rest, "self_check": step["self_check"][0],
                      "write": step["write"][0], "report": step["report"][0], "pngs": step["pngs"][0],
                      "total": wall[-1] - wall[0], "check+pngs": step["self_check"][0] + step["pngs"][0],
                      "overlapped": overlap,
                      "cpu": {**{k: c for k, (_, c) in step.items() if k != "document"},
                              "total": cpu[-1] - cpu[0] - step["document"][1], "overlapped": overlap_cpu}}))


PYCACHE: Path | None = None  # where compiled bytecode goes (None: as the environment says)


def _env(tree: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(tree)
    env.pop("FG_CALIB_ARTIFACTS", None)
    if PYCACHE is not None:  # as an installed package runs: its modules compiled once, not every run
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = str(PYCACHE / tree.name)
    return env


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _cli(tree: Path, config: Path, out: Path, *flags: str) -> tuple[float, float]:
    """Wall-clock and CPU seconds (user + system) of one `fgcalib run`."""
    if out.exists():
        shutil.rmtree(out)
    t, cpu = time.perf_counter(), _children_cpu()
    subprocess.run([sys.executable, "-c", CLI, "run", str(config), "--out", str(out), "--quiet", *flags],
                   env=_env(tree), cwd=tree, check=True, capture_output=True)
    return time.perf_counter() - t, _children_cpu() - cpu


def _help(tree: Path) -> float:
    t = time.perf_counter()
    subprocess.run([sys.executable, "-c", CLI, "--help"], env=_env(tree), cwd=tree, check=True,
                   capture_output=True)
    return time.perf_counter() - t


def _stages(tree: Path, config: Path) -> dict[str, float]:
    res = subprocess.run([sys.executable, __file__, "--child", str(config)], env=_env(tree), cwd=tree, check=True,
                         capture_output=True, text=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    if len(sys.argv) == 3 and sys.argv[1] == "--child":
        exec(ISOLATE, {})  # before _child imports anything of fg_calib
        _child(sys.argv[2])
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", default="bf3e79c", help="the baseline git ref (default: bf3e79c, session 4's HEAD)")
    ap.add_argument("--repeat", type=int, default=5, help="runs per tree and variant; the minimum is reported")
    ap.add_argument("--config", type=Path, default=Path("configs/demo.yaml"), help="relative to each tree")
    ap.add_argument("--no-bytecode-cache", action="store_true",
                    help="keep PYTHONDONTWRITEBYTECODE as set (every run compiles fg_calib's modules again, "
                         "~0.06 s CPU); default: bytecode cached in a temporary folder, as an installed package")
    args = ap.parse_args()
    global PYCACHE
    if not args.no_bytecode_cache:
        PYCACHE = Path(tempfile.mkdtemp(prefix="fgcalib-pycache-"))
    base = Path(tempfile.mkdtemp(prefix="fgcalib-baseline-")) / "tree"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "--quiet", str(base), args.ref], check=True)
    outs = Path(tempfile.mkdtemp(prefix="fgcalib-e2e-out-"))
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                          check=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                           capture_output=True, text=True, check=True).stdout.strip()
    trees = {f"baseline {args.ref}": base, f"this tree {head}{' (modified)' if dirty else ''}": ROOT}
    try:
        print(f"fg_calib end to end on {args.config}, {os.cpu_count()} cores, python {sys.version.split()[0]}, "
              f"min of {args.repeat}, bytecode {'not cached' if PYCACHE is None else 'cached'}")
        variants = {"run (report + self-check)": (), "run --no-report --no-check": ("--no-report", "--no-check")}
        best: dict[tuple[str, str], float] = {}
        best_cpu: dict[tuple[str, str], float] = {}
        helps: dict[str, float] = {}
        stages: dict[str, dict[str, float]] = {}
        cpus: dict[str, dict[str, float]] = {}
        for tree in trees.values():  # warm-up: bytecode compiled, files in the page cache
            _cli(tree, tree / args.config, outs / "out")
        for _ in range(args.repeat):  # alternate the trees: a load spike from elsewhere hits both
            for name, tree in trees.items():
                for variant, flags in variants.items():
                    t, cpu = _cli(tree, tree / args.config, outs / "out", *flags)
                    best[name, variant] = min(best.get((name, variant), t), t)
                    best_cpu[name, variant] = min(best_cpu.get((name, variant), cpu), cpu)
                helps[name] = min(helps.get(name, 1e9), _help(tree))
                s = _stages(tree, tree / args.config)
                stages[name] = {k: min(v, stages.get(name, {}).get(k, v)) for k, v in s.items() if k != "cpu"}
                cpus[name] = {k: min(v, cpus.get(name, {}).get(k, v)) for k, v in s["cpu"].items()}
        names = list(trees)
        width = max(map(len, names)) + 2
        print(f"\n{'':{width}}" + "".join(f"{v:>30}" for v in variants) + f"{'fgcalib --help':>16}")
        for n in names:
            print(f"{n:{width}}" + "".join(f"{best[n, v]:>29.3f}s" for v in variants) + f"{helps[n]:>15.3f}s")
        print(f"{'ratio (baseline / this)':{width}}"
              + "".join(f"{best[names[0], v] / best[names[1], v]:>29.2f}x" for v in variants)
              + f"{helps[names[0]] / helps[names[1]]:>15.2f}x")
        print("CPU seconds (user + system; what a busy machine does not inflate as much as wall time):")
        for n in names:
            print(f"{n:{width}}" + "".join(f"{best_cpu[n, v]:>29.3f}s" for v in variants))
        print(f"{'ratio (baseline / this)':{width}}"
              + "".join(f"{best_cpu[names[0], v] / best_cpu[names[1], v]:>29.2f}x" for v in variants))
        load = os.getloadavg()[0]
        if load > 1.5:
            print(f"(load average {load:.1f} on {os.cpu_count()} cores while measuring: wall times are inflated)")
        keys = ["imports", "robot", "read", "associate", "build", "solve", "covariance", "other", "self_check",
                "write", "report", "pngs", "total", "check+pngs", "overlapped"]
        print("\nper stage, s (min over fresh processes; `write` = the result folder without the report, "
              "`report` = report.html and its figures alone (the baseline's with its PNGs), `pngs` = this tree's "
              "PNGs in-process; `check+pngs` = self_check + pngs one after the other, `overlapped` = the same as "
              "`fgcalib run` does it, the PNGs in the worker process during the self-check)")
        print(f"{'':{width}}" + "".join(f"{k:>11}" for k in keys))
        for n in names:
            print(f"{n:{width}}" + "".join(f"{stages[n].get(k, 0.0):>11.3f}" for k in keys))
        keys = list(next(iter(cpus.values())))
        print("\nCPU per stage, s (`prepare` = config, robot, read, associate; `calibrate` = build, solve, second "
              "look, covariance)")
        print(f"{'':{width}}" + "".join(f"{k:>11}" for k in keys))
        for n in names:
            print(f"{n:{width}}" + "".join(f"{cpus[n].get(k, 0.0):>11.3f}" for k in keys))
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)], check=False)
        shutil.rmtree(base.parent, ignore_errors=True)
        shutil.rmtree(outs, ignore_errors=True)
        if PYCACHE is not None:
            shutil.rmtree(PYCACHE, ignore_errors=True)


if __name__ == "__main__":
    main()
