"""The grouped observation factor: every view through one ChainModel (one still segment of one camera)
in one CustomFactor, evaluated in one vectorised numpy pass (docs/conventions.md, "Working with GTSAM").

Per view i the residual, its Jacobians and the noise are those of factors.observation_factor with a
``Robust(kernel, Gaussian(Σ_i))`` noise model; the factor itself has a unit noise model and does the
whitening and the robust weighting per view, the way GTSAM's noise models do it (gtsam 4.3,
``NoiseModelFactor::error`` / ``linearize`` with ``Robust::loss`` and ``Robust::WhitenSystem``):

* error evaluation (no Jacobians asked): with ``e_i = W_i r_i`` (``W_iᵀ W_i = Σ_i⁻¹``) and ``d_i = ‖e_i‖``,
  the rows ``√(2 ρ(d_i)) · e_i / d_i``, so that 0.5·‖rows‖² = Σ ρ(d_i), GTSAM's graph error;
* linearisation: the rows ``√w(d_i) · e_i`` and Jacobians ``√w(d_i) · W_i · J_i`` (iteratively
  re-weighted least squares, the weight frozen at the linearisation point).

ρ and w as GTSAM's mEstimators define them: Huber ρ = d²/2 (d ≤ k), k·(d − k/2) beyond, w = min(1, k/d);
Cauchy ρ = k²/2 · log(1 + d²/k²), w = k² / (k² + d²); none: ρ = d²/2, w = 1.

The landmarks stay one key each, so the graph stays as sparse as one factor per view (eliminating a
landmark fills in only the other objects of the same segment); the Python work per linearisation is
one call per segment instead of one per view.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property

import gtsam
import numpy as np

from fg_calib.graph.factors import POSE, ChainCache, ChainModel, chain_eval

KERNELS = ("none", "huber", "cauchy")
# floor of the curvature along a down-weighted view's residual, relative to its weight (curvature_rows):
# 0 would be the loss's exact Hessian for Huber beyond k, singular along the residual; 1 is IRLS.
# 1e-2 took the demo from 11 LM iterations to 6; 1e-4 stalled LM on the rounding of the large rows
CURVATURE_FLOOR = 1e-2
_EPS = np.zeros((3, 3, 3))  # the Levi-Civita symbol: (a × b)_i = ε_ijk a_j b_k
_EPS[0, 1, 2] = _EPS[1, 2, 0] = _EPS[2, 0, 1] = 1.0
_EPS[0, 2, 1] = _EPS[2, 1, 0] = _EPS[1, 0, 2] = -1.0
_DIAG = np.arange(3)
_EMPTY = np.zeros((0, 3, 0))


@dataclass(frozen=True)
class Kernel:
    """A robust kernel as GTSAM's mEstimators define it (``k`` in whitened units, sigmas)."""

    kind: str  # none | huber | cauchy
    k: float = 1.0

    def loss(self, d: np.ndarray) -> np.ndarray:
        """ρ(d) of whitened residual norms d."""
        if self.kind == "huber":
            return np.where(d <= self.k, 0.5 * d * d, self.k * (d - 0.5 * self.k))
        if self.kind == "cauchy":
            return 0.5 * self.k * self.k * np.log1p((d / self.k) ** 2)
        return 0.5 * d * d

    def curvature(self, d: np.ndarray) -> np.ndarray:
        """ρ''(d): the loss's second derivative along the residual (w across it)."""
        if self.kind == "huber":
            return np.where(d <= self.k, 1.0, 0.0)
        if self.kind == "cauchy":
            k2 = self.k * self.k
            return k2 * (k2 - d * d) / (k2 + d * d) ** 2
        return np.ones_like(d)

    def weight(self, d: np.ndarray) -> np.ndarray:
        """w(d) = ρ'(d)/d: the weight of a whitened residual of norm d at a linearisation."""
        if self.kind == "huber":
            return np.where(d <= self.k, 1.0, self.k / np.maximum(d, self.k))
        if self.kind == "cauchy":
            return self.k * self.k / (self.k * self.k + d * d)
        return np.ones_like(d)


class CurvatureSwitch:
    """Whether the segment factors of a graph linearise the kernel with its curvature (on) or by IRLS
    (off, GTSAM's Robust). Mutable on purpose: the solver turns it on once the fit has settled and
    off when it returns, so the covariance is always taken from the IRLS system."""

    def __init__(self) -> None:
        self.on = False

    def set(self, on: bool) -> None:
        self.on = on


