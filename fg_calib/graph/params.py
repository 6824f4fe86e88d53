"""Calibration parameters as GTSAM variables, with their bounded priors (MAP estimation).

An origin offset is a Pose3 Δ whose tangent is GTSAM's ``[ω, v]`` (rotation first); the config's
axes map onto it as roll/pitch/yaw → ω and x/y/z → v. Locked axes get a near-zero-sigma prior so the
variable keeps its dimension; free axes get N(0, σ_prior) plus a barrier that is zero inside the
bound and rises steeply past it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import gtsam
import numpy as np

from fg_calib.config import AXES, Config
from fg_calib.errors import ParameterError
from fg_calib.graph import keys
from fg_calib.robot import KinematicTree

TANGENT = {"roll": 0, "pitch": 1, "yaw": 2, "x": 3, "y": 4, "z": 5}
LOCKED_SIGMA = 1e-7  # m or rad: "locked" axes are held at zero by this prior
BARRIER_STEEPNESS = 0.01  # barrier residual is 1 sigma at 1% of the bound past it


@dataclass(frozen=True)
class ParamSpec:
    index: int
    joint: str
    kind: str  # origin | angle
    free: tuple[str, ...]  # config axes (origin) or ("angle",)
    key: int
    name: str  # the key of this parameter in calibration.yaml
    prior_sigma: np.ndarray  # per free axis (m or rad)
    bound: np.ndarray  # per free axis (m or rad)
    joint_type: str

    @property
    def dim(self) -> int:
        return 6 if self.kind == "origin" else 1

    @property
    def tangent(self) -> np.ndarray:
        """Indices of the free axes in the variable's tangent vector."""
        return np.array([TANGENT[a] for a in self.free]) if self.kind == "origin" else np.array([0])

    @property
    def axis_names(self) -> list[str]:
        return [f"{self.joint}.{a}" for a in self.free]

    @property
    def locked(self) -> np.ndarray:
        """Indices of the locked axes in the tangent vector (none for an angle offset)."""
        if self.kind != "origin":
            return np.zeros(0, dtype=int)
        free = set(self.tangent.tolist())
        return np.array([i for i in sorted(TANGENT.values()) if i not in free], dtype=int)

    # The variable's manifold, in one place: a Pose3 Δ (tangent [ω, v], retracted on the right) for
    # an origin offset, a 1-vector δ for an angle offset. Nothing outside fg_calib/graph needs to know
    # which GTSAM type holds a parameter.

    def zero(self) -> gtsam.Pose3 | np.ndarray:
        """The GTSAM value of no offset (identity Δ, or δ = 0)."""
        return gtsam.Pose3() if self.kind == "origin" else np.zeros(1)

    def value(self, values: gtsam.Values) -> np.ndarray:
        """The current value as plain numbers: the 4x4 matrix of Δ, or the 1-vector δ."""
        if self.kind == "origin":
            return np.asarray(values.atPose3(self.key).matrix(), dtype=np.float64)
        return np.asarray(values.atVector(self.key), dtype=np.float64)

    def logmap(self, values: gtsam.Values) -> np.ndarray:
        """Full tangent coordinates of the current value (Pose3 logmap [ω, v], or δ)."""
        if self.kind == "origin":
            return np.asarray(gtsam.Pose3.Logmap(values.atPose3(self.key)), dtype=np.float64)
        return np.asarray(values.atVector(self.key), dtype=np.float64)

    def logmap_of(self, value: np.ndarray | float) -> np.ndarray:
        """Full tangent coordinates of a plain value (a 4x4 Δ matrix, or δ)."""
        if self.kind == "origin":
            return np.asarray(gtsam.Pose3.Logmap(gtsam.Pose3(np.asarray(value, dtype=np.float64))),
                              dtype=np.float64)
        return np.asarray(value, dtype=np.float64).reshape(1)

    def local(self, values: gtsam.Values) -> np.ndarray:
        """Free-axis coordinates of the current value (Pose3 logmap components, or δ)."""
        return self.logmap(values)[self.tangent]

    def local_of(self, value: np.ndarray | float) -> np.ndarray:
        """Free-axis coordinates of a plain value (a 4x4 Δ matrix, or δ)."""
        return self.logmap_of(value)[self.tangent]

    def local_derivative(self, xi: np.ndarray, axes: np.ndarray | None = None) -> np.ndarray:
        """∂(tangent coordinates ``axes``, default the free ones)/∂ε at Exp(ξ)·Exp(ε): rows of
        Pose3.LogmapDerivative(ξ) for an origin offset, of the identity for an angle offset."""
        rows = self.tangent if axes is None else axes
        if self.kind == "origin":
            return np.asarray(gtsam.Pose3.LogmapDerivative(xi), dtype=np.float64)[rows]
        return np.eye(1)[rows]

    def insert(self, values: gtsam.Values, local: np.ndarray | None = None) -> None:
        """Insert the variable at zero offset, or at free-axis coordinates ``local``."""
        x = np.zeros(self.dim)
        if local is not None:
            x[self.tangent] = local
        if self.kind == "origin":
            values.insert(self.key, gtsam.Pose3.Expmap(x))
        else:
            values.insert(self.key, x)


