"""The observation factor: a landmark seen through one camera chain, with analytic Jacobians.

Residual (docs/model.md, "The observation model"): ``p = base_T_c(q; Δ, δ)⁻¹ · L``, ``h = p − ρ·p/‖p‖``, ``r = h − z``.

For a fixed joint vector the chain is ``F0 · V1 · F1 · … · Vk · Fk``: fixed products ``F`` (origins
and joint motions at the recorded q, computed once per view) and the variable parts ``V`` (a Pose3
Δ, or the motion Exp(δ·a) of an angle offset). With ``P_i = F0 V1 … Vi`` and ``m_i = P_i⁻¹ L``:
``∂p/∂ξ_i = Rᵀ R_{P_i} [[m_i]×, −I]`` for a Pose3 (ξ = [ω, v], GTSAM's right retraction), and the
columns ``[m_i]× a`` (revolute) or ``−a`` (prismatic) for an angle offset on axis a. ``∂p/∂L = Rᵀ``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import gtsam
import numpy as np

from fg_calib import se3
from fg_calib.config import NoiseConfig

POSE, REVOLUTE, PRISMATIC = 0, 1, 2
I3 = np.eye(3)


@dataclass(frozen=True)
class ChainTerm:
    """One variable part of a camera chain."""

    kind: int  # POSE | REVOLUTE | PRISMATIC
    key: int
    axis: np.ndarray  # unit joint axis (angle offsets only)

    @property
    def k(self) -> np.ndarray:
        return se3.skew(self.axis)


@dataclass(frozen=True)
class ChainModel:
    """A camera chain at one joint vector: ``F[0] · V1 · F[1] · … · Vk · F[k]``."""

    fixed: tuple[np.ndarray, ...]  # k+1 4x4 transforms
    terms: tuple[ChainTerm, ...]  # k variable parts
    skews: tuple[np.ndarray, ...] = ()  # [axis]x per term (hoisted out of the error function)
    skews2: tuple[np.ndarray, ...] = ()

    revolute: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))  # term indices by kind
    prismatic: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))

    def __post_init__(self) -> None:
        if len(self.skews) != len(self.terms):
            k = tuple(t.k for t in self.terms)
            object.__setattr__(self, "skews", k)
            object.__setattr__(self, "skews2", tuple(m @ m for m in k))
        kinds = np.array([t.kind for t in self.terms], dtype=int)
        object.__setattr__(self, "revolute", np.flatnonzero(kinds == REVOLUTE))
        object.__setattr__(self, "prismatic", np.flatnonzero(kinds == PRISMATIC))


@dataclass(frozen=True)
class ChainEval:
    """A chain model evaluated at some values: ``base_T_camera``, the prefixes ``P_i``, and per term
    the base-frame angle axis ``R_{P_i}·a`` (zero for a Pose3 term) and the origin of ``P_i`` (m)."""

    base_T_camera: np.ndarray
    prefixes: list[np.ndarray]
    axes: np.ndarray  # (k, 3)
    origins: np.ndarray  # (k, 3)
    axes_rev: np.ndarray  # (revolute terms, 3): their axes ...
    moments_rev: np.ndarray  # ... and axis × origin, so that w × (L − t) = w·[L]x − w × t needs no np.cross


def _read_parts(model: ChainModel, values: gtsam.Values) -> list[np.ndarray | float]:
    """Each term's variable: a Pose3 as its 4x4, an angle offset as δ (rad or m)."""
    return [values.atPose3(term.key).matrix() if term.kind == POSE else float(values.atVector(term.key)[0])
            for term in model.terms]


def angle_matrix(term: ChainTerm, d: float, k: np.ndarray, k2: np.ndarray) -> np.ndarray:
    """The 4x4 motion of an angle offset δ (rad or m) on ``term``'s axis (``k``, ``k2``: [axis]x and its square)."""
    out = np.eye(4)
    if term.kind == REVOLUTE:
        out[:3, :3] = I3 + math.sin(d) * k + (1.0 - math.cos(d)) * k2  # Rodrigues
    else:
        out[:3, 3] = term.axis * d
    return out