@dataclass(frozen=True)
class SegmentViews:
    """The views through one chain model, with what their residuals need (one row per view)."""

    model: ChainModel
    landmark_keys: tuple[int, ...]  # per view
    z: np.ndarray  # (m, 3) mean points, m, camera frame
    sqrt_info: np.ndarray  # (m, 3, 3) W_i with W_iᵀ W_i = Σ_i⁻¹ (1/m)
    radius: np.ndarray  # (m,) fixed surface offset (m); ignored where radius_keys has a key
    radius_keys: tuple[int | None, ...]  # per view: the radius variable's key, or None (fixed)

    @cached_property
    def starts(self) -> np.ndarray:
        """First column of each chain term in the terms' side-by-side Jacobian (the total last)."""
        return model_starts(self.model)

    @cached_property
    def fixed_radii(self) -> bool:
        return all(k is None for k in self.radius_keys)

    @property
    def size(self) -> int:
        return len(self.landmark_keys)

    @property
    def keys(self) -> list[int]:
        """The factor's keys: its landmarks (first-seen order), the chain's terms, its radius variables."""
        lms = list(dict.fromkeys(self.landmark_keys))
        radii = list(dict.fromkeys(k for k in self.radius_keys if k is not None))
        return lms + [t.key for t in self.model.terms] + radii


@dataclass(frozen=True)
class SegmentJacobians:
    """Unwhitened residuals and Jacobians of a segment's views (per view, stacked along axis 0)."""

    residual: np.ndarray  # (m, 3), m
    d_landmark: np.ndarray  # (m, 3, 3)
    d_terms: np.ndarray  # (m, 3, Σ term dims), the terms' columns side by side in model order
    d_radius: np.ndarray  # (m, 3)
    # (the three Jacobian arrays are empty when only residuals were asked for)


def _landmarks(views: SegmentViews, values: gtsam.Values) -> np.ndarray:
    return np.array([values.atPoint3(k) for k in views.landmark_keys], dtype=np.float64).reshape(-1, 3)


def _radii(views: SegmentViews, values: gtsam.Values) -> np.ndarray:
    if views.fixed_radii:
        return views.radius
    read = {k: float(values.atVector(k)[0]) for k in dict.fromkeys(views.radius_keys) if k is not None}
    return np.array([views.radius[i] if k is None else read[k] for i, k in enumerate(views.radius_keys)])


def segment_evaluate(views: SegmentViews, values: gtsam.Values, want_jacobians: bool,
                     cache: ChainCache | None = None) -> SegmentJacobians:
    """Residuals h − z of all views at once and, if asked, their Jacobians (the same formulas as
    factors.observation_residual, vectorised over the views; the Jacobian arrays are empty otherwise)."""
    model = views.model
    ev = chain_eval(model, values, cache)
    t = ev.base_T_camera
    rot = t[:3, :3]
    lm = _landmarks(views, values)
    rho = _radii(views, values)
    p = (lm - t[:3, 3]) @ rot
    n = np.sqrt(np.einsum("ij,ij->i", p, p))
    c = rho / n
    r = p - c[:, None] * p - views.z
    m = views.size
    if not want_jacobians:
        return SegmentJacobians(r, _EMPTY, _EMPTY, _EMPTY)
    u = p / n[:, None]
    # dh/dL = ((1 − c) I + c u uᵀ) Rᵀ
    a = c[:, None, None] * (u[:, :, None] * u[:, None, :])
    a[:, _DIAG, _DIAG] += (1.0 - c)[:, None]
    dh_dl = a @ rot.T
    starts = views.starts
    cols = np.empty((m, 3, int(starts[-1])))
    rev, pri = model.revolute, model.prismatic
    if len(rev):
        # ∂h/∂δ = −∂h/∂L · (w × (L − o)), w the axis and o the origin of P_i in the base frame
        x = np.einsum("bjk,rj,mk->mbr", _EPS, ev.axes_rev, lm) - ev.moments_rev.T[None]
        cols[:, :, starts[rev]] = -(dh_dl @ x)
    if len(pri):
        cols[:, :, starts[pri]] = -(dh_dl @ ev.axes[pri].T)
    for i, term in enumerate(model.terms):
        if term.kind == POSE:
            rp = ev.prefixes[i][:3, :3]
            g = dh_dl @ rp  # dh/d(point in frame P_i)
            local = (lm - ev.origins[i]) @ rp  # P_i⁻¹ L, rotated part
            cols[:, :, starts[i]:starts[i] + 3] = np.einsum("mab,bdc,md->mac", g, _EPS, local)  # g · [local]×
            cols[:, :, starts[i] + 3:starts[i] + 6] = -g
    return SegmentJacobians(r, dh_dl, cols, -u)


def model_starts(model: ChainModel) -> np.ndarray:
    """First column of each term in the terms' side-by-side Jacobian (and the total, last)."""
    return np.concatenate([[0], np.cumsum([6 if term.kind == POSE else 1 for term in model.terms])]).astype(int)