def parameter_specs(cfg: Config, tree: KinematicTree) -> list[ParamSpec]:
    bound_t, bound_r = cfg.priors.bounds
    specs: list[ParamSpec] = []
    both = {j for p in cfg.parameters for j in p.joints if p.offset == "origin"} & {
        j for p in cfg.parameters for j in p.joints if p.offset == "angle"}
    for i, p in enumerate(cfg.parameters):
        for joint_name in p.joints:
            joint = tree.joint(joint_name, f"parameters[{i}]")
            k = len(specs)
            if p.offset == "angle":
                if not joint.movable:
                    raise ParameterError(f"parameters[{i}]: joint {joint_name!r} is {joint.type}: it has no "
                                         "angle; use 'offset: origin' to calibrate its mount",
                                         key=f"parameters[{i}]", joint=joint_name)
                if joint.mimic is not None:
                    raise ParameterError(f"parameters[{i}]: joint {joint_name!r} mimics {joint.mimic[0]!r}: "
                                         "calibrate the source joint's angle instead", key=f"parameters[{i}]",
                                         joint=joint_name)
                prismatic = joint.type == "prismatic"
                sig_t, sig_r = p.prior_translation or cfg.priors.translation, p.prior_rotation or cfg.priors.rotation
                sigma = np.array([sig_t if prismatic else sig_r])
                bound = np.array([(p.prior_translation or bound_t) if prismatic else (p.prior_rotation or bound_r)])
                name = f"{joint_name}.angle" if joint_name in both else joint_name
                specs.append(ParamSpec(k, joint_name, "angle", ("angle",), keys.A(k), name, sigma, bound,
                                       joint.type))
            else:
                free = tuple(a for a in AXES if a in p.free)
                rot = np.array([a in ("roll", "pitch", "yaw") for a in free])
                sigma = np.where(rot, p.prior_rotation or cfg.priors.rotation,
                                 p.prior_translation or cfg.priors.translation)
                bound = np.where(rot, p.prior_rotation or bound_r, p.prior_translation or bound_t)
                specs.append(ParamSpec(k, joint_name, "origin", free, keys.O(k), joint_name, sigma, bound,
                                       joint.type))
    return specs + landmark_specs(cfg, tree, len(specs), {s.joint for s in specs if s.kind == "origin"})


def landmark_specs(cfg: Config, tree: KinematicTree, first: int, origins: set[str]) -> list[ParamSpec]:
    """The estimated axes of each attached landmark (``landmarks[].free``) as an origin offset of its
    joint ``<name>_joint`` (robot.with_landmarks), indices from ``first``; prior sigma and bound the
    landmark's ``prior_*`` where given, else the ``priors:`` ones."""
    bound_t, bound_r = cfg.priors.bounds
    tree = tree.with_landmarks(cfg.landmarks)
    out: list[ParamSpec] = []
    for i, lm in enumerate(cfg.landmarks):
        if lm.kind != "attached" or not lm.free:
            continue
        if lm.joint in origins:
            raise ParameterError(f"landmarks[{i}].free: joint {lm.joint!r} also has an origin offset in parameters: "
                                 "give its free axes in one place (the landmark's 'free')", key=f"landmarks[{i}].free",
                                 joint=lm.joint)
        k = first + len(out)
        free = tuple(a for a in AXES if a in lm.free)
        rot = np.array([a in ("roll", "pitch", "yaw") for a in free])
        sig_t, sig_r = lm.prior_translation or cfg.priors.translation, lm.prior_rotation or cfg.priors.rotation
        sigma = np.where(rot, sig_r, sig_t)
        bound = np.where(rot, lm.prior_rotation or bound_r, lm.prior_translation or bound_t)
        out.append(ParamSpec(k, lm.joint, "origin", free, keys.O(k), lm.joint, sigma, bound, "fixed"))
    return out


def axis_names(specs: Sequence[ParamSpec]) -> list[str]:
    return [n for s in specs for n in s.axis_names]


def prior_sigmas(specs: Sequence[ParamSpec]) -> np.ndarray:
    return np.concatenate([s.prior_sigma for s in specs]) if specs else np.zeros(0)


def with_zero(values: gtsam.Values, specs: Sequence[ParamSpec]) -> gtsam.Values:
    """A copy of ``values`` with ``specs`` added at zero offset (e.g. held parameters, as variables)."""
    out = gtsam.Values(values)
    for s in specs:
        out.insert(s.key, s.zero())
    return out


def prior_factor(spec: ParamSpec, mean: np.ndarray | None = None) -> gtsam.NonlinearFactor:
    """N(mean, σ_prior) on free axes (mean 0 unless given), near-zero sigma on locked axes."""
    x = np.zeros(spec.dim)
    if mean is not None:
        x[spec.tangent] = mean
    sigmas = np.full(spec.dim, LOCKED_SIGMA)
    sigmas[spec.tangent] = spec.prior_sigma
    noise = gtsam.noiseModel.Diagonal.Sigmas(sigmas)
    if spec.kind == "origin":
        return gtsam.PriorFactorPose3(spec.key, gtsam.Pose3.Expmap(x), noise)
    return gtsam.PriorFactorVector(spec.key, x, noise)


def barrier_error(spec: ParamSpec, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Barrier residual on the free axes and its Jacobian w.r.t. the variable's tangent.

    ``xi`` is the full tangent (Pose3 logmap, or δ). Residual_i = max(0, |x_i| − b_i) / (s·b_i).
    """
    x = xi[spec.tangent]
    scale = BARRIER_STEEPNESS * spec.bound
    over = np.abs(x) - spec.bound
    active = over > 0
    r = np.where(active, over / scale, 0.0)
    jac = np.where(active, np.sign(x) / scale, 0.0)[:, None] * spec.local_derivative(xi)
    return r, jac


def barrier_factor(spec: ParamSpec) -> gtsam.CustomFactor:
    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray:
        r, jac = barrier_error(spec, spec.logmap(values))
        if H is not None:
            H[0] = np.ascontiguousarray(jac, dtype=np.float64).reshape(len(spec.free), spec.dim)
        return r

    noise = gtsam.noiseModel.Unit.Create(len(spec.free))
    return gtsam.CustomFactor(noise, [spec.key], error)