def evaluate_chain(model: ChainModel, parts: Sequence[np.ndarray | float],
                   angle: Callable[[ChainTerm, float, np.ndarray, np.ndarray], np.ndarray]) -> ChainEval:
    """The chain product and what the Jacobians need, from the variables' values ``parts``; ``angle``
    turns an angle offset into its 4x4 (ChainCache passes its memo). The one place a chain is evaluated."""
    t = model.fixed[0]
    prefixes = []
    axes = np.zeros((len(model.terms), 3))
    for i, (term, part, f, k, k2) in enumerate(zip(model.terms, parts, model.fixed[1:], model.skews,
                                                   model.skews2)):
        t = t @ (part if isinstance(part, np.ndarray) else angle(term, part, k, k2))
        prefixes.append(t)
        if term.kind != POSE:
            axes[i] = t[:3, :3] @ term.axis
        t = t @ f
    origins = np.array([pre[:3, 3] for pre in prefixes]).reshape(-1, 3)
    w, o = axes[model.revolute], origins[model.revolute]
    return ChainEval(t, prefixes, axes, origins, w, np.array([se3.skew(a) @ b for a, b in zip(w, o)]).reshape(-1, 3))


def chain_eval(model: ChainModel, values: gtsam.Values, cache: ChainCache | None = None) -> ChainEval:
    if cache is not None:
        return cache.evaluate(model, values)
    return evaluate_chain(model, _read_parts(model, values), angle_matrix)


def chain_pose(model: ChainModel, values: gtsam.Values,
               cache: ChainCache | None = None) -> tuple[np.ndarray, list[np.ndarray]]:
    """base_T_camera and the prefix products P_i (one per variable term)."""
    ev = chain_eval(model, values, cache)
    return ev.base_T_camera, ev.prefixes


class ChainCache:
    """Chain products shared by the factors of one graph (docs/conventions.md, "Working with GTSAM":
    keep Python work per factor evaluation small). The views of one still segment share a ChainModel, so
    each linearisation or error evaluation needs its chain product once, not once per object seen; an angle offset's
    rotation is needed once per value, not once per chain through it. Every entry is checked against
    the variable values just read, so a stale entry can only miss, never be wrong.
    """

    def __init__(self) -> None:
        self._angles: dict[int, tuple[float, np.ndarray]] = {}  # key -> (δ, its 4x4)
        # id(model) -> (model, values read, eval); the model is kept so that its id cannot be reused
        self._chains: dict[int, tuple[ChainModel, tuple[Any, ...], ChainEval]] = {}

    def _angle(self, term: ChainTerm, d: float, k: np.ndarray, k2: np.ndarray) -> np.ndarray:
        hit = self._angles.get(term.key)
        if hit is not None and hit[0] == d:
            return hit[1]
        out = angle_matrix(term, d, k, k2)
        self._angles[term.key] = (d, out)
        return out

    def evaluate(self, model: ChainModel, values: gtsam.Values) -> ChainEval:
        parts = _read_parts(model, values)
        stamp = tuple(p.tobytes() if isinstance(p, np.ndarray) else p for p in parts)
        hit = self._chains.get(id(model))
        if hit is not None and hit[0] is model and hit[1] == stamp:
            return hit[2]
        ev = evaluate_chain(model, parts, self._angle)
        self._chains[id(model)] = (model, stamp, ev)
        return ev


def observation_residual(model: ChainModel, landmark: np.ndarray, radius: float, z: np.ndarray,
                         values: gtsam.Values, want_jacobians: bool, cache: ChainCache | None = None,
                         ) -> tuple[np.ndarray, np.ndarray | None, list[np.ndarray], np.ndarray | None]:
    """Residual h − z (m, camera frame) and Jacobians w.r.t. the landmark, each term and the radius.

    The angle-offset columns are computed for all terms at once: with w_i = R_{P_i}·a the axis in the
    base frame and d_i = L − t_{P_i}, ``∂h/∂δ_i = −∂h/∂L · (w_i × d_i)`` (revolute) or ``−∂h/∂L · w_i``
    (prismatic), the same as the module docstring's formula rotated into the base frame.
    """
    ev = chain_eval(model, values, cache)
    t = ev.base_T_camera
    rot = t[:3, :3]
    p = (landmark - t[:3, 3]) @ rot
    n = math.sqrt(float(p @ p))
    u = p / n
    r = p - radius * u - z
    if not want_jacobians:
        return r, None, [], None
    if radius:
        c = radius / n
        dh_dl = ((1.0 - c) * I3 + c * np.outer(u, u)) @ rot.T
    else:
        dh_dl = np.ascontiguousarray(rot.T)
    rev, pri = model.revolute, model.prismatic
    cols = np.empty((len(model.terms), 3))
    minus_dl_t = -dh_dl.T
    if len(rev):
        cols[rev] = (ev.axes_rev @ se3.skew(landmark) - ev.moments_rev) @ minus_dl_t
    if len(pri):
        cols[pri] = ev.axes[pri] @ minus_dl_t
    terms = []
    for i, term in enumerate(model.terms):
        if term.kind == POSE:
            rp = ev.prefixes[i][:3, :3]
            g = dh_dl @ rp  # dh/d(point in frame P_i)
            h = np.empty((3, 6))
            h[:, :3] = g @ se3.skew(rp.T @ (landmark - ev.origins[i]))
            h[:, 3:] = -g
            terms.append(h)
        else:
            terms.append(cols[i][:, None])
    return r, dh_dl, terms, -u[:, None]


