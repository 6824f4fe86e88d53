"""A joint Gaussian prior over several calibration variables: an earlier posterior used as the prior.

``fgcalib recalibrate --keep-covariance`` replaces the per-parameter priors N(0, σ_prior) with one
factor over all parameter keys, residual ``W · (l(x) − μ)``: ``l`` stacks the free-axis coordinates
of every parameter (``ParamSpec.local``: Pose3 logmap components for origin offsets, δ for angle
offsets), ``μ`` the earlier estimate in those coordinates, and ``W`` a square root of the earlier
information (``Wᵀ W = Σ⁻¹``, here ``W = L⁻¹`` for the Cholesky factor ``Σ = L Lᵀ``). The locked axes
of origin offsets, which the replaced priors used to hold at zero, get rows ``l_locked / σ_locked``
in the same factor, so one factor does the whole job. The barriers stay separate.

Jacobian: for a Pose3 Δ = Exp(ξ) retracted on the right, ``∂Logmap(Δ·Exp(ε))/∂ε = LogmapDerivative(ξ)``;
its rows at the free (locked) tangent indices give the local coordinates' derivative
(``ParamSpec.local_derivative``). For an angle offset the derivative is 1.
"""

from __future__ import annotations

from collections.abc import Sequence

import gtsam
import numpy as np
import scipy.linalg

from fg_calib.errors import PriorError
from fg_calib.graph.params import LOCKED_SIGMA, ParamSpec


def sqrt_information(covariance: np.ndarray) -> np.ndarray:
    """W with Wᵀ W = Σ⁻¹ (W = L⁻¹, Σ = L Lᵀ); raises PriorError if Σ is not positive definite."""
    cov = np.asarray(covariance, dtype=np.float64)
    if cov.ndim != 2 or cov.shape[0] != cov.shape[1] or not np.all(np.isfinite(cov)):
        raise PriorError(f"expected a finite square covariance, got shape {cov.shape}")
    cov = 0.5 * (cov + cov.T)
    try:
        low = np.linalg.cholesky(cov)
    except np.linalg.LinAlgError as err:
        raise PriorError("the covariance is not positive definite") from err
    return scipy.linalg.solve_triangular(low, np.eye(len(cov)), lower=True)


def gaussian_prior_residual(specs: Sequence[ParamSpec], mean: np.ndarray, sqrt_info: np.ndarray,
                            values: gtsam.Values, want_jacobians: bool,
                            locked_sigma: float = LOCKED_SIGMA) -> tuple[np.ndarray, list[np.ndarray]]:
    """Residual [W (l − μ); l_locked / σ_locked] and its Jacobian block per spec (rows × spec.dim)."""
    n_free = sum(len(s.free) for s in specs)
    n_locked = sum(len(s.locked) for s in specs)
    local = np.zeros(n_free)
    locked = np.zeros(n_locked)
    dlocal: list[np.ndarray] = []  # per spec: d(free coords)/d(tangent), d(locked coords)/d(tangent)
    dlocked: list[np.ndarray] = []
    i = k = 0
    for s in specs:
        xi = s.logmap(values)
        local[i:i + len(s.free)] = xi[s.tangent]
        locked[k:k + len(s.locked)] = xi[s.locked]
        if want_jacobians:
            dlocal.append(s.local_derivative(xi))
            dlocked.append(s.local_derivative(xi, s.locked))
        i += len(s.free)
        k += len(s.locked)
    r = np.concatenate([sqrt_info @ (local - mean), locked / locked_sigma])
    if not want_jacobians:
        return r, []
    blocks = []
    i = k = 0
    for s, dl, dk in zip(specs, dlocal, dlocked):
        h = np.zeros((n_free + n_locked, s.dim))
        h[:n_free] = sqrt_info[:, i:i + len(s.free)] @ dl
        h[n_free + k:n_free + k + len(dk)] = dk / locked_sigma
        blocks.append(h)
        i += len(s.free)
        k += len(dk)
    return r, blocks


def gaussian_prior_factor(specs: Sequence[ParamSpec], mean: np.ndarray, covariance: np.ndarray,
                          locked_sigma: float = LOCKED_SIGMA) -> gtsam.CustomFactor:
    """One factor N(μ, Σ) over the free axes of ``specs`` (in their ``axis_names`` order), plus the
    locked axes held at zero. ``mean``/``covariance`` are in free-axis coordinates (m, rad)."""
    specs = list(specs)
    n_free = sum(len(s.free) for s in specs)
    mean = np.asarray(mean, dtype=np.float64).reshape(-1)
    if mean.shape != (n_free,) or np.shape(covariance) != (n_free, n_free):
        raise PriorError(f"the prior has {len(mean)} means and a {np.shape(covariance)} covariance; "
                         f"the parameters have {n_free} free axes")
    w = sqrt_information(covariance)
    dim = n_free + sum(len(s.locked) for s in specs)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray:
        r, blocks = gaussian_prior_residual(specs, mean, w, values, H is not None, locked_sigma)
        if H is not None:
            for j, b in enumerate(blocks):
                H[j] = np.ascontiguousarray(b, dtype=np.float64)
        return np.asarray(r, dtype=np.float64)

    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(dim), [s.key for s in specs], error)
