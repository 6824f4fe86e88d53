"""fgcalib plan (issue 14) on the demo: the runtime of choosing 10 of 1000 candidates, and K = 6 planned
poses against 6 random feasible poses and against the thesis's pose groups (A-D of the demo scenario,
six poses within ±0.15 rad of a group's centre; and the four groups mixed), by the predicted
cross-camera error and, simulated (``simulate --poses`` + ``run``, per seed), by the error the run's
estimate makes against the truth over the same workspace. It asserts nothing (tests/test_plan.py does).

    python bench/plan.py [--seeds 2025 7] [--random 3] [--no-sim]
    python bench/plan.py --scenario data/families/ur5e/scenario.yaml   # its config from a simulate run

The "thesis groups" are the scenario's ``scenes.sample.groups`` (centre pose and spread).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fg_calib import config, plan  # noqa: E402
from fg_calib.sim import load_scenario, simulate  # noqa: E402

CONFIG = ROOT / "configs" / "demo.yaml"
SCENARIO = ROOT / "data" / "demo" / "scenario.yaml"
K = 6


def _scenario(folder: Path, seed: int, source: Path) -> Path:
    data = yaml.safe_load(source.read_text())
    data["robot"]["urdf"] = str(source.resolve().parent / data["robot"]["urdf"])
    data["seed"] = seed
    path = folder / f"scenario_{seed}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _group_poses(sc, model, grid, groups: list[str], rng: np.random.Generator) -> list[dict[str, float]]:
    """K feasible poses within a group's spread of its centre (several groups: taken in turn)."""
    spec = sc.scenes.sample.groups
    out: list[dict[str, float]] = []
    while len(out) < K:
        g = spec[groups[len(out) % len(groups)]]
        c = sc.poses[g.centre] if isinstance(g.centre, str) else g.centre
        spread = {j: g.spread.get(j, 0.0) if isinstance(g.spread, dict) else g.spread for j in model.actuated}
        q = {j: float(c.get(j, 0.0) + rng.uniform(-spread[j], spread[j])) for j in model.actuated}
        if plan.check(sc, model, "g", q, grid).problem is None:
            out.append(q)
    return out


