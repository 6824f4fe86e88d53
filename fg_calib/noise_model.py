"""The cameras' noise estimated from the data, and whether the noise settings fit the residuals.

docs/model.md, "Noise estimated from the data". Per camera, a view's covariance has the shape of the
configured per-frame noise (graph.factors.view_covariance): with u the viewing ray, A(r) the configured
per-frame variance along it (σ_range(r)², or σ²) and C across it (σ_lat², or σ²),

    Σ_view = (k_ia/n + k_sa)·A(r)·u uᵀ + (k_ic/n + k_sc)·C·(I − u uᵀ)

four scales per camera: i.i.d. (averages down over the view's n frames) and static (does not), along
the ray and across it. The i.i.d. scales come from the frames' scatter about their view's mean
(:func:`scatter_scales`: a sum of squared deviations is k·A·χ²(n − 1) along, k·C·χ²(2(n − 1)) across);
the static ones from the residuals, by restricted maximum likelihood (REML) variance-component
estimation on the solve's linearisation (:func:`variance_components`, Förstner's iteration), the
i.i.d. part held as known. The pipeline alternates it with the solve (pipeline.solve_estimating_noise)
until no scale changes by more than CONVERGED. The configured σ's only give the shape (how the
along-ray σ grows with range); view_sigma is not used for an estimated camera.

Every measurement kind counts, the fixed and attached landmarks' views as well as the free objects'
(analysis.LinearModel has them all): a camera of 3-D points (free objects and targets) has the four
scales above; a 2-D camera (observation: pixel) two, Σ_view = (k_i/n + k_s)·pixel_sigma²·I₂ (k_i from
the frames' scatter in px, k_s from the residuals; written back as pixel_sigma and pixel_view_sigma); a
pose camera (observation: pose) two, Σ_view = diag(k_rot·pose_rotation² ×3, k_pos·pose_position² ×3),
both from the residuals. Each observation's covariance is Σ_s λ_s·Π_s over orthogonal projectors Π_s
(:func:`projectors`: along and across the ray; u, v; rotation and position), which is all the REML needs.

Numpy only: the linearisation (analysis.linear_model) is GTSAM's part.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from fg_calib.analysis import VARIANCE_FACTOR_RANGE, LinearModel
from fg_calib.config import Config, NoiseConfig
from fg_calib.errors import DataError

CONVERGED = 0.01  # the outer loop stops when no estimated scale changes by more than this (relative)
OUTER_ROUNDS = 6  # at most this many estimates (each followed by a solve)
INNER_ITERATIONS = 200  # REML iterations at one linearisation ...
INNER_TOLERANCE = 1e-6  # ... until no component changes by more than this (relative)
FLOOR = 1e-6  # scales never drop below this (in configured-variance units): a covariance stays invertible
START_SHARE = 0.5  # a camera configured without a per-view part starts with static = i.i.d.
# residual diagnostics: a camera's whitened RMS along the ray and across it differing by more than this
# says its noise settings do not fit (docs/outputs.md, warnings); with fewer views than MIN_VIEWS the
# two figures are too noisy to compare (their ratio's spread is ~1/√views)
RAY_MISFIT_RATIO = 1.5
RAY_MISFIT_MIN_VIEWS = 10
# a camera's share of the redundancy (Σ over its views of tr(P Σ), P the residuals' weight matrix: what its
# residuals can say about its noise once the unknowns took theirs) below this per estimated component: too
# few views to estimate its noise (a variance from r redundant residuals has a relative standard error
# √(2/r): 63 % at 5)
MIN_REDUNDANCY = 5.0
KINDS = ("point", "pixel", "pose")  # cameras[].observation


def frame_variances(noise: NoiseConfig, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The configured per-frame variance (m²) along the ray and across it at ranges ``r`` (m)."""
    r = np.asarray(r, dtype=np.float64)
    if noise.model == "isotropic":
        return np.full(r.shape, noise.sigma**2), np.full(r.shape, noise.sigma**2)
    return (noise.range_a + noise.range_b * r * r) ** 2, np.full(r.shape, noise.sigma_lateral**2)


