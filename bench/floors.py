"""What the pinned dependencies and GTSAM's own work cost before any fg_calib code runs: the floors
under issue 12's two 3x targets, measured in one run next to the figures they are compared with.

    python bench/floors.py [--ref bf3e79c] [--repeat 5] [--scenes 50]

End to end (the demo, `fgcalib run`):
* fresh-process wall times of the imports a run cannot avoid: the interpreter, numpy + gtsam, yourdfpy
  (the URDF loader the project pinned; it imports trimesh and through it scipy and networkx), rosbags,
  and matplotlib (the pinned PNG figures); the CPU of drawing the six PNGs once imported;
* `fgcalib run` of this tree and of ``--ref`` (git worktree), alternating, min of ``--repeat``;
* the lower bound of a run on two cores if every line of fg_calib cost nothing: the main process's
  unavoidable imports, or the PNG worker's matplotlib import + drawing, whichever is longer;
  printed against a third of the baseline (the 3x target).
Solve + covariance (the demo, and bench/solve.py's scaled scenario of ``--scenes`` scenes):
* GTSAM's own work per Levenberg-Marquardt iteration as fg_calib.solve steps it (building the damped
  system from a linearisation, eliminating it, retracting, measuring the step), with the linearisation
  itself excluded (Python factors), times the iterations the solve takes, plus the marginal information
  of the parameters; against the thesis's trf / 3.
Nothing is asserted: it prints figures (docs/conventions.md, "Benchmarks").
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
IMPORTS = {
    "python (no imports)": "pass",
    "numpy + gtsam": "import numpy, gtsam",
    "yourdfpy (trimesh, scipy, networkx)": "import yourdfpy",
    "rosbags readers": "import rosbags.rosbag1, rosbags.rosbag2, rosbags.typesys",
    "matplotlib (Agg, pyplot)": "import matplotlib; matplotlib.use('Agg'); import matplotlib.pyplot",
    "what a run imports in its main process": "import numpy, gtsam, yourdfpy, yaml, rosbags.rosbag1, "
                                              "rosbags.rosbag2, rosbags.typesys",
}


def _wall(args: list[str], env: dict[str, str] | None = None, cwd: Path | None = None) -> float:
    t = time.perf_counter()
    subprocess.run(args, check=True, capture_output=True, env=env, cwd=cwd)
    return time.perf_counter() - t


def _imports(repeat: int) -> dict[str, float]:
    return {name: min(_wall([sys.executable, "-c", code]) for _ in range(repeat)) for name, code in IMPORTS.items()}


def _pngs(repeat: int) -> float:
    """CPU seconds of drawing the demo's PNGs in-process, matplotlib already imported."""
    from fg_calib import calibration_file, pipeline, pngplot, report_png, selfcheck
    from fg_calib import config as config_mod

    run = pipeline.calibrate(pipeline.prepare(config_mod.load(ROOT / "configs" / "demo.yaml")))
    run.self_check = selfcheck.check(run)
    doc = calibration_file.document(run)
    data = report_png.late(run, doc)
    pngplot.draw(data)  # the import and matplotlib's caches warm
    best = 1e9
    for _ in range(repeat):
        c = time.process_time()
        pngplot.draw(data)
        best = min(best, time.process_time() - c)
    return best


def _runs(ref: str, repeat: int) -> dict[str, float]:
    base = Path(tempfile.mkdtemp(prefix="fgcalib-floor-")) / "tree"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "--quiet", str(base), ref], check=True)
    out = base.parent / "out"
    trees = {f"baseline {ref}": base, "this tree": ROOT}
    best: dict[str, float] = {}
    try:
        for _ in range(repeat + 1):  # the first round warms the bytecode and page caches; not counted
            for name, tree in trees.items():
                shutil.rmtree(out, ignore_errors=True)
                env = dict(os.environ, PYTHONPATH=str(tree))
                t = _wall([sys.executable, "-m", "fg_calib.cli", "run", "configs/demo.yaml", "--out", str(out),
                           "--quiet"], env=env, cwd=tree)
                if _ > 0:
                    best[name] = min(best.get(name, t), t)
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)], check=False)
        shutil.rmtree(base.parent, ignore_errors=True)
    return best


