"""The thesis's formulation, kept as a comparison row (docs/model.md, "The thesis baseline").

Parameters θ are the configured parameter set as plain numbers: for an origin offset, its free axes
(translations added in the joint frame, rotation composed from per-axis rotations in URDF rpy order,
Δ = T(x, y, z) · Rz(yaw) Ry(pitch) Rx(roll), applied as origin · Δ — the graph's convention, so the
rows compare axis by axis); for an angle offset, δ added to the reported angle. Per matched landmark
and per cross-camera pair of its views the residual is the 3-vector g = p_A(x, θ) − p_B(x, θ) of the
two base-frame centres, each view's point pushed back along its ray by the surface offset. No noise
model, no landmarks, no priors: ``scipy.optimize.least_squares`` from θ = 0, trf/dogbox with the
configured bounds (``priors`` bounds), lm without bounds — exactly what the thesis compared.

Only the stages before this one are used (config, robot, observations, association); the landmarks
are the ones our association produced, so both formulations see the same matches.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import scipy.optimize

from fg_calib import se3
from fg_calib.association import Association, class_radius
from fg_calib.config import AXES, Config
from fg_calib.observations import Dataset
from fg_calib.robot import Joint, KinematicTree, Offsets

Method = Literal["trf", "dogbox", "lm"]
METHODS: tuple[Method, ...] = ("trf", "dogbox", "lm")
ROTATIONS = ("roll", "pitch", "yaw")
AT_BOUND = 1e-3  # relative: an estimate within 0.1% of its bound counts as "at the bound"


@dataclass(frozen=True)
class BaselineAxis:
    """One scalar of the thesis baseline's parameter vector θ, named like the graph's axes (``joint.x``,
    ``joint.angle``); not analysis.Axis, which is keyed by GTSAM variable."""

    name: str
    joint: str
    param: str  # the parameter's key in calibration.yaml (calibration_file.parameter_table naming)
    kind: str  # origin | angle
    axis: str  # x..yaw, or angle
    bound: float  # m or rad


@dataclass(frozen=True)
class BaselineResult:
    method: str
    axes: tuple[BaselineAxis, ...]
    theta: np.ndarray  # estimate, one value per axis
    estimates: dict[str, Any]  # calibration.yaml naming: origin -> {x, y, z, roll, pitch, yaw}; angle -> δ
    offsets: Offsets
    time_s: float
    nfev: int
    status: int  # scipy's status (>0 converged, 0 max_nfev, -1 failure), -2: not run
    message: str
    cost: float  # 0.5 Σ |g|², m²
    pairs: int  # cross-camera view pairs (residual 3-vectors)
    at_bound: tuple[str, ...]  # axes at or beyond their bound
    beyond_bound: tuple[str, ...]  # axes strictly beyond it (only lm, which has no bounds, can do that)

    @property
    def success(self) -> bool:
        return self.status > 0

    def axis_values(self) -> dict[str, float]:
        return {a.name: float(v) for a, v in zip(self.axes, self.theta)}


def parameter_axes(cfg: Config, tree: KinematicTree) -> list[BaselineAxis]:
    """θ's layout: the configured parameters in config order, origin axes in x..yaw order.

    Names match graph.parameter_specs (an angle offset on a joint that also has an origin offset is
    ``joint.angle``); the config must already have passed it (pipeline.prepare checks the joints).
    """
    bound_t, bound_r = cfg.priors.bounds
    both = {j for p in cfg.parameters for j in p.joints if p.offset == "origin"} & {
        j for p in cfg.parameters for j in p.joints if p.offset == "angle"}
    out: list[BaselineAxis] = []
    for p in cfg.parameters:
        for j in p.joints:
            joint = tree.joint(j)
            if p.offset == "angle":
                bound = bound_t if joint.type == "prismatic" else bound_r
                out.append(BaselineAxis(f"{j}.angle", j, f"{j}.angle" if j in both else j, "angle", "angle", bound))
            else:
                for a in AXES:
                    if a in p.free:
                        out.append(BaselineAxis(f"{j}.{a}", j, j, "origin", a, bound_r if a in ROTATIONS else bound_t))
    return out


def offsets_of(axes: Sequence[BaselineAxis], theta: np.ndarray) -> Offsets:
    """θ -> Offsets (locked axes are 0)."""
    origin_vals: dict[str, dict[str, float]] = {}
    angle: dict[str, float] = {}
    for a, v in zip(axes, theta):
        if a.kind == "angle":
            angle[a.joint] = float(v)
        else:
            origin_vals.setdefault(a.joint, {})[a.axis] = float(v)
    origin = {j: se3.xyz_rpy_to_matrix(np.array([d.get(k, 0.0) for k in AXES[:3]]),
                                       np.array([d.get(k, 0.0) for k in AXES[3:]]))
              for j, d in origin_vals.items()}
    return Offsets(origin, angle)


def estimates_of(axes: Sequence[BaselineAxis], offsets: Offsets) -> dict[str, Any]:
    """The calibration_file.parameter_table 'estimate' field of every parameter."""
    out: dict[str, Any] = {}
    for a in axes:
        if a.param in out:
            continue
        if a.kind == "angle":
            out[a.param] = float(offsets.angle[a.joint])
        else:
            out[a.param] = se3.xyz_rpy_dict(offsets.origin[a.joint])
    return out


# -- fast batched forward kinematics -------------------------------------------------------------

@dataclass(frozen=True)
class _CameraBatch:
    """Every view of one camera that takes part in a pair, with what FK needs precomputed."""

    chain: tuple[Joint, ...]
    positions: np.ndarray  # (n, len(chain)) reported positions (0 for fixed joints)
    centres: np.ndarray  # (n, 3) camera-frame object centres (surface point pushed back by the radius)


def _batch_motion(joint: Joint, q: np.ndarray) -> np.ndarray:
    """motion(q) for a batch of positions, (n, 4, 4)."""
    n = len(q)
    t = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    if joint.type == "prismatic":
        t[:, :3, 3] = q[:, None] * joint.axis[None, :]
    else:
        k = se3.skew(joint.axis)
        t[:, :3, :3] = (np.eye(3)[None] + np.sin(q)[:, None, None] * k[None]
                        + (1.0 - np.cos(q))[:, None, None] * (k @ k)[None])
    return t


def _batch_points(batch: _CameraBatch, offsets: Offsets) -> np.ndarray:
    """Base-frame object centres of a camera's views under ``offsets``, (n, 3)."""
    n = len(batch.centres)
    t = np.broadcast_to(np.eye(4), (n, 4, 4))
    for k, j in enumerate(batch.chain):
        fixed = j.origin @ offsets.origin[j.name] if j.name in offsets.origin else j.origin
        t = t @ fixed
        if j.movable:
            t = t @ _batch_motion(j, batch.positions[:, k] + offsets.angle.get(j.name, 0.0))
    return np.einsum("nij,nj->ni", t[:, :3, :3], batch.centres) + t[:, :3, 3]