@dataclass(frozen=True)
class Observations:
    """What the noise model needs of each observation (one per data factor, in the problem's order)."""

    camera: np.ndarray  # (n,) camera index
    ray: np.ndarray  # (n, 3) unit viewing ray (camera frame)
    range: np.ndarray  # (n,) m
    frames: np.ndarray  # (n,) frames averaged
    scatter_along: np.ndarray  # (n,) m², the frames' squared deviations along the ray (NaN: not kept)
    scatter_across: np.ndarray  # (n,) m², across it
    # (n,) what each observation measures (KINDS); None: all 3-D points. A pixel's scatter_along is its
    # frames' Σ‖uv − ū‖² (px², 2(n − 1) degrees of freedom); its ray is the optical axis and its range 1
    # (unused: a pixel's parts do not depend on them); a pose's ray points at its target
    kind: np.ndarray | None = None

    @classmethod
    def of(cls, z: np.ndarray, camera: Sequence[int], frames: Sequence[int], scatter_along: Sequence[float | None],
           scatter_across: Sequence[float | None], kind: Sequence[str] | None = None) -> Observations:
        z = np.asarray(z, dtype=np.float64).reshape(-1, 3)
        r = np.linalg.norm(z, axis=1)

        def nan(x: Sequence[float | None]) -> np.ndarray:
            return np.array([np.nan if v is None else v for v in x], dtype=np.float64)

        return cls(np.asarray(camera, dtype=int), z / r[:, None], r, np.asarray(frames, dtype=int),
                   nan(scatter_along), nan(scatter_across), None if kind is None else np.asarray(kind, dtype=object))

    @classmethod
    def of_views(cls, views: Sequence[Any]) -> Observations:
        """From observations.View's (z, camera, n, scatter, scatter_along, scatter_across, kind), in the
        linear model's order (analysis.LinearModel)."""
        def point(v: Any) -> np.ndarray:
            if v.kind == "pose":
                t = np.asarray(v.z, dtype=np.float64)[:3, 3]
                return t if np.linalg.norm(t) > 0 else np.array([0.0, 0.0, 1.0])
            return np.asarray(v.z, dtype=np.float64) if v.kind == "point" else np.array([0.0, 0.0, 1.0])

        kinds = [v.kind for v in views]
        return cls.of(np.array([point(v) for v in views]).reshape(-1, 3), [v.camera for v in views],
                      [v.n for v in views],
                      [v.n * v.scatter**2 if v.kind == "pixel" else v.scatter_along for v in views],
                      [v.scatter_across if v.kind == "point" else None for v in views],
                      None if all(k == "point" for k in kinds) else kinds)

    @property
    def kinds(self) -> np.ndarray:
        return np.full(len(self.camera), "point", dtype=object) if self.kind is None else self.kind


@dataclass(frozen=True)
class Scale:
    """An estimated quantity and its standard error (NaN when not determined)."""

    value: float
    se: float

    def as_dict(self) -> dict[str, float]:
        return {"value": self.value, "se": self.se}


@dataclass(frozen=True)
class Scatter:
    """One camera's i.i.d. scales from its frames' scatter (configured-variance units)."""

    along: float
    across: float
    dof_along: int
    dof_across: int

    def se(self, value: float, dof: int) -> float:
        return value * float(np.sqrt(2.0 / dof)) if dof > 0 else float("nan")


def scatter_scales(obs: Observations, noises: Sequence[NoiseConfig]) -> list[Scatter | None]:
    """Per camera, the i.i.d. scales k_ia, k_ic of the configured per-frame variance: the frames'
    squared deviations from their view's mean, summed over the camera's views, over their expectation
    per unit scale (Σ(n − 1)·A(r) along, Σ2(n − 1)·C across): the maximum-likelihood estimate. None for a
    camera whose views kept no scatter or have one frame each."""
    out: list[Scatter | None] = []
    kinds = obs.kinds
    for c, noise in enumerate(noises):
        px = (obs.camera == c) & (kinds == "pixel") & np.isfinite(obs.scatter_along) & (obs.frames > 1)
        if px.any():  # a 2-D camera: Σ‖uv − ū‖² ~ k·pixel_sigma²·χ²(2(n − 1)), in slot "along"
            dof = int(np.sum(2 * (obs.frames[px] - 1)))
            out.append(Scatter(max(float(np.sum(obs.scatter_along[px])) / noise.pixel_sigma**2 / dof, FLOOR),
                               float("nan"), dof, 0))
            continue
        m = (obs.camera == c) & np.isfinite(obs.scatter_along) & np.isfinite(obs.scatter_across) & (obs.frames > 1)
        dof = int(np.sum(obs.frames[m] - 1))
        if dof == 0:
            out.append(None)
            continue
        a, cc = frame_variances(noise, obs.range[m])
        out.append(Scatter(max(float(np.sum(obs.scatter_along[m] / a)) / dof, FLOOR),
                           max(float(np.sum(obs.scatter_across[m] / cc)) / (2 * dof), FLOOR), dof, 2 * dof))
    return out


# -- REML variance components at one linearisation ------------------------------------------------

@dataclass(frozen=True)
class Components:
    """Variance components θ with their covariance (inverse Fisher information of the REML)."""

    theta: np.ndarray
    covariance: np.ndarray
    iterations: int
    residuals: np.ndarray  # (n, d) the re-weighted least-squares residuals at θ (m)
    # (n,) per observation tr(P_ii Σ_ii) at θ: its share of the redundancy (Förstner/Helmert; they add up
    # to the rows minus the unknowns the data determine)
    redundancy: np.ndarray | None = None


def ray_projectors(ray: np.ndarray) -> np.ndarray:
    """(n, 2, 3, 3): u uᵀ and I − u uᵀ per observation."""
    uu = ray[:, :, None] * ray[:, None, :]
    return np.stack([uu, np.eye(3) - uu], axis=1)


def projectors(obs: Observations, d: int) -> np.ndarray:
    """(n, 2, d, d) the two orthogonal projectors of each observation's covariance (module docstring): a
    3-D point's along and across its ray, a pixel's u, v (the second empty), a pose's rotation and position
    rows; in the first rows of d (LinearModel's padding)."""
    out = np.zeros((len(obs.camera), 2, d, d))
    kinds = obs.kinds
    point = kinds == "point"
    out[point, :, :3, :3] = ray_projectors(obs.ray[point])
    out[kinds == "pixel", 0, :2, :2] = np.eye(2)
    pose = kinds == "pose"
    if pose.any():  # d = 6
        out[pose, 0, :3, :3] = np.eye(3)
        out[pose, 1, 3:6, 3:6] = np.eye(3)
    return out