def observation_factor(noise: gtsam.noiseModel.Base, landmark_key: int, model: ChainModel, z: np.ndarray,
                       radius: float | int, cache: ChainCache | None = None) -> gtsam.CustomFactor:
    """``radius``: a fixed surface offset (float, m) or the key of a radius variable (int); ``cache``:
    one ChainCache for all the factors of a graph (results are the same without it, only slower)."""
    radius_key = radius if isinstance(radius, int) and not isinstance(radius, bool) else None
    fixed_radius = 0.0 if radius_key is not None else float(radius)
    factor_keys = [landmark_key] + [t.key for t in model.terms] + ([radius_key] if radius_key is not None else [])
    z = np.asarray(z, dtype=np.float64)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray:
        rho = float(values.atVector(radius_key)[0]) if radius_key is not None else fixed_radius
        r, dl, dterms, drho = observation_residual(model, values.atPoint3(landmark_key), rho, z, values,
                                                   H is not None, cache)
        if H is not None:
            assert dl is not None and drho is not None
            H[0] = dl
            for i, d in enumerate(dterms):
                H[1 + i] = d
            if radius_key is not None:
                H[1 + len(dterms)] = drho
        return r

    return gtsam.CustomFactor(noise, factor_keys, error)


def build_chain_model(chain: Sequence, q: dict[str, float], tree, origin_key: dict[str, int],
                      angle_key: dict[str, int]) -> ChainModel:
    """Fold the fixed parts of a chain at joint vector ``q`` around the variable parts."""
    fixed: list[np.ndarray] = []
    terms: list[ChainTerm] = []
    cur = np.eye(4)
    for joint in chain:
        cur = cur @ joint.origin
        if joint.name in origin_key:
            fixed.append(cur)
            terms.append(ChainTerm(POSE, origin_key[joint.name], np.zeros(3)))
            cur = np.eye(4)
        cur = cur @ joint.motion(tree.position(joint, q))
        if joint.name in angle_key:
            fixed.append(cur)
            kind = PRISMATIC if joint.type == "prismatic" else REVOLUTE
            terms.append(ChainTerm(kind, angle_key[joint.name], joint.axis))
            cur = np.eye(4)
    fixed.append(cur)
    return ChainModel(tuple(fixed), tuple(terms))


def build_chain_models(chain: Sequence, qs: Sequence[dict[str, float]], tree, origin_key: dict[str, int],
                       angle_key: dict[str, int]) -> list[ChainModel]:
    """:func:`build_chain_model` for each joint vector of ``qs`` (one chain), in one stacked pass: the same
    numbers (the same products in the same order, stacked), the terms and their skews shared."""
    n = len(qs)
    if not n:
        return []
    eye = np.tile(np.eye(4), (n, 1, 1))
    fixed: list[np.ndarray] = []
    terms: list[ChainTerm] = []
    cur = eye
    for joint in chain:
        cur = cur @ joint.origin
        if joint.name in origin_key:
            fixed.append(cur)
            terms.append(ChainTerm(POSE, origin_key[joint.name], np.zeros(3)))
            cur = eye
        cur = cur @ _motions(joint, [tree.position(joint, q) for q in qs])
        if joint.name in angle_key:
            fixed.append(cur)
            kind = PRISMATIC if joint.type == "prismatic" else REVOLUTE
            terms.append(ChainTerm(kind, angle_key[joint.name], joint.axis))
            cur = eye
    fixed.append(cur)
    first = ChainModel(tuple(f[0] for f in fixed), tuple(terms))
    return [first] + [ChainModel(tuple(f[i] for f in fixed), first.terms, first.skews, first.skews2)
                      for i in range(1, n)]


