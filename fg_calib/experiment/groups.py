"""Exp. 3 (groups): cross-camera distance per pose group (the bags' ``group`` tags) before/after one
calibration on all scenes, with the simulated grasp success per group."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fg_calib import export, pipeline
from fg_calib.experiment.common import GRASP_TOLERANCE, NO_TRUTH_NOTE, Loaded, grasp_success, prepared
from fg_calib.experiment.output import Record, Table, mm, plot_only, pyplot, save_figure, with_grasp, write_readme
from fg_calib.robot import NO_OFFSETS


@dataclass(frozen=True)
class GroupRow(Record):
    group: str
    scenes: int
    landmarks: int
    median_before: float
    iqr_before: tuple[float, float]  # 25th, 75th percentile
    median_after: float
    iqr_after: tuple[float, float]
    grasp_before: float | None
    grasp_after: float | None
    before: tuple[float, ...] = plot_only()  # per landmark
    after: tuple[float, ...] = plot_only()


@dataclass(frozen=True)
class GroupsResult:
    config: str
    rows: tuple[GroupRow, ...]
    median_before: float
    median_after: float
    truth: str | None
    notes: tuple[str, ...]


def _iqr(x: np.ndarray) -> tuple[float, float]:
    return float(np.percentile(x, 25)), float(np.percentile(x, 75))


def groups(base: Loaded) -> GroupsResult:
    prep = prepared(base, base.cfg)
    run = pipeline.calibrate(prep)
    prep = run.prepared  # without the views the solve rejected (cross_before/after are per its landmarks)
    scene_group = [prep.data.scenes[lm.scene].group or "(none)" for lm in prep.assoc.landmarks]
    rows = []
    for g in sorted(set(scene_group)):
        m = np.array([x == g for x in scene_group])
        b, a = run.cross_before[m], run.cross_after[m]
        rows.append(GroupRow(
            g, len({lm.scene for lm, x in zip(prep.assoc.landmarks, m) if x}), int(m.sum()), float(np.median(b)),
            _iqr(b), float(np.median(a)), _iqr(a),
            grasp_success(prep, base.truth, NO_OFFSETS, pipeline.radii_from(run.problem, run.problem.initial), m),
            grasp_success(prep, base.truth, run.offsets, run.radii, m), tuple(map(float, b)), tuple(map(float, a))))
    notes = ["one calibration on all scenes (the config as it is); groups are the bags' 'group' tags"]
    if base.truth is None:
        notes.append(NO_TRUTH_NOTE)
    else:
        notes.append(f"grasp: the mean of the cameras' centres within {GRASP_TOLERANCE * 100:g} cm of the true "
                     "centre (before: nominal model; after: calibrated model and radii)")
    return GroupsResult(str(base.cfg.source), tuple(rows), float(np.median(run.cross_before)),
                        float(np.median(run.cross_after)), base.truth_path, tuple(notes))


def groups_table(res: GroupsResult) -> Table:
    header = ["group", "scenes", "landmarks", "median before", "IQR before", "median after", "IQR after"]
    rows = [[r.group, str(r.scenes), str(r.landmarks), mm(r.median_before),
             f"{mm(r.iqr_before[0])}–{mm(r.iqr_before[1])}", mm(r.median_after),
             f"{mm(r.iqr_after[0])}–{mm(r.iqr_after[1])}"] for r in res.rows]
    return with_grasp(res.truth, header, rows, res.rows)


def write_groups(res: GroupsResult, out: Path) -> None:
    export.write_yaml(out / "experiment.yaml", {
        "experiment": "pose groups (thesis Exp. 3)", "config": res.config, "truth": res.truth,
        "median_before": res.median_before, "median_after": res.median_after, "units": "m",
        "notes": list(res.notes), "rows": [r.as_dict() for r in res.rows]})
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(max(4.0, 1.2 * len(res.rows) + 2), 3.6))
    pos = np.arange(len(res.rows))
    ax.boxplot([np.array(r.before) * 1000 for r in res.rows], positions=pos - 0.18, widths=0.3, patch_artist=True,
               boxprops={"facecolor": "#f4a582"})
    ax.boxplot([np.array(r.after) * 1000 for r in res.rows], positions=pos + 0.18, widths=0.3, patch_artist=True,
               boxprops={"facecolor": "#92c5de"})
    ax.set_xticks(pos, [r.group for r in res.rows])
    ax.set_ylabel("cross-camera distance (mm)")
    ax.set_title("per pose group: before (orange) / after (blue)", fontsize=9)
    save_figure(fig, out / "groups.png")
    write_readme(out, "Exp. 3: cross-camera distance per pose group",
                 f"Config: `{res.config}`. Distances in mm; all scenes: median {mm(res.median_before)} → "
                 f"{mm(res.median_after)}. `groups.png` has the boxplots.", groups_table(res), res.notes)