def _weights(proj: np.ndarray, lam: Sequence[np.ndarray]) -> np.ndarray:
    """W = Σ⁻¹ for Σ = Σ_s λ_s·Π_s (an empty Π_s adds nothing, whatever its λ_s), per observation (n, d, d)."""
    return proj[:, 0] / lam[0][:, None, None] + proj[:, 1] / lam[1][:, None, None]


def variance_components(lin: LinearModel, ray: np.ndarray, known: tuple[np.ndarray, np.ndarray],
                        design: tuple[np.ndarray, np.ndarray], theta0: np.ndarray,
                        iterations: int = INNER_ITERATIONS, tolerance: float = INNER_TOLERANCE) -> Components:
    """REML estimate of θ in Σ_i = λ_a,i·u_i u_iᵀ + λ_c,i·(I − u_i u_iᵀ), λ_a = known_a + design_a·θ
    (likewise across), on the linear model ``lin`` (residuals r + J·δ, landmarks and axes δ, the priors'
    quadratic). ``ray``: the unit rays (n, 3), or the projectors (n, 2, d, d) of :func:`projectors` in their
    place (Σ_i = λ_a,i·Π_0 + λ_c,i·Π_1). Förstner's iteration θ_k ← θ_k · êᵀW T_k W ê / tr(P T_k),
    P = W − W A (AᵀWA + H)⁻¹ AᵀW, the
    least-squares solution re-computed at each θ; the landmarks are eliminated per landmark (Schur
    complement), so the cost grows with the observations, not with (3·landmarks)². Its fixed point is the
    REML estimate; it keeps θ ≥ 0 (a component started at 0 stays there). Fisher-scoring steps
    (θ + F⁻¹·score) are taken instead wherever they keep every θ positive: they converge in a few."""
    theta = np.maximum(np.asarray(theta0, dtype=np.float64), FLOOR)
    da, dc = design
    proj = ray_projectors(ray) if ray.ndim == 2 else ray
    done = 0
    while done < iterations:
        done += 1
        state = _Solved(lin, proj, known[0] + da @ theta, known[1] + dc @ theta)
        q, t = state.quadratic(da, dc), state.traces(da, dc)
        active = (t > 0) & ((da != 0).any(axis=0) | (dc != 0).any(axis=0))
        new = theta.copy()
        # Fisher scoring (the REML score is ½(q − t)): a few steps where the fixed-point iteration needs tens;
        # the fixed-point step where scoring would leave θ > 0
        fisher = state.fisher(da, dc)[np.ix_(active, active)]
        try:
            scored = theta[active] + np.linalg.solve(fisher, 0.5 * (q - t)[active])
        except np.linalg.LinAlgError:
            scored = np.zeros(int(active.sum()))
        new[active] = (scored if np.all(scored > FLOOR)
                       else np.maximum(theta[active] * q[active] / t[active], FLOOR))
        change = float(np.max(np.abs(new / theta - 1.0), initial=0.0))
        theta = new
        if change < tolerance:
            break
    la, lc = known[0] + da @ theta, known[1] + dc @ theta
    state = _Solved(lin, proj, la, lc)
    fisher = state.fisher(da, dc)
    try:
        cov = np.linalg.inv(fisher)
    except np.linalg.LinAlgError:
        cov = np.full_like(fisher, np.nan)
    sigma = proj[:, 0] * la[:, None, None] + proj[:, 1] * lc[:, None, None]
    return Components(theta, cov, done, state.residuals, np.einsum("nij,nji->n", state.p_diag, sigma))


