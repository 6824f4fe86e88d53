"""The observation factor: a landmark seen through one camera chain, with analytic Jacobians.

Residual (DESIGN.md, "The model"): ``p = base_T_c(q; Δ, δ)⁻¹ · L``, ``h = p − ρ·p/‖p‖``, ``r = h − z``.

For a fixed joint vector the chain is ``F0 · V1 · F1 · … · Vk · Fk``: fixed products ``F`` (origins
and joint motions at the recorded q, computed once per view) and the variable parts ``V`` (a Pose3
Δ, or the motion Exp(δ·a) of an angle offset). With ``P_i = F0 V1 … Vi`` and ``m_i = P_i⁻¹ L``:
``∂p/∂ξ_i = Rᵀ R_{P_i} [[m_i]×, −I]`` for a Pose3 (ξ = [ω, v], GTSAM's right retraction), and the
columns ``[m_i]× a`` (revolute) or ``−a`` (prismatic) for an angle offset on axis a. ``∂p/∂L = Rᵀ``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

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

    def __post_init__(self) -> None:
        if len(self.skews) != len(self.terms):
            k = tuple(t.k for t in self.terms)
            object.__setattr__(self, "skews", k)
            object.__setattr__(self, "skews2", tuple(m @ m for m in k))


def variable_matrix(term: ChainTerm, values: gtsam.Values, k: np.ndarray | None = None,
                    k2: np.ndarray | None = None) -> np.ndarray:
    """The 4x4 of a variable part; ``k``/``k2`` = [axis]x and its square, precomputed per factor."""
    if term.kind == POSE:
        return values.atPose3(term.key).matrix()
    d = float(values.atVector(term.key)[0])
    out = np.eye(4)
    if term.kind == REVOLUTE:
        if k is None or k2 is None:
            k = term.k
            k2 = k @ k
        out[:3, :3] = I3 + math.sin(d) * k + (1.0 - math.cos(d)) * k2  # Rodrigues
    else:
        out[:3, 3] = term.axis * d
    return out


def chain_pose(model: ChainModel, values: gtsam.Values) -> tuple[np.ndarray, list[np.ndarray]]:
    """base_T_camera and the prefix products P_i (one per variable term)."""
    t = model.fixed[0]
    prefixes = []
    for term, f, k, k2 in zip(model.terms, model.fixed[1:], model.skews, model.skews2):
        t = t @ variable_matrix(term, values, k, k2)
        prefixes.append(t)
        t = t @ f
    return t, prefixes


def observation_residual(model: ChainModel, landmark: np.ndarray, radius: float, z: np.ndarray,
                         values: gtsam.Values, want_jacobians: bool
                         ) -> tuple[np.ndarray, np.ndarray | None, list[np.ndarray], np.ndarray | None]:
    """Residual h − z (m, camera frame) and Jacobians w.r.t. the landmark, each term and the radius."""
    t, prefixes = chain_pose(model, values)
    rot = t[:3, :3]
    p = rot.T @ (landmark - t[:3, 3])
    n = float(np.linalg.norm(p))
    u = p / n
    r = p - radius * u - z
    if not want_jacobians:
        return r, None, [], None
    dh_dp = I3 - (radius / n) * (I3 - np.outer(u, u))
    dh_dl = dh_dp @ rot.T
    terms = []
    for term, pre, k in zip(model.terms, prefixes, model.skews):
        rp = pre[:3, :3]
        m = rp.T @ (landmark - pre[:3, 3])
        g = dh_dl @ rp  # dh/d(point in frame P_i)
        if term.kind == POSE:
            terms.append(np.hstack([g @ se3.skew(m), -g]))
        elif term.kind == REVOLUTE:
            terms.append((g @ (-(k @ m)))[:, None])  # [m]x a = −[a]x m
        else:
            terms.append((-(g @ term.axis))[:, None])
    return r, dh_dl, terms, -u[:, None]


def observation_factor(noise: gtsam.noiseModel.Base, landmark_key: int, model: ChainModel, z: np.ndarray,
                       radius: float | int) -> gtsam.CustomFactor:
    """``radius``: a fixed surface offset (float, m) or the key of a radius variable (int)."""
    radius_key = radius if isinstance(radius, int) and not isinstance(radius, bool) else None
    fixed_radius = 0.0 if radius_key is not None else float(radius)
    factor_keys = [landmark_key] + [t.key for t in model.terms] + ([radius_key] if radius_key is not None else [])
    z = np.asarray(z, dtype=np.float64)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray:
        rho = float(values.atVector(radius_key)[0]) if radius_key is not None else fixed_radius
        r, dl, dterms, drho = observation_residual(model, values.atPoint3(landmark_key), rho, z, values,
                                                   H is not None)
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


def view_covariance(noise: NoiseConfig, z: np.ndarray, n: int) -> np.ndarray:
    """Covariance (m², camera frame) of a view's mean point over ``n`` frames.

    Per frame: isotropic σ², or stereo σ_lat² across the ray plus σ_range(r)² = (a + b·r²)² along it;
    divided by n, plus the per-view part view_sigma²·I that does not average down.
    """
    r = float(np.linalg.norm(z))
    if noise.model == "isotropic":
        frame = noise.sigma**2 * np.eye(3)
    else:
        u = z / r
        uu = np.outer(u, u)
        frame = noise.sigma_lateral**2 * (np.eye(3) - uu) + (noise.range_a + noise.range_b * r * r) ** 2 * uu
    return frame / max(n, 1) + noise.view_sigma**2 * np.eye(3)