def _estimate_error(out: Path, truth: Path, st: plan.Setup, sc) -> tuple[float, float]:
    """(the run's estimate − truth) through the error metric (mm), and the run's own predicted error (mm)."""
    doc = yaml.safe_load((out / "calibration.yaml").read_text())
    tru = yaml.safe_load(truth.read_text())["parameters"]
    names = doc["covariance"]["names"]
    e, keep = [], []
    for k, a in enumerate(st.axes):
        if a.name not in names:  # e.g. a class the run never saw
            continue
        keep.append(k)
        joint, ax = a.name.rsplit(".", 1)
        if joint == "radius":  # the scenario's class radius is the truth
            e.append(doc["radii"][ax]["estimate"] - sc.objects.classes[ax].radius)
            continue
        p, t = doc["parameters"][joint], tru[joint]
        e.append(p["estimate"] - t["estimate"] if ax == "angle" else p["estimate"][ax] - t["estimate"][ax])
    err = np.array(e)
    metric = st.metric[np.ix_(keep, keep)]
    idx = [names.index(st.axes[k].name) for k in keep]
    cov = np.asarray(doc["covariance"]["matrix"])[np.ix_(idx, idx)]
    return (1000.0 * float(np.sqrt(err @ metric @ err)),
            1000.0 * float(np.sqrt(max(np.trace(cov @ metric), 0.0))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[2025, 7])
    ap.add_argument("--random", type=int, default=3, help="random pose sets simulated per seed")
    ap.add_argument("--no-sim", action="store_true", help="predicted errors only")
    ap.add_argument("--scenario", type=Path, default=SCENARIO)
    ap.add_argument("--config", type=Path, help="default: configs/demo.yaml for the demo, else a simulate run's")
    args = ap.parse_args()
    keep = tempfile.TemporaryDirectory()
    if args.config is None and args.scenario.resolve() != SCENARIO.resolve():
        args.config = simulate(_scenario(Path(keep.name), 0, args.scenario), Path(keep.name) / "cfg").config
    cfg = config.load(args.config or CONFIG)
    sc = load_scenario(args.scenario)
    model = plan.scenario_model(sc)
    grid = plan.region_grid(sc)[0]

    t = time.perf_counter()
    big = plan.make_plan(cfg, sc, plan.sample_around(sc, model, 1000, 0, 0.3), 10)
    print(f"runtime: 10 of 1000 candidates ({sum(c.problem is None for c in big.candidates)} feasible) in "
          f"{time.perf_counter() - t:.1f} s (whole plan: feasibility, information, selection, remaining directions)")
    t = time.perf_counter()
    big_u = plan.make_plan(cfg, sc, plan.sample_candidates(model, 1000, 0), 10)
    print(f"runtime: 10 of 1000 uniform-in-limits candidates "
          f"({sum(c.problem is None for c in big_u.candidates)} feasible) in {time.perf_counter() - t:.1f} s")

    rng = np.random.default_rng(1)
    names = list(sc.scenes.sample.groups) if sc.scenes.sample is not None else []
    groups = {f"thesis {g}": _group_poses(sc, model, grid, [g], rng) for g in names}
    if names:
        groups["thesis groups mixed"] = _group_poses(sc, model, grid, names, rng)
    raw = plan.sample_around(sc, model, 300, 0, 0.3)
    n_cand = len(raw)
    named = {}
    for name, poses in groups.items():
        named[name] = list(range(len(raw), len(raw) + K))
        raw += [(f"{name}_{i}", q) for i, q in enumerate(poses)]
    st = plan.prepare(cfg, sc, raw, K)
    pos = {c: i for i, c in enumerate(st.feasible)}
    pool = [pos[i] for i in range(n_cand) if i in pos]  # the sampled candidates only
    planned, _ = plan.greedy([st.infos[i] for i in pool], st.h0, K, st.score)
    sets = {"planned (D)": [pool[i] for i in planned]}
    sets.update({name: [pos[i] for i in idx] for name, idx in named.items()})
    base = st.score(st.h0)
    sub_rng = np.random.default_rng(2)  # its own stream: the random pose sets below stay the same
    for n, k in ((14, 3), (18, 4), (20, 6)):
        ratios = []
        for _rep in range(5):
            sub = [st.infos[pool[i]] for i in sub_rng.choice(len(pool), n, replace=False)]
            g, _ = plan.greedy(sub, st.h0, k, st.score)
            _best, best = plan.exhaustive(sub, st.h0, k, st.score)
            ratios.append((st.score(st.h0 + sum(sub[i] for i in g)) - base) / (best - base))
        print(f"greedy D gain / exhaustive optimum's, {k} of {n} candidates, 5 draws: "
              f"min {min(ratios):.4f}, mean {np.mean(ratios):.4f}")
    draws = [[pool[i] for i in rng.choice(len(pool), K, replace=False)] for _ in range(30)]
    rand = [st.error_mm(d) for d in draws]
    print(f"\npredicted cross-camera error from the calibration, K = {K} poses (mm; priors only: "
          f"{st.error_mm([]):.1f}):")
    for name, idx in sets.items():
        print(f"  {name:18s} {st.error_mm(idx):6.2f}")
    err_planned = st.error_mm(sets["planned (D)"])
    print(f"  random feasible    median {np.median(rand):.2f}, 10-90 % {np.percentile(rand, 10):.2f}-"
          f"{np.percentile(rand, 90):.2f}; planned beats {sum(err_planned < r for r in rand)} of 30 draws")
    if args.no_sim:
        return
    sets.update({f"random {i}": d for i, d in enumerate(draws[: args.random])})
    print("\nsimulated (simulate --poses + run): error of the estimate against the truth over the workspace (mm),"
          " the run's own predicted error (mm)")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for seed in args.seeds:
            scen = _scenario(folder, seed, args.scenario)
            for name, idx in sets.items():
                tag = f"{seed}_{name.replace(' ', '_')}"
                poses = [st.candidates[st.feasible[i]].q for i in idx]
                res = simulate(scen, folder / f"sim_{tag}", poses=poses)
                out = folder / f"out_{tag}"
                run = subprocess.run([sys.executable, "-m", "fg_calib.cli", "run", str(res.config), "--out", str(out),
                                      "--quiet", "--no-report"], cwd=ROOT, capture_output=True, text=True)
                if run.returncode:
                    print(f"  seed {seed} {name:18s} run failed: {run.stderr.strip()[:200]}")
                    continue
                err, own = _estimate_error(out, res.truth, st, sc)
                print(f"  seed {seed} {name:18s} actual {err:6.2f}  run-predicted {own:6.2f}  "
                      f"plan-predicted {st.error_mm(idx):6.2f}")


if __name__ == "__main__":
    main()
