"""Keep-covariance mode (``--keep-covariance``): the earlier posterior as one joint Gaussian prior over
every parameter, the ``--free`` joints excepted (see the package doc)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np
import scipy.linalg

from fg_calib import pipeline
from fg_calib.graph import ParamSpec, Problem
from fg_calib.graph.params import axis_names, barrier_factor, prior_factor
from fg_calib.graph.priors import PriorError, gaussian_prior_factor
from fg_calib.recalibrate.session import Parent, RecalibrationError, Session, specs_of
from fg_calib.results import Recalibration


def _local_jacobian(spec: ParamSpec, parent: Parent) -> np.ndarray:
    """∂(free-axis local coordinates)/∂(free tangent) at the parent's estimate."""
    if spec.kind != "origin":
        return np.eye(1)
    xi = spec.logmap_of(parent.offsets.origin[spec.joint])
    return spec.local_derivative(xi)[:, spec.tangent]


def recalibrate_keep_covariance(session: Session, freed: Sequence[str] = (),
                                progress: Callable[[int, float], None] | None = None) -> pipeline.RunResult:
    """The parent's posterior as one joint prior over all parameters (``freed`` joints excepted)."""
    parent = session.parent
    reset = specs_of(session.specs, freed)
    kept = [s for s in session.specs if s not in reset]
    mean = np.concatenate([parent.locals[s.name] for s in kept]) if kept else np.zeros(0)
    # the earlier covariance is in the tangent space at its estimate (Δ·Exp(ε)); the prior is in local
    # coordinates l = Logmap(Δ): Σ_l = J Σ_ε Jᵀ with J = ∂l/∂ε (needed: near-null directions with large
    # sigma would otherwise leak into the well-determined ones)
    # The earlier covariance was scaled by max(1, its variance factor); the prior uses it unscaled (the
    # earlier information in noise-model units), and the new result is scaled by the new variance
    # factor as usual, so the scaling is not applied twice (same data twice: sigma / sqrt(2) exactly).
    cov = parent.covariance(axis_names(kept)) / max(1.0, parent.variance_factor) if kept else np.zeros((0, 0))
    jac = scipy.linalg.block_diag(*[_local_jacobian(s, parent) for s in kept]) if kept else np.zeros((0, 0))
    cov = jac @ cov @ jac.T
    try:
        joint = gaussian_prior_factor(kept, mean, cov) if kept else None
    except PriorError as err:
        raise RecalibrationError(f"{parent.dir}/calibration.yaml: covariance: {err}: it cannot serve as a "
                                 "prior (rerun without --keep-covariance)") from err

    def hook(problem: Problem) -> Problem:
        problem.replace_parameter_priors([*(barrier_factor(s) for s in problem.specs),
                                          *(prior_factor(s, parent.locals[s.name]) for s in reset),
                                          *([joint] if joint is not None else [])])
        return problem

    prep = replace(session.prep, timings=dict(session.prep.timings))
    run = pipeline.calibrate(prep, initial_locals=parent.locals, progress=progress, problem_hook=hook)
    return replace(run, recalibration=Recalibration("keep_covariance", tuple(freed), parent.reference()))

