"""Nonlinear least squares on the built graph: Levenberg–Marquardt, Dogleg or Gauss–Newton.

Iterations are stepped here (not ``optimize()``) so progress can be shown and the status is ours.
Robust kernels live in the noise models (graph/build.py); GTSAM's GNC cannot clone CustomFactors.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gtsam
import numpy as np

from fg_calib.config import SolverConfig
from fg_calib.errors import SolveError


@dataclass(frozen=True)
class SolveResult:
    status: str  # converged | max_iterations
    method: str
    iterations: int
    initial_error: float  # GTSAM graph error (0.5 · Σ whitened², robust-weighted)
    final_error: float
    time_s: float
    values: gtsam.Values
    details: dict[str, Any] = field(default_factory=dict)  # solver-specific extras for calibration.yaml


def _optimizer(graph: gtsam.NonlinearFactorGraph, initial: gtsam.Values, cfg: SolverConfig):
    if cfg.method == "levenberg_marquardt":
        p = gtsam.LevenbergMarquardtParams()
        p.setlambdaInitial(1e-3)
        return gtsam.LevenbergMarquardtOptimizer(graph, initial, p)
    if cfg.method == "dogleg":
        return gtsam.DoglegOptimizer(graph, initial, gtsam.DoglegParams())
    return gtsam.GaussNewtonOptimizer(graph, initial, gtsam.GaussNewtonParams())


def solve(graph: gtsam.NonlinearFactorGraph, initial: gtsam.Values, cfg: SolverConfig,
          progress: Callable[[int, float], None] | None = None) -> SolveResult:
    """Iterate until the relative decrease of the error is below ``cfg.relative_tolerance`` or no
    variable moves by more than ``cfg.step_tolerance`` (m or rad) in an iteration.

    The step rule matters with robust kernels: their weights are re-computed at every linearisation,
    so the error creeps down linearly long after the estimate has stopped changing.
    """
    start = time.perf_counter()
    try:
        opt = _optimizer(graph, initial, cfg)
        err0 = current = graph.error(initial)
        status, it = "max_iterations", 0
        for it in range(1, cfg.max_iterations + 1):
            before = gtsam.Values(opt.values())  # a copy: values() refers to the optimizer's state
            opt.iterate()
            new = opt.error()
            if progress is not None:
                progress(it, new)
            step = float(np.max(np.abs(before.localCoordinates(opt.values()).vector()), initial=0.0))
            converged = (gtsam.checkConvergence(cfg.relative_tolerance, 1e-12, 1e-12, current, new)
                         or (new <= current and step < cfg.step_tolerance))
            current = new
            if converged:
                status = "converged"
                break
            if cfg.method == "levenberg_marquardt" and opt.lambda_() > 1e10:
                status = "converged"  # LM cannot find a decrease at any damping: a (local) minimum
                break
    except RuntimeError as err:
        if "Indeterminate" in str(err) or "indeterminant" in str(err).lower():
            raise SolveError(f"the {cfg.method} system is rank-deficient (GTSAM: {str(err).splitlines()[0]}): "
                             "some parameter is not determined by data or priors; use "
                             "solver.method: levenberg_marquardt or lock the parameters 'fgcalib inspect' "
                             "reports as unobservable") from err
        raise
    return SolveResult(status, cfg.method, it, float(err0), float(current), time.perf_counter() - start,
                       opt.values())
