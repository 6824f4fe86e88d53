"""Exp. 1 (solvers): our LM / Dogleg / Gauss-Newton next to the thesis's scipy trf / dogbox / lm
(baseline.py) × surface offsets; cross-camera distance after, time, bounds hit, simulated grasp success."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np

from fg_calib import baseline, export, pipeline, sweep
from fg_calib.association import cross_camera_distances
from fg_calib.experiment.common import (
    NO_TRUTH_NOTE,
    Loaded,
    Truth,
    axis_bounds,
    axis_estimates,
    bounds_state,
    grasp_success,
    largest,
    prepared,
    with_offset,
)
from fg_calib.experiment.output import Record, Table, mm, plot_only, pyplot, save_figure, with_grasp, write_readme
from fg_calib.robot import NO_OFFSETS, Offsets
from fg_calib.solve import SolveError

OUR_METHODS: dict[str, Literal["levenberg_marquardt", "dogleg", "gauss_newton"]] = {
    "LM": "levenberg_marquardt", "Dogleg": "dogleg", "GN": "gauss_newton"}


@dataclass(frozen=True)
class SolverRow(Record):
    solver: str  # LM | Dogleg | GN (ours) | trf | dogbox | lm (the thesis's)
    formulation: str  # factor graph | thesis (scipy)
    offset: float  # m
    landmarks: int
    median_before: float  # m, cross-camera distance (the row's own surface offset)
    mean_before: float
    median_after: float
    mean_after: float
    time_s: float  # the solve alone (ours: the GTSAM iterations; thesis: least_squares)
    evaluations: int  # iterations (ours) or residual evaluations nfev (scipy)
    status: str
    bounds: str  # inside | at bound | beyond
    bound_axes: tuple[str, ...]
    largest_translation: float  # m, max |estimate| over translation axes
    largest_rotation: float  # rad, over rotation axes and angle offsets
    grasp_before: float | None
    grasp_after: float | None
    estimates: dict[str, float]
    after: tuple[float, ...] = plot_only()  # per landmark


@dataclass(frozen=True)
class SolversResult:
    config: str
    offsets: tuple[float, ...]
    rows: tuple[SolverRow, ...]
    before: dict[float, tuple[float, ...]]  # offset -> per-landmark distance before (plot)
    truth: str | None
    notes: tuple[str, ...]


def _row(solver: str, formulation: str, offset: float, prep: pipeline.Prepared, truth: Truth | None,
         before: np.ndarray, offsets: Offsets | None, time_s: float, evaluations: int, status: str,
         values: Mapping[str, float]) -> SolverRow:
    radius = {lm.label: offset for lm in prep.assoc.landmarks}
    after = (cross_camera_distances(prep.data, prep.assoc, prep.tree, offsets, radius) if offsets is not None
             else np.full(len(before), np.nan))
    state, axes = bounds_state(values, axis_bounds(prep.specs)) if values else ("—", ())
    lt, lr = largest(values)
    g0 = grasp_success(prep, truth, NO_OFFSETS, radius)
    g1 = grasp_success(prep, truth, offsets, radius) if offsets is not None else None
    return SolverRow(solver, formulation, offset, len(prep.assoc.landmarks), float(np.median(before)),
                     float(np.mean(before)), float(np.median(after)), float(np.mean(after)), time_s, evaluations,
                     status, state, axes, lt, lr, g0, g1, dict(values), tuple(map(float, after)))


def offset_rows(base: Loaded, off: float) -> tuple[tuple[float, ...], list[SolverRow]]:
    """One surface offset (a sweep task): the per-landmark distances before, and every solver's row."""
    rows: list[SolverRow] = []
    cfg0 = with_offset(base.cfg, off)
    prep = prepared(base, cfg0)
    radius = {lm.label: off for lm in prep.assoc.landmarks}
    before = cross_camera_distances(prep.data, prep.assoc, prep.tree, NO_OFFSETS, radius)
    for name, method in OUR_METHODS.items():
        p = replace(prep, cfg=replace(cfg0, solver=replace(cfg0.solver, method=method)))
        try:
            run = pipeline.calibrate(p)
        except SolveError as err:
            rows.append(_row(name, "factor graph", off, p, base.truth, before, None, float("nan"), 0,
                             f"failed: {' '.join(str(err).split())[:80]}", {}))
            continue
        # refined intrinsics (a pixel camera's intrinsics.free): the rays of the calibration, not the recorded ones
        solved = replace(p, data=pipeline.solved_data(p.data, run.problem, run.solution.values))
        rows.append(_row(name, "factor graph", off, solved, base.truth, before, run.offsets, run.solution.time_s,
                         run.solution.iterations, run.solution.status, axis_estimates(p.specs, run.offsets)))
    for scipy_method in baseline.METHODS:
        res = baseline.calibrate(cfg0, prep.tree, prep.data, prep.assoc, scipy_method, radius)
        status = "converged" if res.success else ("max_nfev" if res.status == 0 else res.message)
        rows.append(_row(scipy_method, "thesis (scipy)", off, prep, base.truth, before,
                         res.offsets if res.status != -2 else None, res.time_s, res.nfev, status,
                         res.axis_values() if res.status != -2 else {}))
    return tuple(map(float, before)), rows


