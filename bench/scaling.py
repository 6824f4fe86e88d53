"""Scaling of the solve: per-iteration time at 10^3, 10^4, 10^5 views, its log–log slope, peak memory.

    python bench/scaling.py [--views 1000 10000 100000] [--iterations 4]

The datasets are built synthetically here, not with ``fgcalib simulate`` (writing and reading 10^5
views' worth of bags would dominate the run): the demo robot and the thesis parameter set, scenes of
OBJECTS objects on the table, each seen by the chest camera once and by the arm camera from ARM_POSES
poses (every object in every pose, as tests/synth.py), noise drawn from the graph's own view
covariance, the true association, landmarks initialised under the nominal model (the mean of their
views, as association does), the demo's solver settings (Huber, k = 2.8).
Each size runs in a child process: build the graph, then ``--iterations`` LM iterations of
fg_calib.solve (the time per iteration: the shortest interval between two of its progress calls, after
the first, which also holds the optimizer's set-up), then the posterior
covariance and the observability analysis (the sparse marginal information, graph/marginals.py).
Printed per size: views, landmarks, data factors, build / per-iteration / covariance seconds, and the
peak RSS of the child (ru_maxrss); then the slope of log(per-iteration time) against log(views).
Only public names that existed before the segment factors are used, so the same script measures an
older checkout too (PYTHONPATH). Nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OBJECTS = 15
ARM_POSES = 2


def dataset(views: int, rng: np.random.Generator):
    """A Dataset and its Association with about ``views`` views (see the module docstring)."""
    from collections import Counter

    from fg_calib import se3
    from fg_calib.association import Association, Landmark
    from fg_calib.graph.factors import view_covariance
    from fg_calib.observations import CameraChain, Dataset, Scene, View
    from fg_calib.robot import KinematicTree
    from tests.synth import DEMO_URDF, THESIS_PARAMETERS, looking_poses, make_config, table_objects

    tree = KinematicTree.load(DEMO_URDF)
    cfg = make_config(THESIS_PARAMETERS, solver={"robust": "huber", "robust_k": 2.8})
    cams = [CameraChain(c.name, c.frame, c.topic, tuple(j.name for j in tree.chain(c.frame) if j.movable))
            for c in cfg.cameras]
    n_scenes = max(1, round(views / (OBJECTS * (1 + ARM_POSES))))
    out: list[View] = []
    scenes, landmarks = [], []
    for s in range(n_scenes):
        scenes.append(Scene(s, Path(f"scene{s}.bag"), None, 0.0, 1.0))
        objects = table_objects(rng, OBJECTS)
        members: list[list[int]] = [[] for _ in range(OBJECTS)]
        for c, cam in enumerate(cams):
            for g, q in enumerate([{}] if not cam.joints else looking_poses(tree, ARM_POSES, rng)):
                pose_inv = se3.inverse(tree.fk(cam.frame, q))
                for k, obj in enumerate(objects):
                    z = se3.apply(pose_inv, obj)
                    z = z + np.linalg.cholesky(view_covariance(cfg.noise, z, 10)) @ rng.normal(size=3)
                    members[k].append(len(out))
                    out.append(View(s, c, g, "apple", z, 10, np.array([q[j] for j in cam.joints]), 0.0, 0.0))
        for k, obj in enumerate(objects):
            landmarks.append(Landmark(len(landmarks), s, "apple", tuple(members[k]), obj + rng.normal(0, 0.01, 3)))
    data = Dataset(cams, scenes, out, Counter(), Counter(), [])
    return cfg, tree, data, Association(landmarks, Counter())


def child(views: int, iterations: int) -> None:
    sys.path.append(str(ROOT))  # for tests.synth; PYTHONPATH decides which fg_calib
    from fg_calib import analysis
    from fg_calib.graph import build_problem, parameter_specs
    from fg_calib.solve import solve

    cfg, tree, data, assoc = dataset(views, np.random.default_rng(0))
    specs = parameter_specs(cfg, tree)
    t0 = time.perf_counter()
    problem = build_problem(cfg, tree, data, assoc, specs)
    t1 = time.perf_counter()
    stamps = [time.perf_counter()]
    res = solve(problem.graph, problem.initial, replace(cfg.solver, max_iterations=iterations),
                lambda _it, _err: stamps.append(time.perf_counter()))
    t2 = time.perf_counter()
    per_iteration = float(np.min(np.diff(stamps[1:]))) if len(stamps) > 2 else (t2 - t1) / max(res.iterations, 1)
    post = analysis.posterior(problem, res.values)
    analysis.observability(problem, res.values, post, tree)
    t3 = time.perf_counter()
    print(json.dumps({"views": len(data.views), "landmarks": len(assoc.landmarks),
                      "factors": problem.data_graph.size(), "build": t1 - t0,
                      "per_iteration": per_iteration, "iterations": res.iterations,
                      "covariance": t3 - t2,
                      "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))


def main() -> None:
    if len(sys.argv) == 4 and sys.argv[1] == "--child":
        child(int(sys.argv[2]), int(sys.argv[3]))
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, nargs="+", default=[1000, 10000, 100000])
    ap.add_argument("--iterations", type=int, default=4)
    args = ap.parse_args()
    print(f"scaling bench, fg_calib from {Path(__import__('fg_calib').__file__).parent}")
    print(f"{'views':>8} {'landmarks':>9} {'factors':>8} {'build s':>8} {'s/iter':>8} {'cov s':>7} {'peak MiB':>9}")
    rows = []
    for n in args.views:
        res = subprocess.run([sys.executable, __file__, "--child", str(n), str(args.iterations)],
                             capture_output=True, text=True)
        if res.returncode:
            print(f"{n:>8} failed: {res.stderr.strip().splitlines()[-1:]}")
            continue
        m = json.loads(res.stdout.strip().splitlines()[-1])
        rows.append(m)
        print(f"{m['views']:>8} {m['landmarks']:>9} {m['factors']:>8} {m['build']:>8.2f} {m['per_iteration']:>8.3f} "
              f"{m['covariance']:>7.2f} {m['peak_rss_mib']:>9.0f}", flush=True)
    if len(rows) >= 2:
        x = np.log([r["views"] for r in rows])
        y = np.log([r["per_iteration"] for r in rows])
        slope = np.polyfit(x, y, 1)[0]
        steps = ", ".join(f"{(y[i + 1] - y[i]) / (x[i + 1] - x[i]):.2f}" for i in range(len(rows) - 1))
        print(f"log-log slope of the per-iteration time: {slope:.2f} (fit), between sizes: {steps}")


if __name__ == "__main__":
    main()