@dataclass(frozen=True)
class PairProblem:
    """The thesis's residual, precomputed for fast repeated evaluation."""

    axes: tuple[BaselineAxis, ...]
    batches: tuple[_CameraBatch, ...]
    pairs_a: tuple[tuple[int, np.ndarray], ...]  # per camera pair: (camera, row in its batch) of side A
    pairs_b: tuple[tuple[int, np.ndarray], ...]

    @property
    def n_pairs(self) -> int:
        return sum(len(rows) for _, rows in self.pairs_a)

    def residual(self, theta: np.ndarray) -> np.ndarray:
        offsets = offsets_of(self.axes, theta)
        pts = [_batch_points(b, offsets) for b in self.batches]
        parts = [pts[ca][ra] - pts[cb][rb] for (ca, ra), (cb, rb) in zip(self.pairs_a, self.pairs_b)]
        return np.concatenate(parts).ravel() if parts else np.zeros(0)


def pair_problem(cfg: Config, tree: KinematicTree, data: Dataset, assoc: Association,
                 radius: Mapping[str, float] | None = None) -> PairProblem:
    """Every cross-camera pair of views of each landmark. ``radius``: class -> surface offset (m);
    default the config's (class radius, else objects.surface_offset; 0 when it is 'estimate' and the
    class has no radius)."""
    axes = tuple(parameter_axes(cfg, tree))

    def r_of(label: str) -> float:
        if radius is not None:
            return float(radius.get(label, 0.0))
        return class_radius(label, cfg.objects.surface_offset, cfg.objects.classes)

    rows: dict[int, dict[int, int]] = {c: {} for c in range(len(data.cameras))}  # camera -> view -> row
    centres: dict[int, list[np.ndarray]] = {c: [] for c in rows}
    positions: dict[int, list[list[float]]] = {c: [] for c in rows}
    chains = {c: tuple(tree.chain(cam.frame)) for c, cam in enumerate(data.cameras)}
    pairs: dict[tuple[int, int], tuple[list[int], list[int]]] = {}
    for lm in assoc.landmarks:
        rad = r_of(lm.label)
        by_cam: dict[int, list[int]] = {}
        for v in lm.views:
            view = data.views[v]
            c = view.camera
            if v not in rows[c]:
                rows[c][v] = len(centres[c])
                centres[c].append(view.z + rad * view.z / np.linalg.norm(view.z))
                q = dict(zip(data.cameras[c].joints, map(float, view.q)))
                positions[c].append([tree.position(j, q) for j in chains[c]])
            by_cam.setdefault(c, []).append(rows[c][v])
        cams = sorted(by_cam)
        for i, ca in enumerate(cams):
            for cb in cams[i + 1:]:
                ra, rb = pairs.setdefault((ca, cb), ([], []))
                for x in by_cam[ca]:
                    for y in by_cam[cb]:
                        ra.append(x)
                        rb.append(y)
    batches = tuple(_CameraBatch(chains[c],
                                 np.array(positions[c], dtype=np.float64).reshape(len(centres[c]), len(chains[c])),
                                 np.array(centres[c], dtype=np.float64).reshape(-1, 3)) for c in sorted(rows))
    keys = sorted(pairs)
    return PairProblem(axes, batches,
                       tuple((ca, np.array(pairs[(ca, cb)][0], dtype=int)) for ca, cb in keys),
                       tuple((cb, np.array(pairs[(ca, cb)][1], dtype=int)) for ca, cb in keys))