class _Solved:
    """The weighted least-squares problem of ``lin`` under one set of per-observation covariances, with
    the landmarks eliminated: its residuals, and the pieces of P = W − W A C Aᵀ W the REML needs.

    With D_j = Σ Jlᵀ W Jl over landmark j's observations, E_j = Σ Jlᵀ W Jθ and S = Jθᵀ W Jθ + H − Σ E_jᵀ D_j⁻¹ E_j,
    A C Aᵀ = blockdiag_j(Jl D_j⁻¹ Jlᵀ) + G S⁻¹ Gᵀ with G_i = Jθ_i − Jl_i D_j⁻¹ E_j, so P = P0 − U S⁻¹ Uᵀ,
    P0 block-diagonal by landmark (P0_ab = W_a δ_ab − V_aᵀ D_j⁻¹ V_b, V = Jlᵀ W) and U = W G.
    """

    def __init__(self, lin: LinearModel, proj: np.ndarray, lam_along: np.ndarray, lam_across: np.ndarray) -> None:
        self.proj, self.lm = proj, lin.landmarks
        n_lm = int(lin.landmarks.max()) + 1 if len(lin.landmarks) else 0
        w = self.w = _weights(proj, (lam_along, lam_across))
        jl, jt, e = lin.landmark_jacobians, lin.axis_jacobians, lin.residuals
        v = self.v = np.einsum("nji,njk->nik", jl, w)  # Jlᵀ W
        d = np.zeros((n_lm, 3, 3))
        np.add.at(d, self.lm, v @ jl)
        # the target views' empty landmark (LinearModel): no information, its zero Jacobians make any block do
        d[~np.any(d, axis=(1, 2))] = np.eye(3)
        self.dinv = dinv = np.linalg.inv(d)
        e_lm = np.zeros((n_lm, 3, jt.shape[2]))
        np.add.at(e_lm, self.lm, v @ jt)
        wjt = w @ jt
        e_lm_t = e_lm.transpose(0, 2, 1)
        s = np.sum(jt.transpose(0, 2, 1) @ wjt, axis=0) + lin.prior_information - np.sum(e_lm_t @ dinv @ e_lm, axis=0)
        self.sinv = sinv = np.linalg.inv(0.5 * (s + s.T))
        gl = np.zeros((n_lm, 3))
        np.add.at(gl, self.lm, np.einsum("nij,nj->ni", v, e))
        gt = np.einsum("nji,nj->i", wjt, e) + lin.prior_gradient
        step_t = sinv @ (-gt + np.sum(e_lm_t @ np.einsum("lij,lj->li", dinv, gl)[:, :, None], axis=0)[:, 0])
        step_l = np.einsum("lij,lj->li", dinv, -gl - e_lm @ step_t)
        self.residuals = e + np.einsum("nij,nj->ni", jl, step_l[self.lm]) + jt @ step_t
        g = jt - jl @ dinv[self.lm] @ e_lm[self.lm]  # (n, 3, p)
        self.u = w @ g
        # diagonal blocks of P: W − V_aᵀ D⁻¹ V_a − U S⁻¹ Uᵀ
        self.p_diag = w - v.transpose(0, 2, 1) @ dinv[self.lm] @ v - self.u @ sinv @ self.u.transpose(0, 2, 1)
        self.n_lm = n_lm

    def _t(self, da: np.ndarray, dc: np.ndarray, k: int) -> np.ndarray:
        """T_k per observation: design_a[:, k]·Π_0 + design_c[:, k]·Π_1 (u uᵀ and I − u uᵀ for a 3-D point)."""
        return da[:, k, None, None] * self.proj[:, 0] + dc[:, k, None, None] * self.proj[:, 1]

    def quadratic(self, da: np.ndarray, dc: np.ndarray) -> np.ndarray:
        """êᵀ W T_k W ê per component."""
        we = np.einsum("nij,nj->ni", self.w, self.residuals)
        return np.array([float(np.einsum("ni,nij,nj->", we, self._t(da, dc, k), we)) for k in range(da.shape[1])])

    def traces(self, da: np.ndarray, dc: np.ndarray) -> np.ndarray:
        """tr(P T_k) per component (P's diagonal blocks suffice: T_k is block-diagonal)."""
        return np.array([float(np.einsum("nij,nji->", self.p_diag, self._t(da, dc, k))) for k in range(da.shape[1])])

    def fisher(self, da: np.ndarray, dc: np.ndarray) -> np.ndarray:
        """The REML Fisher information ½·tr(P T_k P T_l), exactly: P0's landmark blocks and the low-rank
        U S⁻¹ Uᵀ are expanded (class docstring) so that no (3n)² matrix is formed."""
        ts = [self._t(da, dc, k) for k in range(da.shape[1])]
        w, v, u, dinv, sinv, lm = self.w, self.v, self.u, self.dinv, self.sinv, self.lm
        ut = u.transpose(0, 2, 1)

        def per_landmark(x: np.ndarray) -> np.ndarray:
            out = np.zeros((self.n_lm, *x.shape[1:]))
            np.add.at(out, lm, x)
            return out

        def tr(x: np.ndarray, y: np.ndarray) -> float:  # Σ tr(x_i y_i) over a stack
            return float(np.sum(x * y.transpose(0, 2, 1)))

        vdv = v.transpose(0, 2, 1) @ dinv[lm] @ v  # V_aᵀ D⁻¹ V_a
        wt = [w @ t for t in ts]
        vdvt = [vdv @ t for t in ts]
        dm = [dinv @ per_landmark(v @ t @ v.transpose(0, 2, 1)) for t in ts]  # D⁻¹ Σ V T Vᵀ per landmark
        r = [per_landmark(v @ t @ u) for t in ts]  # Σ V T U per landmark (3 x p)
        nk = [np.sum(ut @ t @ u, axis=0) for t in ts]  # Uᵀ T U (p x p)
        k_n = len(ts)
        f = np.zeros((k_n, k_n))
        for k in range(k_n):
            for j in range(k, k_n):
                p0 = tr(wt[j], wt[k]) - 2.0 * tr(wt[k], vdvt[j]) + tr(dm[j], dm[k])
                cross = np.sum(ut @ ts[j] @ wt[k] @ u, axis=0) - np.sum(r[j].transpose(0, 2, 1) @ dinv @ r[k], axis=0)
                low = float(np.trace(sinv @ nk[k] @ sinv @ nk[j]))
                f[k, j] = f[j, k] = 0.5 * (p0 - 2.0 * float(np.trace(cross @ sinv)) + low)
        return f


