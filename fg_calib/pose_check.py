"""Held-out check of 6-DOF pose observations (docs/model.md, "Pose observations"): k-fold cross-validation
over the pose views, in a stated fold layout.

The run's self-check (selfcheck.py) holds out whole scenes and compares the cameras' estimates of an
object; a stand camera measuring a target on a positioner has one camera and, often, one scene. Here the
unit is the pose view (a sample of a plain file, a still segment of a bag), in dataset order (stamp order;
a plain file's samples in stamp order): fold f holds out

* ``interleaved``: the views with index mod k = f (neighbouring samples land in different folds);
* ``blocks``: the f-th of k contiguous blocks (index·k // n = f: blocks of n/k, rounded), which also tests
  extrapolation to a stretch of the recording the calibration never saw.

The folds (heldout.fold_of), the training set and its calibration are heldout.py's, shared with the run's
self-check of fixed and attached landmarks (selfcheck.check_targets, which holds out scenes, or still
segments interleaved when the recording is one scene). Each fold is calibrated on the other views with the
run's own build and solve stages (warm-started at the nominal model like the run), and predicts its held-out poses: the
position and orientation differences of measured vs predicted camera_T_target, per view.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from fg_calib import analysis
from fg_calib.errors import DataError
from fg_calib.graph import build_problem
from fg_calib.heldout import FOLD_LAYOUTS, FoldLayout, calibrate, fold_of, without
from fg_calib.results import Prepared

__all__ = ["FOLD_LAYOUTS", "FoldLayout", "PoseCheck", "block", "cross_validate", "fold_of", "in_sample"]


@dataclass(frozen=True)
class PoseCheck:
    """Per pose view (in ``views`` order: indices into Dataset.views), held out by its fold."""

    layout: FoldLayout
    k: int
    views: np.ndarray  # (n,) view indices
    fold: np.ndarray  # (n,)
    position: np.ndarray  # (n,) m, held-out position difference
    orientation: np.ndarray  # (n,) rad, held-out orientation difference
    time_s: float

    @property
    def mean_position(self) -> float:
        return float(np.mean(self.position))

    @property
    def mean_orientation(self) -> float:
        return float(np.mean(self.orientation))


def in_sample(prep: Prepared) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pose views fitted all at once: (view indices, position differences m, orientation rad), in
    view order."""
    problem, result = calibrate(prep, prep.assoc)
    return _differences(prep, problem, result.values)


def _differences(prep: Prepared, problem, values) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    index, pos, ang = analysis.pose_residuals(problem, values)
    views = np.array([problem.target_observations[i][1] for i in index], dtype=int)
    order = np.argsort(views, kind="stable")
    return views[order], pos[order], ang[order]


def cross_validate(prep: Prepared, layout: FoldLayout, k: int = 5) -> PoseCheck:
    """k-fold cross-validation of the pose views of ``prep`` (module docstring). Views of other kinds stay in
    every fold's calibration."""
    t0 = time.perf_counter()
    full = build_problem(prep.cfg, prep.tree, prep.data, prep.assoc, prep.specs)
    posed = sorted({v for _, v in full.target_observations if prep.data.views[v].kind == "pose"})
    if len(posed) < k:
        raise DataError(f"--pose-folds: {len(posed)} pose view(s) cannot be split into {k} folds: the held-out "
                        "check of pose observations needs cameras with observation: pose and at least one view "
                        "per fold")
    fold = fold_of(len(posed), k, layout)
    fold_by_view = dict(zip(posed, fold.tolist()))
    position = np.full(len(posed), np.nan)
    orientation = np.full(len(posed), np.nan)
    where = {v: i for i, v in enumerate(posed)}
    for f in range(k):
        held = {v for v, g in fold_by_view.items() if g == f}
        _, result = calibrate(prep, without(prep.assoc, views=held))
        views, pos, ang = _differences(prep, full, result.values)
        for v, p, a in zip(views.tolist(), pos, ang):
            if v in held:
                position[where[v]], orientation[where[v]] = p, a
    return PoseCheck(layout, k, np.array(posed, dtype=int), fold, position, orientation, time.perf_counter() - t0)


def block(check: PoseCheck) -> dict[str, Any]:
    """calibration.yaml's ``pose_check``: the layout, and the held-out differences' statistics (mm, deg)."""
    return {"layout": check.layout, "folds": check.k, "views": int(len(check.views)),
            "position_mm": vars(analysis.Stats.of(check.position * 1000.0)),
            "orientation_deg": vars(analysis.Stats.of(np.degrees(check.orientation))),
            "time_s": check.time_s}