def _motions(joint, positions: Sequence[float]) -> np.ndarray:
    """(n, 4, 4) ``joint.motion(q)`` for each position (rad or m), as robot.Joint.motion computes it."""
    out = np.tile(np.eye(4), (len(positions), 1, 1))
    if joint.type in ("revolute", "continuous"):
        k = se3.skew(joint.axis)
        sin = np.array([math.sin(q) for q in positions])[:, None, None]
        versin = np.array([1.0 - math.cos(q) for q in positions])[:, None, None]
        out[:, :3, :3] = np.eye(3) + sin * k + versin * (k @ k)  # se3.rot_axis, stacked
    elif joint.type == "prismatic":
        out[:, :3, 3] = joint.axis * np.array(positions, dtype=np.float64)[:, None]
    return out


def view_covariance(noise: NoiseConfig, z: np.ndarray, n: int) -> np.ndarray:
    """Covariance (m², camera frame) of a view's mean point over ``n`` frames.

    Per frame Σ_frame: isotropic σ², or stereo σ_lat² across the ray plus σ_range(r)² = (a + b·r²)²
    along it. Of that, the static share s repeats in every frame of the view and the rest averages
    down: Σ_frame·(s + (1 − s)/n) (s along the ray, ``static_share_across`` across it when given),
    plus an isotropic view_sigma²·I that does not average down either.
    """
    r = float(np.linalg.norm(z))
    u = z / r
    uu = np.outer(u, u)
    s_along = noise.static_share
    s_across = s_along if noise.static_share_across is None else noise.static_share_across
    if s_along == s_across:  # one share for the whole per-frame covariance (s = 0: exactly Σ_frame/n)
        if noise.model == "isotropic":
            frame = noise.sigma**2 * np.eye(3)
        else:
            frame = noise.sigma_lateral**2 * (np.eye(3) - uu) + (noise.range_a + noise.range_b * r * r) ** 2 * uu
        static, averaging = s_along * frame, (1.0 - s_along) * frame
    else:
        along = noise.sigma**2 if noise.model == "isotropic" else (noise.range_a + noise.range_b * r * r) ** 2
        across = (noise.sigma if noise.model == "isotropic" else noise.sigma_lateral) ** 2
        static = s_along * along * uu + s_across * across * (np.eye(3) - uu)
        averaging = (1.0 - s_along) * along * uu + (1.0 - s_across) * across * (np.eye(3) - uu)
    return static + averaging / max(n, 1) + noise.view_sigma**2 * np.eye(3)


def view_covariances(noise: NoiseConfig, z: np.ndarray, n: Sequence[int]) -> np.ndarray:
    """(m, 3, 3) :func:`view_covariance` of m views (``z`` (m, 3), frames ``n``) of one noise config, stacked:
    the same operations in the same order (the per-view scalars in Python floats, the matrices broadcast)."""
    z = np.asarray(z, dtype=np.float64).reshape(-1, 3)
    r = [float(np.linalg.norm(v)) for v in z]
    u = z / np.array(r)[:, None]
    uu = u[:, :, None] * u[:, None, :]
    across_ray = np.eye(3) - uu
    s_along = noise.static_share
    s_across = s_along if noise.static_share_across is None else noise.static_share_across
    ranged = [(noise.range_a + noise.range_b * x * x) ** 2 for x in r]  # σ_range(r)², m²
    if s_along == s_across:
        if noise.model == "isotropic":
            frame = np.broadcast_to(noise.sigma**2 * np.eye(3), uu.shape)
        else:
            frame = noise.sigma_lateral**2 * across_ray + np.array(ranged)[:, None, None] * uu
        static, averaging = s_along * frame, (1.0 - s_along) * frame
    else:
        along = [noise.sigma**2] * len(r) if noise.model == "isotropic" else ranged
        across = (noise.sigma if noise.model == "isotropic" else noise.sigma_lateral) ** 2
        static = np.array([s_along * a for a in along])[:, None, None] * uu + s_across * across * across_ray
        averaging = (np.array([(1.0 - s_along) * a for a in along])[:, None, None] * uu
                     + (1.0 - s_across) * across * across_ray)
    frames = np.array([max(k, 1) for k in n], dtype=np.float64)[:, None, None]
    return static + averaging / frames + noise.view_sigma**2 * np.eye(3)