def _solve_floor(config: Path, repeat: int) -> dict[str, float]:
    import gtsam
    import numpy as np

    from fg_calib import baseline, pipeline
    from fg_calib import config as config_mod
    from fg_calib.graph import build_problem
    from fg_calib.solve import solve

    cfg = config_mod.load(config)
    prep = pipeline.prepare(cfg)
    problem = build_problem(cfg, prep.tree, prep.data, prep.assoc, prep.specs)
    res = solve(problem.graph, problem.initial, cfg.solver, None, problem.settled)
    values = res.values
    linear = problem.graph.linearize(values)
    ordering = problem.graph.orderingCOLAMD()
    zero = values.zeroVectors()
    dims = [(k, len(zero.at(k))) for k in sorted(values.keys())]

    def gtsam_iteration() -> None:  # solve.LevenbergMarquardt.iterate without the Python factors
        damped = gtsam.GaussianFactorGraph()
        damped.push_back(linear)
        prior = {d: (np.eye(d), np.zeros(d), gtsam.noiseModel.Isotropic.Sigma(d, 1.0)) for d in {d for _, d in dims}}
        for key, dim in dims:
            damped.add(gtsam.JacobianFactor(key, *prior[dim]))
        delta = damped.optimize(ordering)
        linear.error(zero), linear.error(delta)
        new = values.retract(delta)
        values.localCoordinates(new)

    def timed(fn, n: int = 20) -> float:
        best = 1e9
        for _ in range(repeat):
            t = time.perf_counter()
            for _ in range(n):
                fn()
            best = min(best, (time.perf_counter() - t) / n)
        return best

    per_iteration = timed(gtsam_iteration)
    keys = problem.parameter_keys
    kept = set(keys)
    others = gtsam.KeyVector(sorted(k for k in values.keys() if k not in kept))  # noqa: SIM118 (gtsam Values)
    ordered = gtsam.Ordering()
    for k in keys:
        ordered.push_back(k)

    def marginals() -> None:  # graph/marginals.marginal_information without the linearisation
        _, reduced = linear.eliminatePartialSequential(others)
        reduced.hessian(ordered)

    marginal = timed(marginals)

    # the cheapest Python factors that give the same linear system: one CustomFactor per data factor
    # with its keys, handing back the Jacobians and error stored from the real linearisation
    def replay(factor: gtsam.NonlinearFactor) -> gtsam.CustomFactor:
        jac = factor.linearize(values)
        a, b = jac.jacobian()
        cols = np.cumsum([0] + [dims_of[k] for k in factor.keys()])  # noqa: SIM118 (a gtsam factor)
        blocks = [np.ascontiguousarray(a[:, cols[i]:cols[i + 1]]) for i in range(len(cols) - 1)]

        def error(this: gtsam.CustomFactor, v: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray:
            if H is not None:
                for i, block in enumerate(blocks):
                    H[i] = block
            return -b

        return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(len(b)), factor.keys(), error)

    dims_of = dict(dims)
    replayed = gtsam.NonlinearFactorGraph()
    for i in range(problem.data_graph.size()):
        replayed.add(replay(problem.data_graph.at(i)))
    callbacks = timed(lambda: (replayed.linearize(values), replayed.error(values)))
    trf = min(_time(lambda: baseline.calibrate(cfg, prep.tree, prep.data, prep.assoc, "trf")) for _ in range(repeat))
    return {"iterations": float(res.iterations), "gtsam per iteration": per_iteration,
            "gtsam marginals": marginal, "trf": trf,
            "callbacks": callbacks, "factors": float(problem.data_graph.size())}


def _time(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", default="bf3e79c", help="the baseline git ref of the 3x end-to-end target")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--scenes", type=int, default=50, help="the scaled scenario of bench/solve.py")
    args = ap.parse_args()
    print(f"floors on {os.cpu_count()} cores, python {sys.version.split()[0]}, min of {args.repeat}")
    imp = _imports(args.repeat)
    print("\nfresh-process wall time of an import (s):")
    for name, t in imp.items():
        print(f"  {name:42} {t:6.3f}")
    png = _pngs(args.repeat)
    print(f"  drawing the demo's PNGs, matplotlib imported (CPU) {png:6.3f}")
    runs = _runs(args.ref, args.repeat)
    print("\n`fgcalib run configs/demo.yaml` wall time (s), alternating:")
    for name, t in runs.items():
        print(f"  {name:42} {t:6.3f}")
    base = runs[f"baseline {args.ref}"]
    main_path = imp["what a run imports in its main process"]
    worker = imp["matplotlib (Agg, pyplot)"] + png
    floor = max(main_path, worker)
    print(f"  ratio baseline / this tree                 {base / runs['this tree']:6.2f}x")
    print(f"\nend-to-end floor with fg_calib's own work at zero, two cores: max(main imports {main_path:.3f}, "
          f"PNG worker {worker:.3f}) = {floor:.3f} s; the 3x target is {base / 3:.3f} s "
          f"({'below' if base / 3 < floor else 'above'} the floor; best possible ratio {base / floor:.2f}x)")
    _print_solve("the demo", _solve_floor(ROOT / "configs" / "demo.yaml", args.repeat))
    from fg_calib import sim

    sys.path.insert(0, str(ROOT / "bench"))
    from solve import scaled_scenario  # bench/solve.py's scaled demo scenario, the same data as its table

    with tempfile.TemporaryDirectory(prefix="fgcalib-floor-sim-") as tmp:
        config = sim.simulate(scaled_scenario(Path(tmp), args.scenes)).config
        _print_solve(f"{args.scenes} scenes", _solve_floor(config, args.repeat))


def _print_solve(name: str, s: dict[str, float]) -> None:
    gt = s["iterations"] * s["gtsam per iteration"] + s["gtsam marginals"]
    py = s["iterations"] * s["callbacks"]
    print(f"\nsolve + covariance on {name} ({s['iterations']:.0f} LM iterations):")
    print(f"  GTSAM's own work: {1e3 * s['gtsam per iteration']:.2f} ms per iteration (damped system, elimination, "
          f"retraction) x iterations + marginals {1e3 * s['gtsam marginals']:.2f} ms = {1e3 * gt:.1f} ms")
    print(f"  the {s['factors']:.0f} data factors as the cheapest Python factors (stored Jacobians, no work): "
          f"{1e3 * s['callbacks']:.2f} ms per linearisation + error x iterations = {1e3 * py:.1f} ms")
    print(f"  sum {1e3 * (gt + py):.1f} ms, before building the graph and the observability analysis; thesis trf "
          f"{1e3 * s['trf']:.1f} ms, the 3x target {1e3 * s['trf'] / 3:.1f} ms")

if __name__ == "__main__":
    main()
