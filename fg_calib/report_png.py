"""The report's PNG figures' numbers from a run (pngplot draws them, in a worker process).

``early(run)`` are the figures that need only the calibration, handed to the worker before the
self-check runs (cli.cmd_run); ``late(run, doc)`` the rest once calibration.yaml's document exists (the
two boxplots show the held-out distances). result_folder writes the PNGs into its staging folder, so a
result is committed with its PNGs or not at all (docs/outputs.md).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from fg_calib import calibration_file, report
from fg_calib.pngplot import Boxes, FigureData, Palette, Scene3d, Series

if TYPE_CHECKING:
    from fg_calib.results import RunResult

PALETTE = Palette(*(Series(s.label, s.colour) for s in (report.BEFORE, report.AFTER, report.HELD_OUT)))


def boxes(run: RunResult, doc: dict[str, Any], by: str) -> Boxes:
    groups, index, names = report.landmark_groups(run, by)
    held = {n: v * 1000 if isinstance(v, np.ndarray) else (v[0] * 1000, None if v[1] is None else v[1] * 1000)
            for n, v in report.held_out_groups(run, doc, groups, index, by).items()}
    return Boxes(by, names, [run.cross_before[groups[n]] * 1000 for n in names],
                 [run.cross_after[groups[n]] * 1000 for n in names], held)


def scene3d(run: RunResult) -> Scene3d:
    cams = [(name, poses, chains, list(axes)) for _, name, poses, chains, axes in report.camera_paths(run)]
    return Scene3d(run.problem.landmark_positions(run.solution.values), cams, run.prepared.tree.base_frame)


def early(run: RunResult) -> FigureData:
    """The figures that need the calibration only (not the self-check, nor calibration.yaml's hashes)."""
    doc = {"parameters": calibration_file.parameter_table(run),
           "unobservable": [d.as_dict() for d in run.observability.unobservable]}
    names, cov = [a.name for a in run.posterior.axes], run.posterior.covariance
    every: dict[str, Any] = {"residuals.png": lambda: (run.residual_before * 1000, run.residual_after * 1000),
                             "estimates.png": lambda: calibration_file.axis_rows(doc),
                             "correlation.png": lambda: (names, calibration_file.correlation(cov)),
                             "scene3d.png": lambda: scene3d(run)}
    return FigureData(PALETTE, {n: f() for n, f in every.items() if report.drawn(run, n)})


def late(run: RunResult, doc: dict[str, Any], done: frozenset[str] = frozenset()) -> FigureData:
    """The figures not drawn yet (``done``), from the finished run and its calibration.yaml document."""
    every: dict[str, Any] = {
        "cross_camera_per_scene.png": lambda: boxes(run, doc, "scene"),
        "cross_camera_per_group.png": lambda: boxes(run, doc, "group"),
        "residuals.png": lambda: (run.residual_before * 1000, run.residual_after * 1000),
        "estimates.png": lambda: calibration_file.axis_rows(doc),
        "correlation.png": lambda: report.correlation_matrix(doc),
        "scene3d.png": lambda: scene3d(run)}
    for b in report.target_boxes(run, doc):
        every[report.TARGET_FIGURE.format(b.measure) + ".png"] = (
            lambda b=b: Boxes("scene", b.names, b.before, b.after, b.held, b.ylabel, b.title))
    return FigureData(PALETTE, {n: f() for n, f in every.items() if n not in done and report.drawn(run, n)})
