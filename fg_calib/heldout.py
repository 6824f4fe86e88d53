"""Held-out prediction of the fixed and attached landmarks' observations: what the run's self-check of
such targets (selfcheck.check_targets: folds of scenes, or of views for a rig recorded as one scene) and
``run --pose-folds`` (pose_check.py: folds of pose views in a stated layout) have in common.

* the folds: :func:`fold_of` deals n items in order into k folds, ``interleaved`` (item i → fold i mod k:
  neighbouring items, often the same setup recorded one after another, land in different folds) or in
  ``blocks`` (the f-th of k contiguous stretches, which also tests extrapolation along the recording);
* the training set: :func:`without` is the run's association without some target views and without
  whole scenes (their free landmarks and targets too);
* the calibration on it: :func:`calibrate` builds and solves it with the run's own build and solve stages
  (graph.build_problem, solve.solve), a fixed landmark's variable re-estimated from the training views
  alone, as a real re-use of the calibration would have it;
* the prediction: :func:`errors` evaluates the *full* problem's target observations at a fold's solution
  (a fixed landmark no training view saw keeps its nominal pose): per observation and measure, the
  error in the measure's unit (analysis.MEASURES), and :func:`expected` what it should be if the model is
  right.

After the pipeline in the stage order; before selfcheck and pose_check, which use it.
"""

from __future__ import annotations

from collections.abc import Mapping, Set
from dataclasses import replace
from typing import Literal

import numpy as np

from fg_calib import analysis
from fg_calib.association import Association
from fg_calib.graph import Problem, Values, build_problem
from fg_calib.results import Prepared
from fg_calib.solve import SolveResult, solve

FoldLayout = Literal["interleaved", "blocks"]
FOLD_LAYOUTS: tuple[FoldLayout, ...] = ("interleaved", "blocks")


def fold_of(n: int, k: int, layout: FoldLayout = "interleaved") -> np.ndarray:
    """The fold of each of ``n`` items in order (module docstring)."""
    index = np.arange(n)
    if layout == "interleaved":
        return index % k
    return index * k // max(n, 1)


def without(assoc: Association, views: Set[int] = frozenset(), scenes: Set[int] = frozenset()) -> Association:
    """``assoc`` without the target views ``views`` and without everything of the scenes ``scenes`` (a target
    point left with no view is dropped)."""
    targets = [replace(t, views=kept) for t in assoc.targets
               if t.scene not in scenes and (kept := tuple(v for v in t.views if v not in views))]
    return replace(assoc, landmarks=[lm for lm in assoc.landmarks if lm.scene not in scenes], targets=targets)


def calibrate(prep: Prepared, assoc: Association,
              initial_locals: Mapping[str, np.ndarray] | None = None) -> tuple[Problem, SolveResult]:
    """The run's graph on ``assoc`` (the configured parameters, priors, noise, kernel, solver), solved from
    ``initial_locals`` (default: the nominal model, as the run starts)."""
    problem = build_problem(prep.cfg, prep.tree, prep.data, assoc, prep.specs, initial_locals=initial_locals)
    return problem, solve(problem.graph, problem.initial, prep.cfg.solver, None, problem.settled, problem.prepare)


def errors(full: Problem, values: Values) -> dict[str, np.ndarray]:
    """analysis.target_errors of ``full``'s target observations at ``values``, which may lack a fixed landmark
    (no training view saw it): it is taken at ``full``'s initial (nominal) value."""
    return analysis.target_errors(full, full.completed(values))


def expected(full: Problem, values: Values, inflation: float) -> dict[str, float]:
    """Per measure, the RMS error a held-out observation should have if the model is right: √mean of the trace
    of noise covariance + J·Σ·Jᵀ over that measure's rows (analysis.prediction_covariances; the parameter part
    × ``inflation``: a fold calibrates on less data), in the measure's unit."""
    noise, params = analysis.prediction_covariances(full, values)
    kinds = [analysis.measurement_kind(o) for o in full.targets]
    out: dict[str, float] = {}
    for m in analysis.measures_of(full):
        tr = [float(np.trace((n + inflation * p)[m.rows, m.rows])) for n, p, k in zip(noise, params, kinds)
              if k == m.kind]
        out[m.name] = float(np.sqrt(np.mean(tr))) * analysis.SCALE[m.unit] if tr else float("nan")
    return out