def solve(problem: PairProblem, method: Method = "trf", max_nfev: int | None = None) -> BaselineResult:
    """``least_squares`` from θ = 0 (bounds for trf/dogbox, none for lm), scipy's default tolerances."""
    axes = problem.axes
    n = len(axes)
    m = 3 * problem.n_pairs
    bound = np.array([a.bound for a in axes])
    if method == "lm" and m < n:
        # scipy refuses; the thesis's "lm needs at least #params/3 objects"
        zero = np.zeros(n)
        return BaselineResult(method, axes, zero, estimates_of(axes, offsets_of(axes, zero)), offsets_of(axes, zero),
                              0.0, 0, -2, f"not run: lm needs at least as many residuals ({m}) as parameters ({n})",
                              float("nan"), problem.n_pairs, (), ())
    kwargs: dict[str, Any] = {} if method == "lm" else {"bounds": (-bound, bound)}
    start = time.perf_counter()
    res = scipy.optimize.least_squares(problem.residual, np.zeros(n), method=method, max_nfev=max_nfev, **kwargs)
    elapsed = time.perf_counter() - start
    theta = np.asarray(res.x, dtype=np.float64)
    offsets = offsets_of(axes, theta)
    at = tuple(a.name for a, v in zip(axes, theta) if abs(v) >= a.bound * (1.0 - AT_BOUND))
    beyond = tuple(a.name for a, v in zip(axes, theta) if abs(v) > a.bound * (1.0 + 1e-9))
    return BaselineResult(method, axes, theta, estimates_of(axes, offsets), offsets, elapsed, int(res.nfev),
                          int(res.status), str(res.message), float(res.cost), problem.n_pairs, at, beyond)


def calibrate(cfg: Config, tree: KinematicTree, data: Dataset, assoc: Association, method: Method = "trf",
              radius: Mapping[str, float] | None = None) -> BaselineResult:
    """The thesis's calibration of ``cfg``'s parameters on associated data."""
    return solve(pair_problem(cfg, tree, data, assoc, radius), method)
