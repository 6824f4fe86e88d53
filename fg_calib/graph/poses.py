"""The 6-DOF pose observation: a camera measures a target's pose, with analytic Jacobians
(docs/model.md, "Pose observations").

The camera chain gives ``C = base_T_cam(q_cam)``, the target ``T = base_T_target``: the product of the target's
own chain (an attached target: the chain to its link, then its mount ``<name>_joint`` whose estimated axes are
an origin offset) or a fixed landmark's Pose3 ``L``. The predicted measurement is ``Ĉ = C⁻¹ · T``
(camera_T_target) and the residual

    r = Log(z⁻¹ · C⁻¹ · T)     (6-vector [ω, v]: rad, m; GTSAM's Pose3 tangent order)

so r = 0 when the prediction equals the measurement z and, for small errors, ω is the rotation error in
the target frame and v the position error in the target frame.

Jacobians. A chain is ``F0 · V1 · F1 · … · Vk · Fk`` (graph/factors.py); perturbing term i by ε moves it to
``P_i · Exp(G_i ε) · P_i⁻¹ · (chain)`` with ``P_i = F0 V1 … Vi`` and the generator ``G_i``: the 6x6 identity for
a Pose3 term (retracted on the right), ``[a; 0]`` for a revolute angle offset, ``[0; a]`` for a prismatic one
(a the joint axis in P_i's frame). With ``E = z⁻¹ C⁻¹ T`` and ``Jr⁻¹(r)`` the inverse right Jacobian of
Log (``Log(E · Exp(η)) ≈ r + Jr⁻¹(r) η``):

* a target-chain term: ``T → T · Exp(Ad(T⁻¹ P_i) G_i ε)``, so ``∂r/∂ε = Jr⁻¹(r) · Ad(T⁻¹ P_i) · G_i``;
* a camera-chain term: ``C⁻¹ → Exp(−Ad(T⁻¹ P_i)…)``: ``E → E · Exp(−Ad(T⁻¹ P_i) G_i ε)``, so
  ``∂r/∂ε = −Jr⁻¹(r) · Ad(T⁻¹ P_i) · G_i``;
* a fixed target's Pose3 L (T = L, retracted on the right): ``∂r/∂ε = Jr⁻¹(r)``.

Ad is GTSAM's adjoint for [ω, v]: ``Ad(R, t) = [[R, 0], [[t]× R, R]]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import gtsam
import numpy as np

from fg_calib import se3
from fg_calib.config import NoiseConfig
from fg_calib.graph.factors import POSE, REVOLUTE, ChainCache, ChainEval, ChainModel, chain_eval
from fg_calib.graph.targets import Relative, TargetObservation, relative_pose


def adjoint(t: np.ndarray) -> np.ndarray:
    """6x6 adjoint of a 4x4 transform for tangent vectors [ω, v] (GTSAM's Pose3::AdjointMap)."""
    rot, trans = t[:3, :3], t[:3, 3]
    out = np.zeros((6, 6))
    out[:3, :3] = rot
    out[3:, 3:] = rot
    out[3:, :3] = se3.skew(trans) @ rot
    return out


def generator(model: ChainModel, i: int) -> np.ndarray:
    """G_i: how term i's tangent moves its frame P_i (6 x dim)."""
    term = model.terms[i]
    if term.kind == POSE:
        return np.eye(6)
    g = np.zeros((6, 1))
    if term.kind == REVOLUTE:
        g[:3, 0] = term.axis
    else:
        g[3:, 0] = term.axis
    return g


def inverse(t: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = t[:3, :3].T
    out[:3, 3] = -t[:3, :3].T @ t[:3, 3]
    return out


def log_pose(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Log of a 4x4 transform ([ω, v]) and the inverse right Jacobian Jr⁻¹ at it."""
    pose = gtsam.Pose3(t)
    return np.asarray(gtsam.Pose3.Logmap(pose)), np.asarray(gtsam.Pose3.LogmapDerivative(pose))


@dataclass(frozen=True)
class PoseResidual:
    residual: np.ndarray  # (6,) [ω, v]: rad, m
    camera: list[np.ndarray]  # per camera-chain term: 6 x dim
    target: list[np.ndarray]  # per target-chain term: 6 x dim
    landmark: np.ndarray | None  # 6x6 for a fixed target's Pose3, else None


def pose_residual(camera: ChainEval, camera_model: ChainModel, target: ChainEval | np.ndarray,
                  target_model: ChainModel | None, z: np.ndarray, want_jacobians: bool) -> PoseResidual:
    """r = Log(z⁻¹ C⁻¹ T) and its Jacobians (module docstring). ``target``: the target chain's evaluation
    (``target_model`` its model), or a fixed target's 4x4 base_T_target (``target_model`` None)."""
    c = camera.base_T_camera
    t = target if isinstance(target, np.ndarray) else target.base_T_camera
    e = inverse(z) @ inverse(c) @ t
    r, jr_inv = log_pose(e)
    if not want_jacobians:
        return PoseResidual(r, [], [], None)
    t_inv = inverse(t)

    def blocks(ev: ChainEval, model: ChainModel, sign: float) -> list[np.ndarray]:
        return [sign * jr_inv @ adjoint(t_inv @ pre) @ generator(model, i) for i, pre in enumerate(ev.prefixes)]

    cam_blocks = blocks(camera, camera_model, -1.0)
    if isinstance(target, np.ndarray):
        return PoseResidual(r, cam_blocks, [], jr_inv)
    assert target_model is not None
    return PoseResidual(r, cam_blocks, blocks(target, target_model, 1.0), None)


def pose_covariance(noise: NoiseConfig) -> np.ndarray:
    """6x6 covariance of a pose measurement in the residual's order [ω, v] (rad², m²)."""
    return np.diag([noise.pose_rotation**2] * 3 + [noise.pose_position**2] * 3)


def pose_factor(noise: gtsam.noiseModel.Base, camera_model: ChainModel, target_model: ChainModel | None,
                landmark_key: int | None, z: np.ndarray, cache: ChainCache | None = None) -> gtsam.CustomFactor:
    """A pose observation as a factor over the camera chain's terms, then the target chain's terms (an
    attached target) or the fixed target's Pose3 ``landmark_key``. A variable on both chains (a shared
    joint) gets the sum of its two blocks."""
    z = np.asarray(z, dtype=np.float64)
    if (target_model is None) == (landmark_key is None):
        raise ValueError("give exactly one of target_model (an attached target) or landmark_key (a fixed one)")
    order: list[int] = []
    for key in [t.key for t in camera_model.terms] + (
            [t.key for t in target_model.terms] if target_model is not None else [landmark_key]):
        assert key is not None
        if key not in order:
            order.append(key)
    slot = {k: i for i, k in enumerate(order)}

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray:
        cam = chain_eval(camera_model, values, cache)
        if target_model is not None:
            res = pose_residual(cam, camera_model, chain_eval(target_model, values, cache), target_model, z,
                                H is not None)
        else:
            assert landmark_key is not None
            res = pose_residual(cam, camera_model, values.atPose3(landmark_key).matrix(), None, z, H is not None)
        if H is not None:
            blocks: dict[int, np.ndarray] = {}
            pairs: list[tuple[int, np.ndarray]] = [(t.key, b) for t, b in zip(camera_model.terms, res.camera)]
            if target_model is not None:
                pairs += [(t.key, b) for t, b in zip(target_model.terms, res.target)]
            else:
                assert res.landmark is not None and landmark_key is not None
                pairs.append((landmark_key, res.landmark))
            for key, b in pairs:
                blocks[slot[key]] = blocks[slot[key]] + b if slot[key] in blocks else b
            for i in range(len(order)):
                H[i] = np.ascontiguousarray(blocks[i])
        return res.residual

    return gtsam.CustomFactor(noise, order, error)


def relative_poses(camera: Sequence[np.ndarray], target: Sequence[np.ndarray]) -> np.ndarray:
    """(n, 4, 4) camera_T_target = base_T_cam⁻¹ · base_T_target per pair."""
    return np.array([inverse(c) @ t for c, t in zip(camera, target)]).reshape(-1, 4, 4)


def pose_differences(predicted: np.ndarray, measured: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pair of (n, 4, 4) camera_T_target: position difference ‖t_meas − t̂‖ (m) and orientation difference
    2·acos|q̂·q_meas| (rad), the angle of R̂ᵀ R_meas (industrial_calibration's metrics)."""
    pos = np.linalg.norm(measured[:, :3, 3] - predicted[:, :3, 3], axis=1)
    rel = np.einsum("nji,njk->nik", predicted[:, :3, :3], measured[:, :3, :3])
    cos = (np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0
    # atan2 of sine and cosine keeps full precision at small angles, where acos of the trace does not
    sin = 0.5 * np.linalg.norm(np.stack([rel[:, 2, 1] - rel[:, 1, 2], rel[:, 0, 2] - rel[:, 2, 0],
                                         rel[:, 1, 0] - rel[:, 0, 1]], axis=1), axis=1)
    return pos, np.arctan2(sin, cos)


@dataclass(frozen=True)
class PoseMeasurement:
    """graph/targets.py's measurement plug-in for a 6-DOF pose ``z`` (4x4 camera_T_target): r = Log(z⁻¹·G)
    with G = cam_T_target, and ∂r/∂key = Jr⁻¹(r)·∂ε/∂key from the relative pose's right-perturbation
    Jacobians (the module docstring's formulas, factored through G)."""

    z: np.ndarray

    @property
    def dim(self) -> int:
        return 6

    @property
    def keys(self) -> tuple[int, ...]:
        return ()

    def residual(self, rel: Relative, values: gtsam.Values,
                 want_jacobians: bool) -> tuple[np.ndarray, dict[int, np.ndarray]]:
        r, jr_inv = log_pose(inverse(self.z) @ rel.pose)
        if not want_jacobians:
            return r, {}
        return r, {k: jr_inv @ j for k, j in rel.jacobians.items()}


def pose_sqrt_information(noise: NoiseConfig) -> np.ndarray:
    """W (Wᵀ W = Σ⁻¹) of :func:`pose_covariance`: diag(1/σ_rot ×3, 1/σ_pos ×3)."""
    return np.diag([1.0 / noise.pose_rotation] * 3 + [1.0 / noise.pose_position] * 3)


def observed_pose_differences(observations: Sequence[TargetObservation], values: gtsam.Values,
                              cache: ChainCache | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Of the pose observations among ``observations``: their indices in it, and the position (m) and
    orientation (rad) differences between measured and predicted camera_T_target (:func:`pose_differences`)."""
    found = [(i, o, o.measurement) for i, o in enumerate(observations) if isinstance(o.measurement, PoseMeasurement)]
    if not found:
        return np.zeros(0, dtype=int), np.zeros(0), np.zeros(0)
    predicted = np.array([relative_pose(o.camera, o.target, values, False, cache).pose for _, o, _ in found])
    pos, ang = pose_differences(predicted, np.array([m.z for _, _, m in found]))
    return np.array([i for i, _, _ in found], dtype=int), pos, ang
