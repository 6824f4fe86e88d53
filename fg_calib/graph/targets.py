"""The generic observation factor: any landmark kind seen through a camera chain, with analytic Jacobians
(docs/model.md, "Fixed and attached landmarks").

**Geometry.** Everything a camera sees is the pose of a target in its frame,

    G = cam_T_target = base_T_cam(q; Δ, δ)⁻¹ · base_T_target,

with base_T_target one of (:class:`Target`)

* ``chain``: an attached landmark, the chain base → target frame ``<name>`` at the view's joint vector (a
  ChainModel whose terms are that chain's offsets, the target joint's own Pose3 Δ among them when its
  axes are estimated);
* ``pose``: a fixed rigid target, a Pose3 variable T;
* ``point``: a fixed (or free) point, a Point3 variable X, as the pose [I, X] (no orientation).

A target point m (target frame, m) is seen at p = G·m (for a point target m = 0, so p = R_cᵀ(X − t_c),
today's factors.observation_residual).

**Jacobians.** Right perturbations of G, G·Exp(ε) with ε = [ω, v] (GTSAM's Pose3 tangent), per variable.
For a term i of a chain with prefix P_i (the product through the term, factors.ChainEval.prefixes) and
basis B_i (I₆ for a Pose3 Δ, [a; 0] for a revolute δ, [0; a] for a prismatic δ, a the joint axis):

* camera chain: ∂ε/∂ξ_i = −Ad(T_t⁻¹·P_i)·B_i,
* target chain: ∂ε/∂ξ_i = +Ad(T_t⁻¹·P_i)·B_i,

with T_t = base_T_target and Ad_T = [[R, 0], [[t]×R, R]]; a Pose3 target variable gives I₆, a Point3
variable [0; I₃]. A key on both chains (a joint before they branch) gets the sum: zero for a shared
prefix, as G does not depend on it. A point: ∂p/∂ε = R_G·[−[m]×, I].

**Measurements (the plug-in contract).** A :class:`Measurement` turns the relative pose into a residual:
``dim`` (rows), ``keys`` (its own variables, e.g. a radius or intrinsics; after the geometry's keys) and
``residual(rel, values, want_jacobians) -> (r, {key: ∂r/∂key})`` where ``rel`` is a :class:`Relative`
(G and ∂ε/∂key per geometry key) and ∂r/∂key has shape (dim, the key's tangent dim). Chain rule through
:func:`camera_point` for anything measured at a point (``dr/dp · dp/dkey``), directly through
``rel.jacobians`` for a relative pose. :class:`PointMeasurement` is the 3-D point h(p) = p − ρ·p/‖p‖,
r = h − z; a pixel measurement is uv = project(p; intrinsics), a pose measurement Log(z⁻¹·G) (6 rows, its
Jacobian J_r⁻¹ times ``rel.jacobians``). :func:`target_factor` wraps a :class:`TargetObservation` (camera
chain, target, measurement, whitening) into one gtsam CustomFactor with the given noise model.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import gtsam
import numpy as np

from fg_calib import se3
from fg_calib.graph.factors import POSE, PRISMATIC, ChainCache, ChainModel, chain_eval

TARGET_KINDS = ("chain", "pose", "point")
I3 = np.eye(3)
POINT_BASIS = np.vstack([np.zeros((3, 3)), I3])  # ∂ε/∂X of a Point3 target: [0; I]


@dataclass(frozen=True)
class Target:
    """base_T_target: an attached landmark's chain (``chain``), a Pose3 variable (``pose``, ``key``) or
    a Point3 variable (``point``, ``key``)."""

    kind: str  # chain | pose | point
    chain: ChainModel | None = None
    key: int | None = None

    def __post_init__(self) -> None:
        if self.kind not in TARGET_KINDS or (self.kind == "chain") != (self.chain is not None) or \
                (self.kind != "chain") != (self.key is not None):
            raise ValueError(f"a {self.kind!r} target needs {'a chain' if self.kind == 'chain' else 'a key'}")

    @property
    def keys(self) -> list[int]:
        return [t.key for t in self.chain.terms] if self.chain is not None else [int(self.key or 0)]


def chain_target(model: ChainModel) -> Target:
    return Target("chain", chain=model)


def pose_target(key: int) -> Target:
    return Target("pose", key=key)


def point_target(key: int) -> Target:
    return Target("point", key=key)


@dataclass(frozen=True)
class Relative:
    """G = cam_T_target at some values and, when asked, ∂ε/∂(each geometry key's tangent), ε G's right
    perturbation (6, dim): the input of every :class:`Measurement`."""

    pose: np.ndarray  # 4x4
    jacobians: dict[int, np.ndarray]  # key -> (6, dim); empty when not asked


def adjoint(t: np.ndarray) -> np.ndarray:
    """Ad_T for GTSAM's [ω, v] tangent: [[R, 0], [[t]×R, R]]."""
    r = t[:3, :3]
    out = np.zeros((6, 6))
    out[:3, :3] = r
    out[3:, 3:] = r
    out[3:, :3] = se3.skew(t[:3, 3]) @ r
    return out


def term_basis(kind: int, axis: np.ndarray) -> np.ndarray:
    """A chain term's tangent in the frame of its prefix: I₆ (Pose3 Δ), [a; 0] (revolute), [0; a] (prismatic)."""
    if kind == POSE:
        return np.eye(6)
    out = np.zeros((6, 1))
    if kind == PRISMATIC:
        out[3:, 0] = axis
    else:
        out[:3, 0] = axis
    return out


def _add(jac: dict[int, np.ndarray], key: int, block: np.ndarray) -> None:
    jac[key] = jac[key] + block if key in jac else block


def target_pose(target: Target, values: gtsam.Values, cache: ChainCache | None = None) -> np.ndarray:
    """base_T_target (4x4) at ``values``."""
    if target.kind == "chain":
        assert target.chain is not None
        return chain_eval(target.chain, values, cache).base_T_camera
    key = int(target.key or 0)
    if target.kind == "pose":
        return np.asarray(values.atPose3(key).matrix(), dtype=np.float64)
    return se3.transform(translation=np.asarray(values.atPoint3(key), dtype=np.float64))


def relative_pose(camera: ChainModel, target: Target, values: gtsam.Values, want_jacobians: bool,
                  cache: ChainCache | None = None) -> Relative:
    """G = base_T_cam⁻¹·base_T_target and its right-perturbation Jacobians (module docstring)."""
    cam = chain_eval(camera, values, cache)
    tgt = chain_eval(target.chain, values, cache) if target.chain is not None else None
    t_t = tgt.base_T_camera if tgt is not None else target_pose(target, values)
    g = se3.inverse(cam.base_T_camera) @ t_t
    jac: dict[int, np.ndarray] = {}
    if not want_jacobians:
        return Relative(g, jac)
    inv_t = se3.inverse(t_t)
    for term, prefix in zip(camera.terms, cam.prefixes):
        _add(jac, term.key, -adjoint(inv_t @ prefix) @ term_basis(term.kind, term.axis))
    if tgt is not None:
        assert target.chain is not None
        for term, prefix in zip(target.chain.terms, tgt.prefixes):
            _add(jac, term.key, adjoint(inv_t @ prefix) @ term_basis(term.kind, term.axis))
    elif target.kind == "pose":
        _add(jac, int(target.key or 0), np.eye(6))
    else:
        _add(jac, int(target.key or 0), POINT_BASIS.copy())
    return Relative(g, jac)


def camera_point(rel: Relative, m: np.ndarray) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """p = G·m (camera frame, m) for a target point ``m`` (target frame, m), and ∂p/∂key (3, dim) from
    ``rel.jacobians`` (empty when those were not asked for)."""
    r = rel.pose[:3, :3]
    p = r @ m + rel.pose[:3, 3]
    if not rel.jacobians:
        return p, {}
    dp = np.hstack([-r @ se3.skew(m), r])  # ∂p/∂ε
    return p, {k: dp @ j for k, j in rel.jacobians.items()}


class Measurement(Protocol):
    """What a camera measures of a target, as a function of the relative pose (module docstring)."""

    @property
    def dim(self) -> int: ...

    @property
    def keys(self) -> tuple[int, ...]: ...

    def residual(self, rel: Relative, values: gtsam.Values,
                 want_jacobians: bool) -> tuple[np.ndarray, dict[int, np.ndarray]]: ...


@dataclass(frozen=True)
class PointMeasurement:
    """A 3-D point ``z`` (camera frame, m) of the target point ``point`` (target frame, m), pushed out by
    the surface offset ρ along the ray: r = p − ρ·p/‖p‖ − z; ρ fixed (``radius``, m) or the variable
    ``radius_key``."""

    z: np.ndarray
    point: np.ndarray
    radius: float = 0.0
    radius_key: int | None = None

    @property
    def dim(self) -> int:
        return 3

    @property
    def keys(self) -> tuple[int, ...]:
        return () if self.radius_key is None else (self.radius_key,)

    def residual(self, rel: Relative, values: gtsam.Values,
                 want_jacobians: bool) -> tuple[np.ndarray, dict[int, np.ndarray]]:
        p, dp = camera_point(rel, self.point)
        rho = float(values.atVector(self.radius_key)[0]) if self.radius_key is not None else self.radius
        n = math.sqrt(float(p @ p))
        u = p / n
        r = p - rho * u - self.z
        if not want_jacobians:
            return r, {}
        c = rho / n
        dh = (1.0 - c) * I3 + c * np.outer(u, u)  # ∂h/∂p
        out = {k: dh @ j for k, j in dp.items()}
        if self.radius_key is not None:
            _add(out, self.radius_key, -u[:, None])
        return r, out


@dataclass(frozen=True)
class TargetObservation:
    """One view of a target: the camera chain at the view's joints, the target, what is measured, and
    the whitening W (Wᵀ W = Σ⁻¹, in the measurement's units)."""

    camera: ChainModel
    target: Target
    measurement: Measurement
    sqrt_info: np.ndarray  # (dim, dim)

    @property
    def keys(self) -> list[int]:
        """The factor's keys: the camera chain's terms, the target's, the measurement's (each once)."""
        return list(dict.fromkeys([t.key for t in self.camera.terms] + self.target.keys
                                  + list(self.measurement.keys)))

    def evaluate(self, values: gtsam.Values, want_jacobians: bool,
                 cache: ChainCache | None = None) -> tuple[np.ndarray, list[np.ndarray]]:
        """The unwhitened residual and, when asked, its Jacobian per key of :attr:`keys` (a measurement
        returns one for each of its keys; a joint shared by both chains gets its cancelled sum)."""
        rel = relative_pose(self.camera, self.target, values, want_jacobians, cache)
        r, jac = self.measurement.residual(rel, values, want_jacobians)
        if not want_jacobians:
            return r, []
        return r, [np.ascontiguousarray(jac[k], dtype=np.float64) for k in self.keys]


def target_factor(obs: TargetObservation, noise: gtsam.noiseModel.Base,
                  cache: ChainCache | None = None) -> gtsam.CustomFactor:
    """``obs`` as one CustomFactor over ``obs.keys`` with ``noise`` (e.g. Robust(kernel,
    Gaussian.SqrtInformation(obs.sqrt_info)))."""

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray:
        r, jac = obs.evaluate(values, H is not None, cache)
        if H is not None:
            for i, j in enumerate(jac):
                H[i] = j
        return r

    return gtsam.CustomFactor(noise, obs.keys, error)


def whitened(observations: Sequence[TargetObservation], values: gtsam.Values) -> np.ndarray:
    """All observations' whitened residuals W·r, concatenated (no robust weights)."""
    parts = [o.sqrt_info @ o.evaluate(values, False)[0] for o in observations]
    return np.concatenate(parts) if parts else np.zeros(0)
