"""Exp. 2 (spread): each scene calibrated alone from zero; per-parameter mean/std across scenes next to
the posterior sigma of the all-scenes solve, with the unobservable directions marked (the thesis's large
spreads of joint 6 and the arm camera's roll are that gauge, not overfitting)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from fg_calib import baseline, export, pipeline, sweep
from fg_calib.experiment.common import (
    Loaded,
    at_bound,
    axis_bounds,
    axis_estimates,
    is_rotation,
    prepared,
    scene_subset,
)
from fg_calib.experiment.output import Table, bullets, fmt_axis, pyplot, save_figure, write_readme

UNOBSERVABLE_COMPONENT = 0.3  # an axis with at least this weight in a null direction is marked


@dataclass(frozen=True)
class SpreadRow:
    axis: str
    mean: float  # over the scenes, each calibrated alone from zero (ours)
    std: float  # sample std (ddof 1)
    scene_sigma: float  # median over the scenes of each one's posterior sigma (what the spread should be)
    thesis_mean: float  # the same with the thesis's trf
    thesis_std: float
    thesis_at_bound: int  # scenes whose trf estimate sits at the bound (the bound, not the data, limits the spread)
    all_scenes: float  # estimate from all scenes at once (ours)
    posterior_sigma: float  # its posterior sigma
    prior_sigma: float
    unobservable: bool  # in a null direction of the all-scenes data (weight >= UNOBSERVABLE_COMPONENT)
    component: float  # its largest |weight| in a null direction
    weak: bool  # in a weakly determined direction
    truth: float | None
    per_scene: tuple[float, ...]
    per_scene_thesis: tuple[float, ...]


@dataclass(frozen=True)
class SpreadResult:
    config: str
    scenes: tuple[int, ...]
    rows: tuple[SpreadRow, ...]
    unobservable: tuple[str, ...]  # direction texts
    notes: tuple[str, ...]


def _std(x: Sequence[float]) -> float:
    return float(np.std(x, ddof=1)) if len(x) > 1 else float("nan")


@dataclass(frozen=True)
class AllScenes:
    """What spread needs of the solve on every scene at once (a sweep task's result)."""

    estimates: dict[str, float]
    sigma: dict[str, float]
    prior: dict[str, float]
    weight: dict[str, float]  # per axis its largest |weight| in a null direction
    weak: frozenset[str]
    unobservable: tuple[str, ...]  # direction texts


@dataclass(frozen=True)
class SceneEstimates:
    """One scene calibrated alone from zero (a sweep task's result)."""

    ours: dict[str, float]
    sigma: dict[str, float]  # our posterior sigma per axis
    thesis: dict[str, float]  # the thesis's trf


def spread_task(prep: pipeline.Prepared, scene: int | None) -> AllScenes | SceneEstimates:
    """One task of the spread sweep: ``scene`` calibrated alone from zero, or (None) every scene at once.
    Deterministic (no randomness), so it gives the same bits in any process."""
    if scene is None:
        run = pipeline.calibrate(prep)
        weight: dict[str, float] = {}
        for d in run.observability.unobservable:
            for n, c in d.components.items():
                weight[n] = max(weight.get(n, 0.0), abs(c))
        weak = frozenset(n for d in run.observability.weak for n, c in d.components.items()
                         if abs(c) >= UNOBSERVABLE_COMPONENT)
        return AllScenes(axis_estimates(prep.specs, run.offsets),
                         {a.name: float(s) for a, s in zip(run.posterior.axes, run.posterior.sigma)},
                         {a.name: a.prior_sigma for a in run.posterior.axes}, weight, weak,
                         tuple(d.text for d in run.observability.unobservable))
    sub = replace(prep, assoc=scene_subset(prep.assoc, scene), timings={})
    one = pipeline.calibrate(sub, redundancy=False)  # one scene may have fewer residuals than unknowns
    return SceneEstimates(axis_estimates(prep.specs, one.offsets),
                          dict(zip([a.name for a in one.posterior.axes], map(float, one.posterior.sigma))),
                          baseline.calibrate(prep.cfg, prep.tree, prep.data, sub.assoc, "trf").axis_values())


def spread(base: Loaded, pool: sweep.Pool | None = None, progress: sweep.Progress | None = None) -> SpreadResult:
    """Exp. 2 (module doc); the solves (all scenes, and each scene alone) are independent tasks on ``pool``
    (default: this process), with identical results wherever they run."""
    prep = prepared(base, base.cfg)
    scenes = sorted({lm.scene for lm in prep.assoc.landmarks})
    tasks: list[int | None] = [None, *scenes]
    if pool is None:
        results = sweep.run(spread_task, tasks, prep, progress=progress, name="spread")
    else:
        results = pool.map(spread_task, tasks, prep, progress, name="spread")
    everything, per_scene = results[0], results[1:]
    assert isinstance(everything, AllScenes)
    each = [r for r in per_scene if isinstance(r, SceneEstimates)]
    names = [n for n in everything.sigma if not n.startswith("radius.")]
    sigma, prior, weight, weak = everything.sigma, everything.prior, everything.weight, everything.weak
    all_est = everything.estimates
    ours = [e.ours for e in each]
    scene_sigma = [e.sigma for e in each]
    thesis = [e.thesis for e in each]
    truth = base.truth.axis_values(prep.specs) if base.truth else {}
    bounds = axis_bounds(prep.specs)
    rows = []
    for n in names:
        x = [e[n] for e in ours]
        y = [e[n] for e in thesis]
        rows.append(SpreadRow(n, float(np.mean(x)), _std(x), float(np.median([e[n] for e in scene_sigma])),
                              float(np.mean(y)), _std(y), sum(at_bound(v, bounds[n]) for v in y), all_est[n],
                              float(sigma[n]), float(prior[n]), weight.get(n, 0.0) >= UNOBSERVABLE_COMPONENT,
                              weight.get(n, 0.0), n in weak, truth.get(n), tuple(x), tuple(y)))
    notes = ("per-scene calibrations start from zero with the config's priors (ours) or its bounds (thesis trf)",
             "std is the sample std (ddof 1) over the scenes; scene σ the median of the per-scene posterior "
             "sigmas: std ≈ scene σ means the spread is the noise the error bars already promise",
             "trf at bound: scenes whose thesis estimate sits on the configured bound (there the bound, not "
             "the data, limits the thesis's spread)",
             "unobservable: the axis has weight >= 0.3 in a null direction of the all-scenes data; there the "
             "prior decides the estimate, so a large per-scene spread is that gauge, not overfitting")
    return SpreadResult(str(base.cfg.source), tuple(prep.data.scenes[s].index for s in scenes), tuple(rows),
                        everything.unobservable, notes)


def spread_table(res: SpreadResult) -> Table:
    header = ["axis (mm | rad)", "mean", "std", "scene σ", "trf mean", "trf std", "trf at bound", "all scenes",
              "post. σ", "truth", "observable"]
    rows = []
    for r in res.rows:
        def f(v: float | None, signed: bool = True, axis: str = r.axis) -> str:
            text = fmt_axis(axis, v)
            return text if signed else text.lstrip("+")

        obs = (f"NO ({r.component:.2f})" if r.unobservable else "weak" if r.weak else "yes")
        rows.append([r.axis, f(r.mean), f(r.std, False), f(r.scene_sigma, False), f(r.thesis_mean),
                     f(r.thesis_std, False), f"{r.thesis_at_bound}/{len(r.per_scene_thesis)}", f(r.all_scenes),
                     f(r.posterior_sigma, False), f(r.truth), obs])
    return header, rows


def write_spread(res: SpreadResult, out: Path) -> None:
    export.write_yaml(out / "experiment.yaml", {
        "experiment": "spread across scenes (thesis Exp. 2)", "config": res.config, "scenes": list(res.scenes),
        "unobservable": list(res.unobservable), "notes": list(res.notes), "units": "m, rad",
        "rows": [asdict(r) for r in res.rows]})
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 0.32 * len(res.rows) + 1.5), squeeze=False)
    for ax, rot in zip(axes[0], (False, True)):
        mine = [r for r in res.rows if is_rotation(r.axis) == rot]
        k = 1.0 if rot else 1000.0
        for i, r in enumerate(mine):
            ax.scatter(np.array(r.per_scene) * k, np.full(len(r.per_scene), i + 0.12), s=10, c="tab:blue")
            ax.scatter(np.array(r.per_scene_thesis) * k, np.full(len(r.per_scene_thesis), i - 0.12), s=10,
                       c="tab:green", marker="x")
            ax.errorbar([r.all_scenes * k], [i], xerr=[2 * r.posterior_sigma * k], fmt="o", c="k", capsize=3)
            if r.truth is not None:
                ax.scatter([r.truth * k], [i], marker="*", s=60, c="tab:red", zorder=5)
        ax.set_yticks(range(len(mine)), [r.axis for r in mine], fontsize=7)
        for tick, r in zip(ax.get_yticklabels(), mine):
            if r.unobservable:
                tick.set_color("tab:red")
        ax.set_xlabel("rad" if rot else "mm")
    fig.suptitle("per scene: ours (blue •), thesis trf (green ×); all scenes ±2σ (black); truth (red ★); "
                 "red labels: unobservable", fontsize=9)
    save_figure(fig, out / "spread.png")
    write_readme(out, "Exp. 2: spread of per-scene calibrations",
                 f"Config: `{res.config}`; {len(res.scenes)} scenes, each calibrated alone from zero, by us (mean, "
                 "std, scene σ) and by the thesis's trf; 'all scenes' and 'post. σ': our solve on every scene at "
                 "once; 'observable: NO (w)': in an unobservable direction with weight w. Translations in mm, "
                 "angles in rad. `spread.png` shows every scene's estimate.", spread_table(res), res.notes,
                 "Unobservable directions of the all-scenes data:\n" + (bullets(res.unobservable) or "* none\n")
                 + "\n")
