"""fgcalib plan (issue 14): the runtime of choosing 10 of 1000 candidates, greedy against the exhaustive
optimum, and K = 6 planned poses against 6 random feasible poses and against the thesis's pose groups
(Exp. 3: six poses drawn as the simulator draws a group's, within its spread of its centre; groups A-D
and the four mixed), predicted and simulated. It asserts nothing (tests/test_plan.py does).

Simulated (fg_calib.plancheck): per draw d (seed = --seed0 + d), the planned poses, a new random set of 6
feasible candidates and new group poses are each recorded with the simulator at that seed
(``simulate --poses``: one scene per pose, its own object layout) and calibrated with ``run``'s stages;
the held-out error is the RMS cross-camera distance over an independent workspace (300 poses drawn with
their own seed) that the estimate's error against the truth makes. The planned set's draws are also the
Monte-Carlo of the plan's predicted sigma: their per-axis spread against the plan's sigma.

    python bench/plan.py [--draws 30] [--workers 2] [--no-sim]
    python bench/plan.py --scenario data/families/ur5e/scenario.yaml   # its config from a simulate run
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fg_calib import config, plan, plancheck, sweep  # noqa: E402
from fg_calib.sim import load_scenario, simulate  # noqa: E402

CONFIG = ROOT / "configs" / "demo.yaml"
SCENARIO = ROOT / "data" / "demo" / "scenario.yaml"
K = 6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=30, help="simulated draws (seeds)")
    ap.add_argument("--mc", type=int, default=100, help="Monte-Carlo draws of the planned set (>= --draws)")
    ap.add_argument("--seed0", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=1, help="sweep workers (1: this process; 2: Dask, 2 cores)")
    ap.add_argument("--no-sim", action="store_true", help="predicted errors only")
    ap.add_argument("--no-runtime", action="store_true", help="skip the 10-of-1000 timing")
    ap.add_argument("--scenario", type=Path, default=SCENARIO)
    ap.add_argument("--config", type=Path, help="default: configs/demo.yaml for the demo, else a simulate run's")
    args = ap.parse_args()
    keep = tempfile.TemporaryDirectory()
    scratch = Path(keep.name)
    if args.config is None and args.scenario.resolve() != SCENARIO.resolve():
        args.config = simulate(plancheck.scenario_with_seed(args.scenario, 0, scratch), scratch / "cfg").config
    cfg = config.load(args.config or CONFIG)
    sc = load_scenario(args.scenario)
    model = plan.scenario_model(sc)
    grid = plan.region_grid(sc)[0]
    print(f"scenario {args.scenario}; config {args.config or CONFIG}; {sweep.cores()} cores")

    if not args.no_runtime:
        t = time.perf_counter()
        big = plan.make_plan(cfg, sc, plan.sample_around(sc, model, 1000, 0, 0.3), 10)
        print(f"runtime: 10 of 1000 candidates ({sum(c.problem is None for c in big.candidates)} feasible) in "
              f"{time.perf_counter() - t:.1f} s (feasibility, information, selection, remaining directions)")
        t = time.perf_counter()
        big_u = plan.make_plan(cfg, sc, plan.sample_candidates(model, 1000, 0), 10)
        print(f"runtime: 10 of 1000 uniform-in-limits candidates "
              f"({sum(c.problem is None for c in big_u.candidates)} feasible) in {time.perf_counter() - t:.1f} s")

    t = time.perf_counter()
    st = plan.prepare(cfg, sc, plan.sample_around(sc, model, 300, 0, 0.3), K)
    pool = list(range(len(st.infos)))
    planned, _ = plan.greedy(st.infos, st.h0, K, st.score)
    print(f"plan: {K} of {len(st.candidates)} candidates ({len(pool)} feasible) in {time.perf_counter() - t:.1f} s")
    base = st.score(st.h0)
    sub_rng = np.random.default_rng(2)
    for n, k in ((14, 3), (18, 4), (20, 6)):
        ratios = []
        for _rep in range(5):
            sub = [st.infos[i] for i in sub_rng.choice(len(pool), n, replace=False)]
            g, _ = plan.greedy(sub, st.h0, k, st.score)
            _best, best = plan.exhaustive(sub, st.h0, k, st.score)
            ratios.append((st.score(st.h0 + sum(sub[i] for i in g)) - base) / (best - base))
        print(f"greedy D gain / exhaustive optimum's, {k} of {n} candidates, 5 draws: "
              f"min {min(ratios):.4f}, mean {np.mean(ratios):.4f}")

    names = [a.name for a in st.axes]
    metric = plancheck.held_out_metric(cfg, sc, model, names)
    groups = list(sc.scenes.sample.groups) if sc.scenes.sample is not None else []
    group_sets = [*([g] for g in groups), *([groups] if groups else [])]
    group_label = [f"thesis {g}" for g in groups] + (["thesis mixed"] if groups else [])
    rng = np.random.default_rng(1)
    random_sets = [plancheck.random_feasible(st, pool, K, rng) for _ in range(args.draws)]

    def predicted(idx: list[int]) -> float:
        h = st.h0 + sum((st.infos[i] for i in idx), np.zeros_like(st.h0))
        return 1000.0 * float(np.sqrt(max(np.trace(np.linalg.inv(h) @ metric), 0.0)))

    rand_pred = [predicted(d) for d in random_sets]
    print(f"\npredicted held-out error (mm; priors only {predicted([]):.1f}): planned {predicted(planned):.2f}; "
          f"random median {np.median(rand_pred):.2f} (10-90 % {np.percentile(rand_pred, 10):.2f}-"
          f"{np.percentile(rand_pred, 90):.2f}); planned below {sum(predicted(planned) < r for r in rand_pred)} "
          f"of {args.draws}")
    if args.no_sim:
        return

    # the tasks: per draw the planned set, its random set and one draw of every group set, at one seed
    q_of = [st.candidates[st.feasible[i]].q for i in range(len(st.infos))]
    tasks: list[plancheck.TrialSpec] = []
    for d in range(max(args.mc, args.draws)):
        seed = args.seed0 + d
        tasks.append(plancheck.TrialSpec(seed, "planned", tuple(q_of[i] for i in planned)))
        if d >= args.draws:
            continue
        tasks.append(plancheck.TrialSpec(seed, "random", tuple(q_of[i] for i in random_sets[d])))
        grng = np.random.default_rng([seed, 7])
        for label, gs in zip(group_label, group_sets):
            tasks.append(plancheck.TrialSpec(seed, label, tuple(plancheck.group_poses(sc, model, grid, gs, K, grng))))
    shared = plancheck.Shared(args.scenario.resolve(), scratch, tuple(names))
    t = time.perf_counter()
    trials = sweep.run(plancheck.trial_task, tasks, shared, sweep.Engine(args.workers), name="trial")
    took = time.perf_counter() - t
    labels = ["planned", "random", *group_label]
    err = {lab: [] for lab in labels}  # per label: per draw, held-out error (mm)
    by_label: dict[str, list[plancheck.Trial]] = {lab: [] for lab in labels}
    for tr in trials:
        err[tr.label].append(math.nan if tr.failed else plancheck.held_out_error_mm(tr.error, metric))
        if tr.failed is None:
            by_label[tr.label].append(tr)
        else:
            print(f"  seed {tr.seed} {tr.label}: not recorded ({tr.failed.split(': ', 1)[-1][:160]})")
    print(f"\nsimulated: {len(tasks)} simulate + run in {took:.0f} s ({took / len(tasks):.2f} s each, "
          f"{args.workers} worker(s)); held-out error of the estimate against the truth (mm)")
    print("  draw  seed  " + "  ".join(f"{lab:>14s}" for lab in labels))
    for d in range(args.draws):
        print(f"  {d:4d}  {args.seed0 + d:4d}  " + "  ".join(f"{err[lab][d]:14.2f}" for lab in labels))
    err["planned"] = err["planned"][: args.draws]
    p = np.nan_to_num(np.array(err["planned"]), nan=math.inf)  # a plan the simulator cannot record loses
    print("  median      " + "  ".join(f"{np.nanmedian(err[lab]):14.2f}" for lab in labels))
    for lab in labels[1:]:
        other = np.array(err[lab])
        ok = np.isfinite(other)  # a pose set the simulator cannot record is left out (a user would redraw it)
        wins = int((p[ok] < other[ok]).sum())
        print(f"  planned below {lab:14s} in {wins} of {int(ok.sum())} draws ({wins / max(ok.sum(), 1):.0%}"
              f"{f'; {int((~ok).sum())} not recorded' if (~ok).any() else ''}); median ratio planned / {lab} "
              f"{np.median(p[ok] / other[ok]):.2f}")

    # Monte-Carlo: the planned set's draws against the plan's predicted sigma
    h = sum((st.infos[i] for i in planned), np.zeros_like(st.h0))
    sigma_plan = np.sqrt(np.diag(np.linalg.inv(st.h0 + h)))
    sigma_sand = plancheck.sandwich_sigma(st.h0, h)
    mc = by_label["planned"]
    spread = plancheck.spread(mc)
    own = np.nanmean(np.array([t.sigma for t in mc]), axis=0)
    bias = np.nanmean(np.array([t.error for t in mc]), axis=0)
    share = sigma_plan**2 * np.diag(st.h0)  # posterior / prior variance
    rel_se = 1.0 / np.sqrt(2.0 * (len(mc) - 1))
    print(f"\nMonte-Carlo of the plan: {len(mc)} noise draws of the simulator for the planned poses "
          f"(sample spread's relative standard error ~{rel_se:.0%})")
    print(f"  {'axis':28s} {'plan sigma':>11s} {'sandwich':>11s} {'MC spread':>11s} {'spread/plan':>12s} "
          f"{'spread/sandw':>12s} {'run sigma':>11s} {'mean error':>11s} {'prior share':>11s}")
    for i, a in enumerate(names):
        u = 1000.0  # m -> mm, rad -> mrad
        print(f"  {a:28s} {u * sigma_plan[i]:11.3f} {u * sigma_sand[i]:11.3f} {u * spread[i]:11.3f} "
              f"{spread[i] / sigma_plan[i]:12.2f} {spread[i] / sigma_sand[i]:12.2f} {u * own[i]:11.3f} "
              f"{u * bias[i]:11.3f} {share[i]:11.2f}")
    print("  (mm or mrad; 'prior share' = sigma_plan² / sigma_prior²: near 1 the prior decides the axis and"
          " the estimate's spread falls below the posterior sigma; 'sandwich' is that spread, linearised)")
    # data-decided: the prior does not change the estimate's spread (sandwich = posterior sigma within 5 %)
    data_axes = [i for i in range(len(names)) if sigma_sand[i] >= 0.95 * sigma_plan[i]]
    r = spread[data_axes] / sigma_plan[data_axes]
    print(f"  spread / plan sigma on the {len(data_axes)} data-decided axes (sandwich >= 0.95 plan sigma): median "
          f"{np.median(r):.2f}, range {r.min():.2f}-{r.max():.2f}; within 20 %: {int((np.abs(r - 1) <= 0.2).sum())}"
          f" of {len(data_axes)}")
    rs = spread / np.where(sigma_sand > 0, sigma_sand, np.nan)
    print(f"  spread / sandwich sigma on all {len(names)} axes: median {np.nanmedian(rs):.2f}, range "
          f"{np.nanmin(rs):.2f}-{np.nanmax(rs):.2f}; within 20 %: {int((np.abs(rs - 1) <= 0.2).sum())} of {len(names)}")
    keep.cleanup()


if __name__ == "__main__":
    main()