def solvers(base: Loaded, offsets: Sequence[float], pool: sweep.Pool | None = None,
            progress: sweep.Progress | None = None) -> SolversResult:
    """Exp. 1 (module doc); each surface offset is a task on ``pool`` (default: this process). The numbers
    are the same wherever they run; ``time_s`` is each solve's own time, measured where it ran."""
    tasks = list(offsets)
    if pool is None:
        per_offset = sweep.run(offset_rows, tasks, base, progress=progress, name="solvers")
    else:
        per_offset = pool.map(offset_rows, tasks, base, progress, name="solvers")
    rows = [r for _, mine in per_offset for r in mine]
    before_all = {off: before for off, (before, _) in zip(tasks, per_offset)}
    notes = ["each row uses one surface offset for every class (the thesis's setup), also in its distances",
             "time_s is the solve alone: our GTSAM iterations (not the covariance), or scipy's least_squares",
             "evaluations: iterations for ours, residual evaluations (nfev, 2-point Jacobians) for scipy",
             "bounds: the config's priors bounds; lm (unbounded) can leave them; ours have a soft barrier"]
    if base.truth is None:
        notes.append(NO_TRUTH_NOTE)
    return SolversResult(str(base.cfg.source), tuple(offsets), tuple(rows), before_all, base.truth_path,
                         tuple(notes))


def solver_table(res: SolversResult, full: bool = False) -> Table:
    """``full``: with the axes at/beyond the bounds named (README); the console table stays narrow."""
    header = ["solver", "offset mm", "before", "after", "mean after", "time s", "evals", "status", "bounds",
              "max|t| mm", "max|rot|"]
    rows = []
    for r in res.rows:
        bounds = r.bounds if not r.bound_axes else (
            f"{r.bounds}: {', '.join(r.bound_axes)}" if full else f"{r.bounds} ({len(r.bound_axes)})")
        rows.append([f"{'ours' if r.formulation == 'factor graph' else 'thesis'} {r.solver}", f"{r.offset * 1000:g}",
                     mm(r.median_before), mm(r.median_after), mm(r.mean_after), f"{r.time_s:.3f}",
                     str(r.evaluations), "ok" if r.status == "converged" else r.status, bounds,
                     f"{r.largest_translation * 1000:.1f}", f"{r.largest_rotation:.3f}"])
    return with_grasp(res.truth, header, rows, res.rows)


def write_solvers(res: SolversResult, out: Path) -> None:
    export.write_yaml(out / "experiment.yaml", {
        "experiment": "solvers (thesis Exp. 1)", "config": res.config, "offsets": list(res.offsets),
        "truth": res.truth, "units": "m, rad, s; distances per landmark between the cameras' estimates",
        "notes": list(res.notes), "rows": [r.as_dict() for r in res.rows]})
    plt = pyplot()
    fig, axes = plt.subplots(1, len(res.offsets), figsize=(3.6 * len(res.offsets), 3.6), sharey=True, squeeze=False)
    for ax, off in zip(axes[0], res.offsets):
        mine = [r for r in res.rows if r.offset == off]
        data = [np.array(res.before[off]) * 1000] + [np.array(r.after) * 1000 for r in mine]
        labels = ["before"] + [r.solver for r in mine]
        colors = ["#f4a582"] + ["#92c5de" if r.formulation == "factor graph" else "#a6dba0" for r in mine]
        bp = ax.boxplot(data, patch_artist=True)
        for patch, c in zip(bp["boxes"], colors):
            patch.set_facecolor(c)
        ax.set_xticks(range(1, len(labels) + 1), labels, rotation=45, fontsize=8)
        ax.set_title(f"offset {off * 1000:g} mm", fontsize=9)
    axes[0][0].set_ylabel("cross-camera distance (mm)")
    fig.suptitle("before (orange), ours (blue), thesis scipy (green)", fontsize=9)
    save_figure(fig, out / "solvers.png")
    write_readme(out, "Exp. 1: solvers × surface offsets",
                 f"Config: `{res.config}`. Cross-camera distances in mm (median before/after, mean after, over "
                 "landmarks); `solvers.png` has the boxplots.", solver_table(res, full=True), res.notes)
