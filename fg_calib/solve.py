"""Nonlinear least squares on the built graph: Levenberg–Marquardt, Dogleg or Gauss–Newton.

Iterations are stepped here (not ``optimize()``) so progress can be shown and the status is ours.
Robust kernels live in the noise models (graph/build.py); GTSAM's GNC cannot clone CustomFactors.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, field
from typing import Any

import gtsam
import numpy as np

from fg_calib.config import SolverConfig
from fg_calib.errors import SolveError

# relative decrease of the error in one iteration below which the fit counts as settled: the set of
# down-weighted views no longer changes much, and the kernel's curvature describes the loss near the
# estimate (with curvature from the start, LM rejected the first steps on the demo)
SETTLED_DECREASE = 1e-2

# (values, jacobians) -> the window around one graph.linearize(values) (jacobians) or graph.error(values) in
# which the graph's factors may share one evaluation (graph.build.Problem.prepare); it must not change numbers
Prepare = Callable[[gtsam.Values, bool], AbstractContextManager[object]]


def _no_prepare(values: gtsam.Values, jacobians: bool) -> AbstractContextManager[object]:
    return nullcontext()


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


class LevenbergMarquardt:
    """GTSAM 4.3's LevenbergMarquardtOptimizer with its default parameters (λ₀ = LAMBDA_INITIAL, fixed
    factor 10, λ ≤ 1e5, model fidelity > 1e-3, uniform damping, COLAMD, multifrontal Cholesky), stepped
    from Python with GTSAM's own linearisation, elimination and retraction. Its steps are GTSAM's: the
    damped system is built as ``LevenbergMarquardtState::buildDampedSystem`` does (an isotropic prior
    of σ = 1/√λ per variable, in key order) and the acceptance test is ``tryLambda``'s. Why not
    GTSAM's ``iterate()``: with Python factors it costs several times its parts on large graphs
    (4x at 10^4 views: 5.2 s against 1.2 s for linearise + solve + error, bench/scaling.py)."""

    FACTOR = 10.0
    UPPER = 1e5
    MIN_FIDELITY = 1e-3

    def __init__(self, graph: gtsam.NonlinearFactorGraph, initial: gtsam.Values, lambda_initial: float,
                 prepare: Prepare = _no_prepare) -> None:
        self.graph = graph
        self.prepare = prepare
        self.current = gtsam.Values(initial)
        with prepare(self.current, False):
            self.current_error = graph.error(self.current)
        self.damping = lambda_initial
        self.ordering = graph.orderingCOLAMD()
        zero = initial.zeroVectors()
        self.dims = [(k, len(zero.at(k))) for k in sorted(initial.keys())]

    def values(self) -> gtsam.Values:
        return self.current

    def error(self) -> float:
        return self.current_error

    def lambda_(self) -> float:
        return self.damping

    def iterate(self) -> None:
        with self.prepare(self.current, True):
            linear = self.graph.linearize(self.current)
        zero = self.current.zeroVectors()
        while True:
            damped = gtsam.GaussianFactorGraph()
            damped.push_back(linear)
            sigma = 1.0 / np.sqrt(self.damping)
            prior = {dim: (np.eye(dim), np.zeros(dim), gtsam.noiseModel.Isotropic.Sigma(dim, sigma))
                     for dim in {d for _, d in self.dims}}  # one noise model per dimension, as GTSAM's cache
            for key, dim in self.dims:
                damped.add(gtsam.JacobianFactor(key, *prior[dim]))
            success = stop = False
            try:
                delta = damped.optimize(self.ordering)
            except RuntimeError:  # an indeterminate system: more damping
                delta = None
            if delta is not None:
                old_linear = linear.error(zero)
                linear_change = old_linear - linear.error(delta)
                if linear_change >= 0:
                    new_values = self.current.retract(delta)
                    with self.prepare(new_values, False):
                        new_error = self.graph.error(new_values)
                    if linear_change > np.finfo(float).eps * old_linear:
                        success = (self.current_error - new_error) / linear_change > self.MIN_FIDELITY
                    else:
                        stop = True  # the linear model predicts no decrease: not worth more damping
            if success:
                self.current, self.current_error = new_values, new_error
                self.damping = max(0.0, self.damping / self.FACTOR)
                return
            if stop:
                return
            self.damping *= self.FACTOR
            if self.damping >= self.UPPER:
                return  # no decrease at the largest damping


LAMBDA_INITIAL = 1e-3


def _optimizer(graph: gtsam.NonlinearFactorGraph, initial: gtsam.Values, cfg: SolverConfig,
               prepare: Prepare = _no_prepare):
    if cfg.method == "levenberg_marquardt":
        return LevenbergMarquardt(graph, initial, LAMBDA_INITIAL, prepare)
    if cfg.method == "dogleg":
        return gtsam.DoglegOptimizer(graph, initial, gtsam.DoglegParams())
    return gtsam.GaussNewtonOptimizer(graph, initial, gtsam.GaussNewtonParams())


def solve(graph: gtsam.NonlinearFactorGraph, initial: gtsam.Values, cfg: SolverConfig,
          progress: Callable[[int, float], None] | None = None,
          settled: Callable[[bool], None] | None = None, prepare: Prepare | None = None) -> SolveResult:
    """Iterate until the relative decrease of the error is below ``cfg.relative_tolerance`` or no
    variable moves by more than ``cfg.step_tolerance`` (m or rad) in an iteration.

    The step rule matters with robust kernels: their weights are re-computed at every linearisation,
    so the error creeps down linearly long after the estimate has stopped changing.
    ``settled(True)`` is called once the relative decrease of an iteration first falls below
    SETTLED_DECREASE, ``settled(False)`` on return (the graph's switch to the curvature-corrected
    robust linearisation, graph.build.Problem.curvature; used only with ``cfg.robust_curvature``).
    ``prepare`` (graph.build.Problem.prepare): the window around the solver's own linearisations and error
    evaluations in which the graph's segment factors share one evaluation (Levenberg–Marquardt only; the
    same numbers, faster).
    """
    start = time.perf_counter()
    switched = False
    try:
        opt = _optimizer(graph, initial, cfg, prepare or _no_prepare)
        if isinstance(opt, LevenbergMarquardt):
            err0 = current = opt.error()  # it has just evaluated the graph at (a copy of) initial
        else:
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
            if (settled is not None and cfg.robust_curvature and not switched
                    and current - new < SETTLED_DECREASE * current):
                switched = True
                settled(True)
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
    finally:
        if switched and settled is not None:
            settled(False)
    return SolveResult(status, cfg.method, it, float(err0), float(current), time.perf_counter() - start,
                       opt.values())