# -- per camera -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class CameraNoise:
    """One camera's noise: its scales (configured-variance units) and what they mean in its units at the
    camera's median view range. The four scales by ``kind``: a 3-D camera's i.i.d. and static along the
    ray and across it; a 2-D camera's i.i.d. (``iid_along``) and static (``static_along``) parts of
    pixel_sigma² (the ``across`` ones unused, NaN); a pose camera's rotation (``static_along``) and position
    (``static_across``) parts of pose_rotation² and pose_position² (no i.i.d. part: a pose's noise does
    not average down in the model)."""

    name: str
    estimated: bool  # its noise.estimate (False: the configured noise, listed for comparison)
    shape: NoiseConfig  # the configured noise (its shape; with estimated, only the starting point)
    range_m: float  # median view range, m: where the along-ray σ's are given
    views: int
    iid_along: Scale  # k_ia
    iid_across: Scale
    static_along: Scale  # k_sa
    static_across: Scale
    scatter_dof: tuple[int, int]  # along, across (0: the i.i.d. part was not measured, held as configured)
    kind: str = "point"  # cameras[].observation (KINDS)
    redundancy: float = float("nan")  # its views' share of the redundancy (MIN_REDUNDANCY)

    def _sigma(self, k: Scale, variance: float) -> Scale:
        value = float(np.sqrt(max(k.value, 0.0) * variance))
        se = 0.5 * k.se * variance / value if value > 0 else float("nan")
        return Scale(value, se)

    def _share(self, iid: Scale, static: Scale) -> Scale:
        total = iid.value + static.value
        var = (iid.value**2 * static.se**2 + static.value**2 * iid.se**2) / total**4
        return Scale(static.value / total, float(np.sqrt(var)) if np.isfinite(var) else float("nan"))

    @property
    def variances(self) -> tuple[float, float]:
        """The configured per-frame variances the scales multiply: along and across the ray at range_m
        (m²); pixel_sigma² (px², twice); pose_rotation² (rad²) and pose_position² (m²)."""
        if self.kind == "pixel":
            return self.shape.pixel_sigma**2, self.shape.pixel_sigma**2
        if self.kind == "pose":
            return self.shape.pose_rotation**2, self.shape.pose_position**2
        a, c = frame_variances(self.shape, np.array([self.range_m]))
        return float(a[0]), float(c[0])

    @property
    def scales(self) -> tuple[str, ...]:
        """The fields this kind uses."""
        if self.kind == "pixel":
            return ("iid_along", "static_along")
        if self.kind == "pose":
            return ("static_along", "static_across")
        return ("static_along", "static_across", "iid_along", "iid_across")

    @property
    def static_share_along(self) -> Scale:
        return self._share(self.iid_along, self.static_along)

    @property
    def static_share_across(self) -> Scale:
        return self._share(self.iid_across, self.static_across)

    def sigmas(self) -> dict[str, Scale]:
        """σ of each part: a 3-D camera's (m, at the median range) i.i.d. per frame and static per view,
        along and across; a 2-D camera's pixel_sigma (i.i.d., per frame) and pixel_view_sigma (per view),
        px; a pose camera's pose_rotation (rad) and pose_position (m)."""
        a, c = self.variances
        if self.kind == "pixel":
            return {"pixel_sigma": self._sigma(self.iid_along, a),
                    "pixel_view_sigma": self._sigma(self.static_along, a)}
        if self.kind == "pose":
            return {"pose_rotation": self._sigma(self.static_along, a),
                    "pose_position": self._sigma(self.static_across, c)}
        return {"iid_sigma_along": self._sigma(self.iid_along, a), "iid_sigma_across": self._sigma(self.iid_across, c),
                "static_sigma_along": self._sigma(self.static_along, a),
                "static_sigma_across": self._sigma(self.static_across, c)}

    def config(self) -> NoiseConfig:
        """The ``noise:`` keys that reproduce these scales (3-D: stereo model, view_sigma 0; 2-D:
        pixel_sigma and pixel_view_sigma, static_share 0; pose: pose_rotation and pose_position)."""
        base = self.shape
        if self.kind == "pixel":
            s = self.sigmas()
            return replace(base, pixel_sigma=max(s["pixel_sigma"].value, np.sqrt(FLOOR) * base.pixel_sigma),
                           pixel_view_sigma=s["pixel_view_sigma"].value, static_share=0.0, static_share_across=None)
        if self.kind == "pose":
            s = self.sigmas()
            floor = np.sqrt(FLOOR)
            return replace(base, pose_rotation=max(s["pose_rotation"].value, floor * base.pose_rotation),
                           pose_position=max(s["pose_position"].value, floor * base.pose_position))
        ta = max(self.iid_along.value + self.static_along.value, FLOOR)
        tc = max(self.iid_across.value + self.static_across.value, FLOOR)
        sa, sc = self.static_along.value / ta, self.static_across.value / tc
        if base.model == "isotropic":
            range_a, range_b, lateral = np.sqrt(ta) * base.sigma, 0.0, np.sqrt(tc) * base.sigma
        else:
            range_a, range_b = np.sqrt(ta) * base.range_a, np.sqrt(ta) * base.range_b
            lateral = np.sqrt(tc) * base.sigma_lateral
        return replace(base, model="stereo", sigma_lateral=float(lateral), range_a=float(range_a),
                       range_b=float(range_b), view_sigma=0.0, static_share=float(min(max(sa, 0.0), 1.0)),
                       static_share_across=float(min(max(sc, 0.0), 1.0)))

    def as_dict(self) -> dict[str, Any]:
        cfg = self.config()
        head = {"estimated": self.estimated, "kind": self.kind, "views": self.views, "redundancy": self.redundancy}
        if self.kind == "pixel":
            return {**head, **{k: s.as_dict() for k, s in self.sigmas().items()},
                    "scatter_dof": self.scatter_dof[0],
                    "noise": {k: getattr(cfg, k) for k in ("pixel_sigma", "pixel_view_sigma", "static_share")}}
        if self.kind == "pose":
            return {**head, **{k: s.as_dict() for k, s in self.sigmas().items()},
                    "noise": {k: getattr(cfg, k) for k in ("pose_position", "pose_rotation")}}
        keys = ("model", "sigma_lateral", "range_a", "range_b", "static_share", "static_share_across", "view_sigma")
        return {**head, "range_m": self.range_m,
                **{k: s.as_dict() for k, s in self.sigmas().items()},
                "static_share_along": self.static_share_along.as_dict(),
                "static_share_across": self.static_share_across.as_dict(),
                "scatter_dof": {"along": self.scatter_dof[0], "across": self.scatter_dof[1]},
                "noise": {k: getattr(cfg, k) for k in keys}}


