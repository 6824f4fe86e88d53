"""Solve + covariance of ours against the thesis's scipy ``trf``, on the demo and on a scaled simulation.

    python bench/solve.py [--scenes 50] [--repeat 5] [--keep DIR]

Per dataset, in one process and on the same prepared data: the minimum over ``--repeat`` runs of
* ours: build the graph, solve (LM, the config's solver settings), posterior covariance
  (analysis.posterior), and the observability analysis (the covariance stage of ``fgcalib run``),
  with the solver's hooks as ``fgcalib run`` passes them (``Problem.prepare``, the segment factors' shared
  evaluation, where the checkout has it); and the same with ``solver.robust_curvature: true`` (where the
  checkout has it);
* thesis: ``baseline.calibrate(..., "trf")`` (scipy least_squares; it has no covariance);
and their ratio (thesis / ours: above 1 means ours is faster). Held-out accuracy of both: the scenes
dealt round-robin into 5 folds, each fold fitted on the other scenes and predicted (median cross-camera
distance of the held-out objects, mm; the in-product metric, association.cross_camera_distances).
The scaled scenario is the demo's scenario with ``--scenes`` sampled scenes (as bench/run_stages.py).
Only public names that existed before the segment factors are used, so the same script measures an
older checkout too (PYTHONPATH). Nothing is asserted: it prints figures.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
FOLDS = 5


def scaled_scenario(dst: Path, scenes: int) -> Path:
    sc = yaml.safe_load((ROOT / "data" / "demo" / "scenario.yaml").read_text())
    sc["robot"]["urdf"] = str(ROOT / "data" / "demo" / "robot.urdf")
    sc["scenes"]["sample"]["count"] = scenes
    sc["output"]["dir"] = str(dst / "sim")
    path = dst / "scenario.yaml"
    path.write_text(yaml.safe_dump(sc))
    return path


def best(fn: Callable[[], object], repeat: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def solve_hooks(problem) -> tuple:
    """solve()'s optional arguments after the config as the checkout has them: (progress, settled, prepare);
    ``settled`` is absent before solver.robust_curvature, ``prepare`` before graph/batch.py."""
    prepare = getattr(problem, "prepare", None)
    if prepare is not None:
        return None, problem.settled, prepare
    settled = getattr(problem, "settled", None)
    return (None, settled) if settled is not None else ()


def measure(config: Path, repeat: int) -> None:
    from fg_calib import analysis, baseline, pipeline
    from fg_calib import config as config_mod
    from fg_calib.association import Association, class_radius, cross_camera_distances
    from fg_calib.graph import build_problem
    from fg_calib.solve import solve

    base = config_mod.load(config)
    prep = pipeline.prepare(base)
    lms = prep.assoc.landmarks
    curved = (replace(base, solver=replace(base.solver, robust_curvature=True))
              if hasattr(base.solver, "robust_curvature") else None)

    def ours(assoc: Association, covariance: bool = True, cfg=base):
        problem = build_problem(cfg, prep.tree, prep.data, assoc, prep.specs)
        res = solve(problem.graph, problem.initial, cfg.solver, *solve_hooks(problem))
        if covariance:
            post = analysis.posterior(problem, res.values)
            analysis.observability(problem, res.values, post, prep.tree)
        return problem, res

    cfg = base

    def stages() -> dict[str, float]:
        t0 = time.perf_counter()
        problem = build_problem(cfg, prep.tree, prep.data, prep.assoc, prep.specs)
        t1 = time.perf_counter()
        res = solve(problem.graph, problem.initial, cfg.solver, *solve_hooks(problem))
        t2 = time.perf_counter()
        post = analysis.posterior(problem, res.values)
        t3 = time.perf_counter()
        analysis.observability(problem, res.values, post, prep.tree)
        t4 = time.perf_counter()
        return {"build": t1 - t0, "solve": t2 - t1, "posterior": t3 - t2, "observability": t4 - t3,
                "iterations": res.iterations, "factors": problem.data_graph.size()}

    t_ours, (_, res) = best(lambda: ours(prep.assoc), repeat)
    t_trf, trf = best(lambda: baseline.calibrate(cfg, prep.tree, prep.data, prep.assoc, "trf"), repeat)
    parts = [stages() for _ in range(repeat)]
    part = {k: min(p[k] for p in parts) for k in parts[0]}
    print(f"   {len(prep.data.views)} views, {len(lms)} landmarks, {len(prep.data.scenes)} scenes, "
          f"{part['factors']} data factors, LM iterations {res.iterations}")
    print(f"   ours solve+covariance {t_ours * 1e3:.1f} ms (build {part['build'] * 1e3:.1f}, solve "
          f"{part['solve'] * 1e3:.1f}, posterior {part['posterior'] * 1e3:.1f}, observability "
          f"{part['observability'] * 1e3:.1f} ms, min of {repeat} each)")
    print(f"   thesis trf {t_trf * 1e3:.1f} ms ({trf.nfev} evaluations);  trf / ours = {t_trf / t_ours:.2f}x")
    if curved is not None:
        t_curved, (_, res_c) = best(lambda: ours(prep.assoc, cfg=curved), repeat)
        print(f"   ours with solver.robust_curvature {t_curved * 1e3:.1f} ms (LM iterations {res_c.iterations}); "
              f"trf / ours = {t_trf / t_curved:.2f}x")

    scenes = sorted({lm.scene for lm in lms})
    fold = {s: i % FOLDS for i, s in enumerate(scenes)}
    held: dict[str, list[float]] = {"ours": [], "trf": []}
    for k in range(min(FOLDS, len(scenes))):
        train = Association([lm for lm in lms if fold[lm.scene] != k], prep.assoc.dropped)
        test = Association([lm for lm in lms if fold[lm.scene] == k], prep.assoc.dropped)
        for name, c in (("ours", base), ("curvature", curved)):
            if c is None:
                continue
            problem, fit = ours(train, covariance=False, cfg=c)
            held.setdefault(name, []).extend(cross_camera_distances(
                prep.data, test, prep.tree, pipeline.offsets_from(fit.values, prep.specs), problem.radii(fit.values)))
        thesis = baseline.calibrate(cfg, prep.tree, prep.data, train, "trf")
        radius = {lm.label: class_radius(lm.label, cfg.objects.surface_offset, cfg.objects.classes) for lm in lms}
        held["trf"] += list(cross_camera_distances(prep.data, test, prep.tree, thesis.offsets, radius))
    print(f"   held-out median cross-camera distance ({FOLDS} folds of scenes): "
          + ", ".join(f"{name} {1e3 * np.median(d):.3f} mm" for name, d in held.items()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=50)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--keep", type=Path, help="keep the simulated data here")
    args = ap.parse_args()
    print(f"solve bench on {os.cpu_count()} cores, python {sys.version.split()[0]}, fg_calib from "
          f"{Path(__import__('fg_calib').__file__).parent}")
    print("\n== demo")
    measure(ROOT / "configs" / "demo.yaml", args.repeat)
    from fg_calib import sim

    work = args.keep or Path(tempfile.mkdtemp(prefix="fgcalib-solve-"))
    work.mkdir(parents=True, exist_ok=True)
    sim_dir = work / "sim"
    config = sim_dir / "config.yaml" if (sim_dir / "config.yaml").exists() else None
    if config is None:
        t = time.perf_counter()
        config = sim.simulate(scaled_scenario(work, args.scenes)).config
        print(f"\n(simulated {args.scenes} scenes in {time.perf_counter() - t:.1f} s)")
    print(f"\n== scaled: {args.scenes} scenes")
    measure(config, args.repeat)


if __name__ == "__main__":
    main()