def curvature_rows(kernel: Kernel, e: np.ndarray, d: np.ndarray, white: np.ndarray) -> np.ndarray:
    """The curvature-corrected linearisation of the views whose weight is below 1, in place on the
    IRLS Jacobian rows ``white`` (√w·W·J); returns the rows' right-hand side.

    The loss ρ(‖e‖) has the Hessian w·(I − ûûᵀ) + ρ''·ûûᵀ in e (û = e/d) and the gradient w·e. IRLS
    uses w·I; here the curvature along û is c = max(ρ'', CURVATURE_FLOOR·w) (a floor keeps the system
    positive definite where ρ'' ≤ 0, beyond a Huber or Cauchy threshold): rows S·W·J with
    S = √w·(I − ûûᵀ) + √c·ûûᵀ and right-hand side (w·d/√c)·û, so that the gradient is unchanged (the
    same minimum) and only the Hessian is closer to the loss's."""
    w = kernel.weight(d)
    b = np.sqrt(w)[:, None] * e
    out = w < 1.0
    if out.any():
        wo, do = w[out], d[out]
        c = np.maximum(kernel.curvature(do), CURVATURE_FLOOR * wo)
        u = e[out] / do[:, None]
        uu = u[:, :, None] * u[:, None, :]
        # white holds √w·W·J: scale the û part by √(c/w), leave the rest
        white[out] = white[out] + (np.sqrt(c / wo)[:, None, None] - 1.0) * (uu @ white[out])
        b[out] = (wo * do / np.sqrt(c))[:, None] * u
    return b


# what a factor's precomputed results come from (graph/batch.py, SegmentBatch.serve for the factor's index):
# (values, H) -> its rows (its Jacobian blocks set into H when asked), or None to evaluate itself
Serve = Callable[[gtsam.Values, "list[np.ndarray] | None"], "np.ndarray | None"]


def segment_factor(views: SegmentViews, kernel: Kernel, cache: ChainCache | None = None,
                   curvature: CurvatureSwitch | None = None, serve: Serve | None = None) -> gtsam.CustomFactor:
    """One CustomFactor for all ``views`` (keys: ``views.keys``), unit noise model, per-view whitening
    and robust weighting inside (the module docstring); with ``curvature`` on, the kernel's
    linearisation of :func:`curvature_rows`. ``serve``: results precomputed for all the segments of a
    graph at once (graph/batch.py), used when it has them for the values asked; the same numbers."""
    keys = views.keys
    lms = list(dict.fromkeys(views.landmark_keys))
    radius_keys = list(dict.fromkeys(k for k in views.radius_keys if k is not None))
    m = views.size
    view_lm = np.array([lms.index(k) for k in views.landmark_keys], dtype=int)
    has_radius = np.array([k is not None for k in views.radius_keys])
    view_radius = np.array([radius_keys.index(k) for k in views.radius_keys if k is not None], dtype=int)
    starts = views.starts
    dims = np.diff(starts)
    n_lm, n_terms = len(lms), len(dims)
    w_mat = views.sqrt_info
    every = np.arange(m)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray:
        if serve is not None:
            served = serve(values, H)
            if served is not None:
                return served
        ev = segment_evaluate(views, values, H is not None, cache)
        e = np.einsum("mab,mb->ma", w_mat, ev.residual)
        d = np.sqrt(np.einsum("ma,ma->m", e, e))
        if H is None:
            if kernel.kind == "none":
                return e.reshape(-1)
            # rows whose half squared norm is ρ(d): GTSAM's Robust::loss per view
            scale = np.sqrt(2.0 * kernel.loss(d)) / np.where(d > 0.0, d, 1.0)
            return (e * scale[:, None]).reshape(-1)
        s = np.sqrt(kernel.weight(d))
        jac = np.concatenate([ev.d_landmark, ev.d_terms, ev.d_radius[:, :, None]], axis=2)
        white = (s[:, None, None] * w_mat) @ jac  # (m, 3, 3 + Σ dims + 1)
        b = curvature_rows(kernel, e, d, white) if curvature is not None and curvature.on else s[:, None] * e
        blocks = np.zeros((n_lm, m, 3, 3))  # a landmark's rows are zero outside its own views
        blocks[view_lm, every] = white[:, :, :3]
        for j in range(n_lm):
            H[j] = blocks[j].reshape(3 * m, 3)
        for i in range(n_terms):
            H[n_lm + i] = white[:, :, 3 + starts[i]:3 + starts[i + 1]].reshape(3 * m, dims[i])
        if len(radius_keys):
            radius = np.zeros((len(radius_keys), m, 3))
            radius[view_radius, every[has_radius]] = white[has_radius, :, -1]
            for j in range(len(radius_keys)):
                H[n_lm + n_terms + j] = radius[j].reshape(3 * m, 1)
        return b.reshape(-1)

    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(3 * m), keys, error)


def segment_views(model: ChainModel, landmark_keys: Sequence[int], z: Sequence[np.ndarray],
                  sqrt_info: Sequence[np.ndarray], radii: Sequence[float | int]) -> SegmentViews:
    """``radii`` per view: a fixed surface offset (float, m) or the key of a radius variable (int)."""
    keys = tuple(r if isinstance(r, int) and not isinstance(r, bool) else None for r in radii)
    fixed = np.array([0.0 if k is not None else float(r) for r, k in zip(radii, keys)], dtype=np.float64)
    return SegmentViews(model, tuple(int(k) for k in landmark_keys), np.array(z, dtype=np.float64).reshape(-1, 3),
                        np.array(sqrt_info, dtype=np.float64).reshape(-1, 3, 3), fixed, keys)