@dataclass(frozen=True)
class NoiseEstimate:
    """The outcome of noise.estimate over the whole run (pipeline.solve_estimating_noise)."""

    cameras: tuple[CameraNoise, ...]
    rounds: int  # estimates made (each but the last followed by a solve)
    converged: bool  # the last estimate changed no scale by more than CONVERGED
    change: float  # the largest relative change of the last estimate
    inner_iterations: int  # REML iterations of the last estimate

    def as_dict(self) -> dict[str, Any]:
        return {"method": "REML variance components alternated with the solve (static part); frames' scatter "
                          "within views (i.i.d. part)",
                "rounds": self.rounds, "converged": self.converged, "change": self.change,
                "per_camera": {c.name: c.as_dict() for c in self.cameras},
                "units": "sigmas in m (along the ray at range_m, m), shares 0..1; each {value, se} with its standard "
                         "error; pixel_sigma, pixel_view_sigma px; pose_position m, pose_rotation rad; redundancy: "
                         "the camera's share of the residuals' redundancy; noise: the keys that reproduce the "
                         "estimate under cameras[i].noise"}


def camera_noises(cfg: Config) -> list[NoiseConfig]:
    return [cam.noise or cfg.noise for cam in cfg.cameras]


def estimating(cfg: Config) -> bool:
    """Whether any camera's noise is to be estimated (noise.estimate, or its own)."""
    return any(n.estimate for n in camera_noises(cfg))


def shares(noise: NoiseConfig) -> tuple[float, float]:
    """The configured static share along the ray and across it."""
    return noise.static_share, noise.static_share if noise.static_share_across is None else noise.static_share_across


def configured_noise(name: str, shape: NoiseConfig, r_med: float, views: int, dof: tuple[int, int],
                     kind: str = "point") -> CameraNoise:
    """A camera whose noise is not estimated, in the same terms (view_sigma folded into the static part at
    the median range ``r_med``, pixel_view_sigma into a 2-D camera's; no standard errors)."""
    nan = float("nan")
    sa, sc = shares(shape)
    if kind == "pixel":
        return CameraNoise(name, False, shape, r_med, views, Scale(1.0 - sa, nan), Scale(nan, nan),
                           Scale(sa + shape.pixel_view_sigma**2 / shape.pixel_sigma**2, nan), Scale(nan, nan), dof,
                           kind)
    if kind == "pose":
        return CameraNoise(name, False, shape, r_med, views, Scale(0.0, nan), Scale(0.0, nan), Scale(1.0, nan),
                           Scale(1.0, nan), dof, kind)
    a, c = (float(x[0]) for x in frame_variances(shape, np.array([r_med])))
    return CameraNoise(name, False, shape, r_med, views, Scale(1.0 - sa, nan), Scale(1.0 - sc, nan),
                       Scale(sa + shape.view_sigma**2 / a, nan), Scale(sc + shape.view_sigma**2 / c, nan), dof)


