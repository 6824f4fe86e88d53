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
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fg_calib import config, placements, plan, plancheck, sweep  # noqa: E402
from fg_calib.sim import load_scenario, simulate  # noqa: E402

CONFIG = ROOT / "configs" / "demo.yaml"
SCENARIO = ROOT / "data" / "demo" / "scenario.yaml"
K = 6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=30, help="simulated draws (seeds)")
    ap.add_argument("--mc", type=int, default=100, help="Monte-Carlo draws of the planned set (>= --draws)")
    ap.add_argument("--seed0", type=int, default=1000)
    ap.add_argument("--candidates", type=int, default=3000, help="--sample N --around candidates to plan from")
    ap.add_argument("--spread", type=float, default=0.5, help="their --spread (rad)")
    ap.add_argument("--objects", type=int, default=0, help="also plan N objects per pose (plan --objects) and "
                                                              "simulate that plan with exactly those objects")
    ap.add_argument("--clean-detector", action="store_true",
                    help="simulate without detector failures (drops, label flips, false positives)")
    ap.add_argument("--set-seeds", type=int, default=1,
                    help="also simulate every random / group set at this many seeds (its error: the RMS over them)")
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

    # greedy against the exhaustive optimum on small subsets of 300 --around candidates
    small = plan.prepare(cfg, sc, plan.sample_around(sc, model, 300, 0, 0.3), K)
    base = small.score(small.h0)
    sub_rng = np.random.default_rng(2)
    for n, k in ((14, 3), (18, 4), (20, 6)):
        ratios = []
        for _rep in range(5):
            sub = [small.infos[i] for i in sub_rng.choice(len(small.infos), n, replace=False)]
            g, _ = plan.greedy(sub, small.h0, k, small.score)
            _best, best = plan.exhaustive(sub, small.h0, k, small.score)
            ratios.append((small.score(small.h0 + sum(sub[i] for i in g)) - base) / (best - base))
        print(f"greedy D gain / exhaustive optimum's, {k} of {n} candidates, 5 draws: "
              f"min {min(ratios):.4f}, mean {np.mean(ratios):.4f}")

    t = time.perf_counter()
    st = plan.prepare(cfg, sc, plan.sample_around(sc, model, args.candidates, 0, args.spread), K)
    pool = list(range(len(st.infos)))
    planned, _ = plan.greedy(st.infos, st.h0, K, st.score)
    print(f"\nplan (D, the default): {K} of {len(st.candidates)} candidates (--sample {args.candidates} --around "
          f"--spread {args.spread:g}; {len(pool)} feasible) in {time.perf_counter() - t:.1f} s; the random sets "
          "are drawn from the same feasible candidates")

    names = [a.name for a in st.axes]
    metric = plancheck.held_out_metric(cfg, sc, model, names)
    groups = list(sc.scenes.sample.groups) if sc.scenes.sample is not None else []
    group_sets = [*([g] for g in groups), *([groups] if groups else [])]
    group_label = [f"thesis {g}" for g in groups] + (["thesis mixed"] if groups else [])
    labels = ["planned", "random", *group_label] + ([f"planned+{args.objects}obj"] if args.objects else [])
    rng = np.random.default_rng(1)
    q_of = [st.candidates[st.feasible[i]].q for i in range(len(st.infos))]
    sets: dict[str, list[list[dict[str, float]]]] = {"planned": [[q_of[i] for i in planned]] * args.draws}
    sets["random"] = [[q_of[i] for i in plancheck.random_feasible(st, pool, K, rng)] for _ in range(args.draws)]
    for label, gs in zip(group_label, group_sets):
        grng = np.random.default_rng([1, len(gs), ord(label[-1])])
        sets[label] = [plancheck.group_poses(sc, model, grid, gs, K, grng) for _ in range(args.draws)]

    def predicted(poses: list[dict[str, float]]) -> float:
        if not poses:
            h = st.h0
        else:
            one = plan.prepare(cfg, sc, [(f"p{i}", q) for i, q in enumerate(poses)], 1)
            h = st.h0 + sum(one.infos, np.zeros_like(st.h0))
        return 1000.0 * float(np.sqrt(max(np.trace(np.linalg.inv(h) @ metric), 0.0)))

    pred = {lab: [predicted(x) for x in (sets[lab][:1] if lab == "planned" else sets[lab])] for lab in sets}
    print(f"\npredicted held-out error (mm; priors only {predicted([]):.1f}), {args.draws} draws of each pose set:")
    for lab in sets:
        v = np.array(pred[lab])
        extra = "" if lab == "planned" else (f" (10-90 % {np.percentile(v, 10):.2f}-{np.percentile(v, 90):.2f}); "
                                             f"planned below it in {int((pred['planned'][0] < v).sum())} of {len(v)}")
        print(f"  {lab:14s} median {np.median(v):6.2f}{extra}")
    placed = None
    if args.objects:
        t = time.perf_counter()
        with_objects = placements.make_plan(cfg, sc, plan.sample_around(sc, model, args.candidates, 0, args.spread),
                                            K, args.objects)
        assert with_objects.objects is not None
        placed = (tuple(with_objects.candidates[i].q for i in with_objects.chosen),
                  tuple(tuple((o["label"], tuple(o["xyz"])) for o in objs) for objs in with_objects.objects))
        print(f"  planned with {args.objects} objects per pose (--objects): plan-predicted "
              f"{with_objects.error_after_mm:.2f} mm over the candidates' workspace ({time.perf_counter() - t:.0f} s)")
    if args.no_sim:
        return

    # the tasks: the planned set at --mc seeds; every other set at its draw's seed (and --set-seeds - 1 more)
    tasks: list[plancheck.TrialSpec] = []
    meta: list[tuple[str, int, int]] = []  # (label, draw, repeat)
    for d in range(max(args.mc, args.draws)):
        tasks.append(plancheck.TrialSpec(args.seed0 + d, "planned", tuple(sets["planned"][0])))
        meta.append(("planned", d, 0))
    for lab in labels[1:]:
        for d in range(args.draws):
            if lab.startswith("planned+"):
                assert placed is not None
                tasks.append(plancheck.TrialSpec(args.seed0 + d, lab, placed[0], placed[1]))
                meta.append((lab, d, 0))
                continue
            for r in range(args.set_seeds):
                tasks.append(plancheck.TrialSpec(args.seed0 + d + 10_000 * r, f"{lab} {d}", tuple(sets[lab][d])))
                meta.append((lab, d, r))
    detector = {"surface": True, "drop": 0.0, "label_flip": 0.0, "false_positive": 0.0} if args.clean_detector else None
    shared = plancheck.Shared(args.scenario.resolve(), scratch, tuple(names), detector)
    t = time.perf_counter()
    trials = sweep.run(plancheck.trial_task, tasks, shared, sweep.Engine(args.workers), name="trial")
    # a random set the simulator cannot record (a pose sees too few of every layout it tries) is redrawn,
    # as a user would: the same draw's seeds, a new set from the same feasible candidates
    redraw = np.random.default_rng(3)
    for _round in range(20):
        bad = sorted({meta[k][1] for k, tr in enumerate(trials) if tr.failed and meta[k][0] == "random"})
        if not bad:
            break
        print(f"  redrawing the random sets of draws {bad} (the simulator could not record them)")
        for d in bad:
            sets["random"][d] = [q_of[i] for i in plancheck.random_feasible(st, pool, K, redraw)]
        again = [k for k, m in enumerate(meta) if m[0] == "random" and m[1] in bad]
        fresh = sweep.run(plancheck.trial_task, [replace(tasks[k], poses=tuple(sets["random"][meta[k][1]]))
                                                 for k in again], shared, sweep.Engine(args.workers), name="trial")
        for k, tr in zip(again, fresh):
            trials[k] = tr
    took = time.perf_counter() - t
    err = {lab: np.full((max(args.mc, args.draws), args.set_seeds), math.nan) for lab in labels}
    mc: list[plancheck.Trial] = []
    for tr, (lab, d, r) in zip(trials, meta):
        if tr.failed is not None:
            print(f"  seed {tr.seed} {tr.label}: not recorded ({tr.failed.split(': ', 1)[-1][:150]})")
            continue
        err[lab][d, r] = plancheck.held_out_error_mm(tr.error, metric)
        if lab == "planned":
            mc.append(tr)
    print(f"\nsimulated: {len(tasks)} simulate + run in {took:.0f} s ({took / len(tasks):.2f} s each, "
          f"{args.workers} worker(s)); held-out error of the estimate against the truth (mm), per draw d the "
          f"seed {args.seed0} + d for every set")
    print("  draw  " + "  ".join(f"{lab:>14s}" for lab in labels))
    for d in range(args.draws):
        print(f"  {d:4d}  " + "  ".join(f"{err[lab][d, 0]:14.2f}" for lab in labels))
    print("  median" + "  ".join(f"{np.nanmedian(err[lab][: args.draws, 0]):14.2f}" for lab in labels))
    p = np.nan_to_num(err["planned"][: args.draws, 0], nan=math.inf)  # a plan the simulator cannot record loses
    print("paired (one simulated recording of each set per draw, the same seed):")
    for lab in labels[1:]:
        other = err[lab][: args.draws, 0]
        ok = np.isfinite(other)  # a pose set the simulator cannot record is left out (a user would redraw it)
        if lab.startswith("planned+"):  # the plan with its objects against the random sets
            mine = np.nan_to_num(other, nan=math.inf)
            rand = err["random"][: args.draws, 0]
            both = np.isfinite(rand)
            wins = int((mine[both] < rand[both]).sum())
            print(f"  {lab} below random in {wins} of {int(both.sum())} draws ({wins / max(both.sum(), 1):.0%}); "
                  f"median {np.median(mine):.2f} mm against planned {np.median(p):.2f} mm")
            continue
        wins = int((p[ok] < other[ok]).sum())
        print(f"  planned below {lab:14s} in {wins} of {int(ok.sum())} draws ({wins / max(ok.sum(), 1):.0%}"
              f"{f'; {int((~ok).sum())} not recorded' if (~ok).any() else ''}); median ratio planned / {lab} "
              f"{np.median(p[ok] / other[ok]):.2f}")
    planned_rms = float(np.sqrt(np.nanmean(err["planned"][:, 0] ** 2)))
    if args.set_seeds > 1:
        print(f"per pose set (its RMS error over {args.set_seeds} seeds; the planned set's over its "
              f"{len(mc)} Monte-Carlo draws: {planned_rms:.2f} mm):")
        for lab in [x for x in labels[1:] if not x.startswith("planned+")]:
            rms = np.sqrt(np.nanmean(err[lab][: args.draws] ** 2, axis=1))
            ok = np.isfinite(rms)
            wins = int((planned_rms < rms[ok]).sum())
            print(f"  planned below {lab:14s} in {wins} of {int(ok.sum())} pose sets ({wins / max(ok.sum(), 1):.0%}); "
                  f"median {np.median(rms[ok]):.2f} mm")

    # Monte-Carlo: the planned set's draws against the plan's predicted sigma
    h = sum((st.infos[i] for i in planned), np.zeros_like(st.h0))
    cov = np.linalg.inv(st.h0 + h)
    sigma_plan = np.sqrt(np.diag(cov))
    sigma_sand = plancheck.sandwich_sigma(st.h0, h)
    spread = plancheck.spread(mc)
    t = time.perf_counter()
    sigma_layout = plancheck.layout_spread(cfg, sc, st, planned, 200)
    took_layout = time.perf_counter() - t
    own = np.nanmean(np.array([t.sigma for t in mc]), axis=0)
    bias = np.nanmean(np.array([t.error for t in mc]), axis=0)
    share = sigma_plan**2 * np.diag(st.h0)  # posterior / prior variance
    rel_se = 1.0 / np.sqrt(2.0 * (len(mc) - 1))
    print(f"\nMonte-Carlo of the plan: {len(mc)} noise draws of the simulator for the planned poses "
          f"(a sample spread's relative standard error ~{rel_se:.0%})")
    print(f"  {'axis':32s} {'plan sigma':>10s} {'sandwich':>9s} {'MC spread':>9s} {'spread/plan':>11s} "
          f"{'spread/sandw':>12s} {'layouts':>8s} {'spread/lay':>10s} {'run sigma':>9s} {'mean err':>9s} "
          f"{'prior share':>11s}")
    for i, a in enumerate(names):
        u = 1000.0  # m -> mm, rad -> mrad
        print(f"  {a:32s} {u * sigma_plan[i]:10.3f} {u * sigma_sand[i]:9.3f} {u * spread[i]:9.3f} "
              f"{spread[i] / sigma_plan[i]:11.2f} {spread[i] / sigma_sand[i]:12.2f} {u * sigma_layout[i]:8.3f} "
              f"{spread[i] / sigma_layout[i]:10.2f} {u * own[i]:9.3f} "
              f"{u * bias[i]:9.3f} {share[i]:11.2f}")
    print("  (mm or mrad; 'prior share' = plan sigma² / prior sigma²; 'sandwich' = the spread a MAP estimate has at a"
          " fixed truth, linearised: where the prior decides an axis the estimate stays at the prior's mean, so the"
          " spread falls below the posterior sigma)")
    data_axes = [i for i in range(len(names)) if sigma_sand[i] >= 0.95 * sigma_plan[i]]
    r = spread[data_axes] / sigma_plan[data_axes]
    print(f"  spread / plan sigma on the {len(data_axes)} axes the data decide (sandwich >= 0.95 plan sigma): median "
          f"{np.median(r):.2f}, range {r.min():.2f}-{r.max():.2f}; within 20 %: {int((np.abs(r - 1) <= 0.2).sum())}"
          f" of {len(data_axes)}")
    rs = spread / sigma_sand
    print(f"  spread / sandwich sigma on all {len(names)} axes: median {np.median(rs):.2f}, range "
          f"{rs.min():.2f}-{rs.max():.2f}; within 20 %: {int((np.abs(rs - 1) <= 0.2).sum())} of {len(names)}")
    rl = spread / sigma_layout
    print(f"  spread / layout-averaged sandwich ('layouts': each pose its own random object layout as the simulator "
          f"draws them, 200 draws, linear model, {took_layout:.0f} s) on all {len(names)} axes: median "
          f"{np.median(rl):.2f}, range {rl.min():.2f}-{rl.max():.2f}; within 20 %: {int((np.abs(rl - 1) <= 0.2).sum())}"
          f" of {len(names)}; layouts / sandwich: median {np.median(sigma_layout / sigma_sand):.2f}")
    stat = plancheck.whitened_spread(mc, st.h0, h)
    print(f"  whitened over the {stat.directions} data-decided directions (data information >= 10x the prior's): "
          f"spread / predicted sigma = {stat.ratio:.3f} (its sampling sd {stat.sd:.3f}); per direction "
          f"{' '.join(f'{x:.2f}' for x in stat.per_direction)}")
    keep.cleanup()


if __name__ == "__main__":
    main()