def slot_variances(shape: NoiseConfig, kind: str, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The configured per-frame variances the scales of a camera of ``kind`` multiply, per observation at
    ranges ``r`` (CameraNoise.variances); a 2-D camera's second slot is empty (1: any value does)."""
    if kind == "pixel":
        return np.full(r.shape, shape.pixel_sigma**2), np.ones(r.shape)
    if kind == "pose":
        return np.full(r.shape, shape.pose_rotation**2), np.full(r.shape, shape.pose_position**2)
    return frame_variances(shape, r)


def estimate(lin: LinearModel, obs: Observations, cfg: Config, names: Sequence[str],
             shapes: Sequence[NoiseConfig] | None = None, previous: NoiseEstimate | None = None) -> NoiseEstimate:
    """One estimate at the linearisation ``lin``: per camera with noise.estimate, the i.i.d. scales
    from the scatter (held as configured without one) and the static ones by :func:`variance_components`,
    started from ``previous`` (else from the configured static share and view_sigma, at least
    START_SHARE x the i.i.d. part; a pose camera's from its configured σ's); the other cameras keep the
    covariances the problem was built with. ``shapes``: the configured noise per camera (default the
    config's: the shape stays the user's, whatever the previous estimates replaced). DataError when an
    estimated camera's views leave less than MIN_REDUNDANCY per estimated component."""
    shapes = list(shapes) if shapes is not None else camera_noises(cfg)
    scatter = scatter_scales(obs, shapes)
    n, kinds = len(obs.camera), obs.kinds
    proj = projectors(obs, lin.residuals.shape[1])
    a_var, c_var = np.ones(n), np.ones(n)
    kind_of: dict[int, str] = {}
    for c, shape in enumerate(shapes):
        m = obs.camera == c
        if m.any():
            kind_of[c] = str(kinds[m][0])
            a_var[m], c_var[m] = slot_variances(shape, kind_of[c], obs.range[m])
    # the built covariances' eigenvalues on each projector (the known part; an empty projector's: 1); an
    # estimated camera's is replaced by its i.i.d. part, its static part is the unknown
    rank = np.einsum("nsii->ns", proj)
    lam = np.einsum("nsij,nji->ns", proj, lin.covariances) / np.where(rank > 0, rank, 1.0)
    lam[rank == 0] = 1.0
    point = kinds == "point"  # a 3-D point's, as the ray's quadratic form and the rest (as before any other kind)
    lam[point, 0] = np.einsum("ni,nij,nj->n", obs.ray[point], lin.covariances[point, :3, :3], obs.ray[point])
    lam[point, 1] = 0.5 * (np.trace(lin.covariances[point, :3, :3], axis1=1, axis2=2) - lam[point, 0])
    lam_a, lam_c = lam[:, 0].copy(), lam[:, 1].copy()
    est = [c for c, noise in enumerate(camera_noises(cfg)) if noise.estimate and c in kind_of]
    columns: dict[int, list[int]] = {}  # camera -> its θ's (a 2-D camera's one static part)
    for c in est:
        columns[c] = [sum(len(v) for v in columns.values()) + k for k in range(1 if kind_of[c] == "pixel" else 2)]
    k_n = sum(len(v) for v in columns.values())
    da, dc = np.zeros((n, k_n)), np.zeros((n, k_n))
    theta0, iid = np.zeros(k_n), {}
    old = {x.name: x for x in previous.cameras if x.estimated} if previous is not None else {}
    for c in est:
        m, kind, shape, cols = obs.camera == c, kind_of[c], shapes[c], columns[c]
        sa, sc = shares(shape)
        sct = scatter[c]
        if kind == "pose":
            iid[c] = (0.0, 0.0)
            lam_a[m], lam_c[m] = 0.0, 0.0
            da[m, cols[0]], dc[m, cols[1]] = a_var[m], c_var[m]
            theta0[cols] = ((old[names[c]].static_along.value, old[names[c]].static_across.value)
                            if names[c] in old else (1.0, 1.0))
            continue
        if kind == "pixel":
            iid[c] = (sct.along if sct is not None else 1.0 - sa, float("nan"))
            lam_a[m] = iid[c][0] * a_var[m] / obs.frames[m]
            da[m, cols[0]] = a_var[m]
            configured = sa + shape.pixel_view_sigma**2 / shape.pixel_sigma**2
            theta0[cols] = (old[names[c]].static_along.value if names[c] in old
                            else max(configured, START_SHARE * iid[c][0]))
            continue
        iid[c] = (sct.along, sct.across) if sct is not None else (1.0 - sa, 1.0 - sc)
        lam_a[m], lam_c[m] = iid[c][0] * a_var[m] / obs.frames[m], iid[c][1] * c_var[m] / obs.frames[m]
        da[m, cols[0]], dc[m, cols[1]] = a_var[m], c_var[m]
        if names[c] in old:
            theta0[cols] = old[names[c]].static_along.value, old[names[c]].static_across.value
        else:
            a_med, c_med = (float(x[0]) for x in frame_variances(shape, np.array([np.median(obs.range[m])])))
            start = np.array([sa + shape.view_sigma**2 / a_med, sc + shape.view_sigma**2 / c_med])
            theta0[cols] = np.maximum(start, START_SHARE * np.array(iid[c]))
    comps = variance_components(lin, proj, (lam_a, lam_c), (da, dc), theta0) if est else None
    se = np.sqrt(np.clip(np.diag(comps.covariance), 0.0, None)) if comps is not None else np.zeros(0)
    cameras = []
    nan = float("nan")
    for c, shape in enumerate(shapes):
        m = obs.camera == c
        if not m.any():
            continue
        kind = kind_of[c]
        r_med, sct = float(np.median(obs.range[m])), scatter[c]
        dof = (sct.dof_along, sct.dof_across) if sct is not None else (0, 0)
        if c not in iid or comps is None:
            cameras.append(configured_noise(names[c], shape, r_med, int(m.sum()), dof, kind))
            continue
        cols, (ia, ic) = columns[c], iid[c]
        redundancy = float(np.sum(comps.redundancy[m])) if comps.redundancy is not None else nan
        if not redundancy >= MIN_REDUNDANCY * len(cols):
            where = f"cameras[{c}].noise" if cfg.cameras[c].noise is not None else "noise"
            raise DataError(
                f"camera {names[c]}: too few views to estimate its noise (noise.estimate): its {int(m.sum())} views "
                f"leave a redundancy of {redundancy:.1f} (the residuals' degrees of freedom after the unknowns they "
                f"determine), fewer than {MIN_REDUNDANCY:g} for each of the {len(cols)} parts to estimate; record "
                f"more views with it, or give its noise and set cameras[{c}].noise: {{estimate: false}}"
                + ("" if where != "noise" else " (the top-level noise.estimate applies to every camera)"))
        if kind == "pose":
            zero = Scale(0.0, nan)
            cameras.append(CameraNoise(names[c], True, shape, r_med, int(m.sum()), zero, zero,
                                       Scale(float(comps.theta[cols[0]]), float(se[cols[0]])),
                                       Scale(float(comps.theta[cols[1]]), float(se[cols[1]])), dof, kind, redundancy))
            continue
        if kind == "pixel":
            cameras.append(CameraNoise(
                names[c], True, shape, r_med, int(m.sum()),
                Scale(ia, sct.se(ia, dof[0]) if sct is not None else nan), Scale(nan, nan),
                Scale(float(comps.theta[cols[0]]), float(se[cols[0]])), Scale(nan, nan), dof, kind, redundancy))
            continue
        cameras.append(CameraNoise(
            names[c], True, shape, r_med, int(m.sum()),
            Scale(ia, sct.se(ia, dof[0]) if sct is not None else nan),
            Scale(ic, sct.se(ic, dof[1]) if sct is not None else nan),
            Scale(float(comps.theta[cols[0]]), float(se[cols[0]])),
            Scale(float(comps.theta[cols[1]]), float(se[cols[1]])), dof, kind, redundancy))
    change = max((abs(getattr(x, f).value / getattr(old[x.name], f).value - 1.0)
                  for x in cameras if x.name in old for f in x.scales),
                 default=float("inf") if previous is None else 0.0)
    return NoiseEstimate(tuple(cameras), (previous.rounds if previous is not None else 0) + 1,
                         change < CONVERGED, change, comps.iterations if comps is not None else 0)


def with_estimated_noise(cfg: Config, est: NoiseEstimate) -> Config:
    """``cfg`` with each estimated camera's noise replaced by :meth:`CameraNoise.config` (its
    ``estimate`` flag kept, so that later stages know the noise was estimated)."""
    by_name = {c.name: c for c in est.cameras if c.estimated}
    cams = tuple(replace(cam, noise=replace(by_name[cam.name].config(), estimate=True)) if cam.name in by_name
                 else cam for cam in cfg.cameras)
    return replace(cfg, cameras=cams)


# -- do the noise settings fit? -------------------------------------------------------------------

def ray_warnings(per_camera: Mapping[str, Mapping[str, Any]], cfg: Config, variance_factor: float = 1.0) -> list[str]:
    """One warning per camera whose whitened RMS along the viewing ray and across it (calibration_file.
    residual_breakdown) differ by more than RAY_MISFIT_RATIO: its noise settings do not fit, and the
    warning names the setting to change. None when the variance factor is above analysis's
    VARIANCE_FACTOR_RANGE: the residuals are then not the noise (a pinning bound, a wrong URDF), which
    that warning says, and no noise split would fit them."""
    out: list[str] = []
    if np.isfinite(variance_factor) and variance_factor > VARIANCE_FACTOR_RANGE[1]:
        return out
    for i, cam in enumerate(cfg.cameras):
        row = per_camera.get(cam.name)
        if row is None or row.get("observations", 0) < RAY_MISFIT_MIN_VIEWS:
            continue
        along, across = float(row["whitened_rms_along_ray"]), float(row["whitened_rms_across_ray"])
        if not (np.isfinite(along) and np.isfinite(across)) or min(along, across) <= 0:
            continue
        ratio = max(along / across, across / along)
        if ratio <= RAY_MISFIT_RATIO:
            continue
        noise = cam.noise or cfg.noise
        where = f"cameras[{i}].noise" if cam.noise is not None else "noise"
        head = (f"camera {cam.name}: whitened residual RMS {along:.2f} along the viewing ray and {across:.2f} across "
                f"it ({ratio:.1f} x, more than {RAY_MISFIT_RATIO:g} x): its noise settings do not fit")
        if noise.estimate:
            out.append(f"{head} even with noise.estimate: the residuals are not this camera's noise: check its frame, "
                       "the URDF, and residuals.worst_views")
        elif along > across:
            fix = ("set noise.model: stereo for it (its depth noise grows along the ray)" if noise.model == "isotropic"
                   else f"raise noise.static_share or range_b for camera {cam.name} ({where})")
            out.append(f"{head} (its depth is trusted too much): {fix}, or set noise.estimate: true")
        else:
            fix = ("set noise.model: stereo for it" if noise.model == "isotropic"
                   else f"raise sigma_lateral or noise.static_share_across (or lower range_b) for camera {cam.name} "
                        f"({where})")
            out.append(f"{head} (its position across the ray is trusted too much): {fix}, or set noise.estimate: true")
    return out
