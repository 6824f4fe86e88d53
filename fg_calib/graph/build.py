"""Assemble the factor graph: observation factors, parameter priors and barriers, initial values."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, field
from functools import partial
from typing import TypeAlias

import gtsam
import numpy as np

from fg_calib import se3
from fg_calib.association import Association, Landmark, class_radius, target_radius
from fg_calib.camera_model import Intrinsics
from fg_calib.config import TRANSLATION_AXES, ClassConfig, Config, LandmarkConfig
from fg_calib.graph import keys
from fg_calib.graph.batch import SegmentBatch
from fg_calib.graph.factors import (
    ChainCache,
    ChainModel,
    build_chain_model,
    build_chain_models,
    observation_factor,
    view_covariance,
    view_covariances,
)
from fg_calib.graph.marginals import Information, marginal_information
from fg_calib.graph.params import LOCKED_SIGMA, TANGENT, ParamSpec, barrier_factor, prior_factor
from fg_calib.graph.pixels import IntrinsicsVariable, PixelMeasurement, intrinsics_variable, pixel_covariance
from fg_calib.graph.poses import PoseMeasurement, pose_sqrt_information
from fg_calib.graph.segment import (
    CurvatureSwitch,
    Kernel,
    SegmentJacobians,
    SegmentViews,
    segment_evaluate,
    segment_factor,
    segment_views,
)
from fg_calib.graph.targets import (
    Measurement,
    PointMeasurement,
    Target,
    TargetObservation,
    chain_target,
    point_target,
    pose_target,
    target_factor,
    whitened,
)
from fg_calib.observations import Dataset, View, mean_pose
from fg_calib.robot import KinematicTree

UNCONFIGURED_RADIUS = (0.03, 0.02)  # m: prior (mean, sigma) of a class with no radius in objects.classes

# The estimate other layers hand around (a solution, the initial values) and read through ParamSpec
# and Problem, without calling GTSAM themselves.
Values: TypeAlias = gtsam.Values


@dataclass
class Problem:
    """The built graph with everything needed to read results back by name."""

    specs: list[ParamSpec]
    data_graph: gtsam.NonlinearFactorGraph  # the data: one segment factor per still segment and camera
    prior_graph: gtsam.NonlinearFactorGraph  # priors and barriers
    initial: gtsam.Values
    landmark_keys: list[int]
    radius_keys: dict[str, int]  # class label -> key, when radii are estimated
    fixed_radius: dict[str, float]  # class label -> surface offset (m), when not
    radius_prior_sigma: dict[str, float] = field(default_factory=dict)  # class label -> m
    chains: list[ChainModel] = field(default_factory=list)  # per observation
    observations: list[tuple[int, int]] = field(default_factory=list)  # (landmark, view) per factor
    noise_sqrt_info: list[np.ndarray] = field(default_factory=list)  # per observation, 3x3 (1/m)
    # per factor of data_graph (one per still segment and camera, graph/segment.py): its views, and
    # their indices into observations (in the factor's row order)
    segments: list[SegmentViews] = field(default_factory=list)
    segment_rows: list[np.ndarray] = field(default_factory=list)
    kernel: Kernel = field(default_factory=lambda: Kernel("none"))
    # solver.robust_curvature: the segment factors' switch (hand its ``set`` to solve.solve as ``settled``)
    curvature: CurvatureSwitch | None = None
    # fixed and attached landmarks (graph/targets.py), apart from the free observations above: one factor
    # per view in data_graph after the segment factors, with the fixed landmarks' priors after them
    target_observations: list[tuple[int, int]] = field(default_factory=list)  # (Association.targets index, view)
    targets: list[TargetObservation] = field(default_factory=list)  # per target observation
    target_keys: dict[str, int] = field(default_factory=dict)  # fixed landmark name -> its variable's key
    target_unknowns: int = 0  # estimated axes of those variables (for the degrees of freedom)
    # camera frame -> what it sees: "free" (free objects) and the fixed / attached landmarks' configs by name
    # (analysis names the gauges these rigs bring from it)
    observers: dict[str, set[str]] = field(default_factory=dict)
    landmark_configs: dict[str, LandmarkConfig] = field(default_factory=dict)
    # the free landmarks' 2-D (pixel) views (graph/pixels.py), apart from the 3-D ones above: one generic
    # observation factor each in data_graph, after the targets'
    pixel_observations: list[tuple[int, int]] = field(default_factory=list)  # (landmark index, view)
    pixels: list[TargetObservation] = field(default_factory=list)  # per pixel observation
    intrinsics: dict[int, IntrinsicsVariable] = field(default_factory=dict)  # camera index -> refined intrinsics
    # data_graph indices: of each target observation's factor (``targets`` order), and of each fixed
    # landmark's prior (by its variable's key; a fully free landmark has none); incremental.py adds them per scene
    target_factors: list[int] = field(default_factory=list)
    fixed_priors: dict[int, int] = field(default_factory=dict)
    # the segment factors' shared evaluation (graph/batch.py): hand ``prepare`` to solve.solve
    batch: SegmentBatch | None = None
    # data_information's last result: (data graph, its size, keys, a copy of the values, the information)
    information_memo: list[tuple[gtsam.NonlinearFactorGraph, int, tuple[int, ...], gtsam.Values, Information]] = \
        field(default_factory=list, repr=False)

    @property
    def graph(self) -> gtsam.NonlinearFactorGraph:
        g = gtsam.NonlinearFactorGraph()
        g.push_back(self.data_graph)
        g.push_back(self.prior_graph)
        return g

    @property
    def parameter_keys(self) -> list[int]:
        return [s.key for s in self.specs] + list(self.radius_keys.values()) + [v.key for v in self.intrinsics.values()]

    def landmark_positions(self, values: gtsam.Values) -> np.ndarray:
        """(n, 3) landmark positions in the base frame (m), in ``landmark_keys`` order."""
        return np.array([values.atPoint3(k) for k in self.landmark_keys], dtype=np.float64).reshape(-1, 3)

    @property
    def settled(self) -> Callable[[bool], None] | None:
        """solve.solve's ``settled``: the setter of the curvature switch, or None without one."""
        return self.curvature.set if self.curvature is not None else None

    def prepare(self, values: gtsam.Values, jacobians: bool = True) -> AbstractContextManager[None]:
        """The window in which ``graph.linearize(values)`` (with ``jacobians``) or ``graph.error(values)`` of
        this problem's graphs evaluates all segment factors in one pass (SegmentBatch.prepared); the same numbers
        as without it. solve.solve's ``prepare``."""
        return self.batch.prepared(values, jacobians) if self.batch is not None else nullcontext()

    def _batched(self) -> SegmentBatch | None:
        """The batch when it holds exactly ``segments`` (it always does unless someone edited them)."""
        batch = self.batch
        if (batch is not None and self.segments and len(batch.segments) == len(self.segments)
                and all(a is b for a, b in zip(batch.segments, self.segments))):
            return batch
        return None

    def data_information(self, values: gtsam.Values, keys: Sequence[int]) -> Information:
        """marginals.marginal_information(data_graph, values, keys), its segment factors evaluated in one pass.
        The last result is reused while the data graph, the keys and the values (compared exactly) are the
        same: the posterior and the observability analysis both ask for it at the solution."""
        key_tuple = tuple(keys)
        for graph, size, memo_keys, memo_values, info in self.information_memo:
            if (graph is self.data_graph and size == graph.size() and memo_keys == key_tuple
                    and memo_values.equals(values, 0.0)):
                return info
        with self.prepare(values):
            info = marginal_information(self.data_graph, values, keys)
        self.information_memo[:] = [(self.data_graph, self.data_graph.size(), key_tuple, gtsam.Values(values), info)]
        return info

    def observation_residuals(self, values: gtsam.Values) -> np.ndarray:
        """(n_obs, 3) residuals h − z (m, camera frame) in ``observations`` order, unwhitened."""
        out = np.zeros((len(self.observations), 3))
        batch = self._batched()
        if batch is not None:
            out[np.concatenate(self.segment_rows)] = batch.residuals(values)
            return out
        for views, rows in zip(self.segments, self.segment_rows):
            out[rows] = segment_evaluate(views, values, False).residual
        return out

    def segment_jacobians(self, values: gtsam.Values) -> list[SegmentJacobians]:
        """Per segment factor (``segments`` order), its views' unwhitened residuals and Jacobians at ``values``
        (graph.segment.segment_evaluate, all segments in one pass)."""
        batch = self._batched()
        if batch is not None:
            return batch.jacobians(values)
        return [segment_evaluate(views, values, True) for views in self.segments]

    def target_residuals(self, values: gtsam.Values) -> list[np.ndarray]:
        """Per target observation its unwhitened residual (the measurement's units: m for a point)."""
        return [o.evaluate(values, False)[0] for o in self.targets]

    def target_whitened(self, values: gtsam.Values) -> np.ndarray:
        """The target observations' whitened residuals, concatenated (no robust weights)."""
        return whitened(self.targets, values)

    def target_poses(self, values: gtsam.Values) -> dict[str, np.ndarray]:
        """Per fixed landmark its base_T_target (4x4; a point landmark's rotation is the identity)."""
        out = {}
        for name, key in self.target_keys.items():
            if any(o.target.key == key and o.target.kind == "pose" for o in self.targets):
                out[name] = np.asarray(values.atPose3(key).matrix(), dtype=np.float64)
            else:
                out[name] = se3.transform(translation=np.asarray(values.atPoint3(key), dtype=np.float64))
        return out

    @property
    def target_rows(self) -> int:
        """Residual rows of the target observations."""
        return sum(o.measurement.dim for o in self.targets)

    def pixel_residuals(self, values: gtsam.Values) -> np.ndarray:
        """(n, 2) residuals uv − z (px) of the pixel observations, unwhitened, in ``pixel_observations`` order."""
        return np.array([o.evaluate(values, False)[0] for o in self.pixels], dtype=np.float64).reshape(-1, 2)

    def pixel_whitened(self, values: gtsam.Values) -> np.ndarray:
        """(n, 2) whitened residuals of the pixel observations (no robust weights)."""
        return whitened(self.pixels, values).reshape(-1, 2)

    @property
    def data_rows(self) -> int:
        """Residual rows of the target and pixel observations (besides 3 per 3-D observation)."""
        return self.target_rows + 2 * len(self.pixels)

    def intrinsics_values(self, values: gtsam.Values) -> dict[int, np.ndarray]:
        """Camera index -> its refined θ = (fx, fy, cx, cy, D...) at ``values``."""
        return {c: v.theta(values) for c, v in self.intrinsics.items()}

    def solved_intrinsics(self, values: gtsam.Values) -> dict[int, Intrinsics]:
        """Camera index -> its intrinsics at ``values`` (the refined θ, the given model and source) for the
        cameras whose intrinsics are refined: what every projection after the solve must use."""
        return {c: v.intrinsics.with_vector(v.theta(values)) for c, v in self.intrinsics.items()}

    def observation_factor(self, i: int, noise: gtsam.noiseModel.Base | None = None) -> gtsam.CustomFactor:
        """Observation ``i`` as a factor of its own (graph/factors.py), with ``noise`` (default: its
        Gaussian noise with the problem's robust kernel, as one segment factor weighs it)."""
        views, j = self.segment_of(i)
        if noise is None:
            cov = np.linalg.inv(views.sqrt_info[j].T @ views.sqrt_info[j])
            noise = robust(gtsam.noiseModel.Gaussian.Covariance(cov), self.kernel.kind, self.kernel.k)
        key = views.radius_keys[j]
        return observation_factor(noise, views.landmark_keys[j], views.model, views.z[j],
                                  key if key is not None else float(views.radius[j]))

    def segment_of(self, i: int) -> tuple[SegmentViews, int]:
        """The segment factor holding observation ``i`` and the view's position in it."""
        for views, rows in zip(self.segments, self.segment_rows):
            hit = np.flatnonzero(rows == i)
            if len(hit):
                return views, int(hit[0])
        raise IndexError(f"no observation {i}")

    def radii(self, values: gtsam.Values) -> dict[str, float]:
        """Surface offset per class (m): the estimate when radii are estimated, else the fixed one."""
        out = dict(self.fixed_radius)
        for label, key in self.radius_keys.items():
            out[label] = float(values.atVector(key)[0])
        return out

    @property
    def radius_priors(self) -> gtsam.NonlinearFactorGraph:
        """The class radii's priors: the factors of ``prior_graph`` on radius keys only."""
        out = gtsam.NonlinearFactorGraph()
        radius = set(self.radius_keys.values())
        for i in range(self.prior_graph.size()):
            f = self.prior_graph.at(i)
            if set(f.keys()) <= radius:
                out.add(f)
        return out

    def completed(self, values: gtsam.Values) -> gtsam.Values:
        """``values`` with every variable of this problem that it lacks added at its initial value (e.g. a fixed
        landmark that the solution of a problem without its views does not hold)."""
        missing = gtsam.Values(self.initial)
        for k in list(missing.keys()):
            if values.exists(k):
                missing.erase(k)
        out = gtsam.Values(values)
        out.insert(missing)
        return out

    def replace_parameter_priors(self, factors: Sequence[gtsam.NonlinearFactor]) -> None:
        """Swap the calibration parameters' priors and barriers for ``factors``; the class radii and the refined
        intrinsics keep theirs (e.g. recalibrate's joint prior from an earlier posterior)."""
        priors = self.radius_priors
        for var in self.intrinsics.values():
            priors.add(var.prior())
        for f in factors:
            priors.add(f)
        self.prior_graph = priors


def robust(noise: gtsam.noiseModel.Base, kind: str, k: float) -> gtsam.noiseModel.Base:
    if kind == "huber":
        return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(k), noise)
    if kind == "cauchy":
        return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(k), noise)
    return noise


def build_problem(cfg: Config, tree: KinematicTree, data: Dataset, assoc: Association,
                  specs: Sequence[ParamSpec], prior_means: Mapping[str, np.ndarray] | None = None,
                  initial_locals: Mapping[str, np.ndarray] | None = None) -> Problem:
    """``prior_means``/``initial_locals`` map a spec name to free-axis coordinates (default zero)."""
    origin_key = {s.joint: s.key for s in specs if s.kind == "origin"}
    angle_key = {s.joint: s.key for s in specs if s.kind == "angle"}
    estimate = cfg.objects.surface_offset == "estimate"
    labels = sorted({lm.label for lm in assoc.landmarks})
    radius_keys = {lab: keys.R(k) for k, lab in enumerate(labels)} if estimate else {}
    fixed_radius = {lab: class_radius(lab, cfg.objects.surface_offset, cfg.objects.classes) for lab in labels}

    initial = gtsam.Values()
    problem_sigma: dict[str, float] = {}
    priors = gtsam.NonlinearFactorGraph()
    for s in specs:
        s.insert(initial, None if initial_locals is None else initial_locals.get(s.name))
        priors.add(prior_factor(s, None if prior_means is None else prior_means.get(s.name)))
        priors.add(barrier_factor(s))
    for lab, key in radius_keys.items():
        spec = cfg.objects.classes.get(lab, ClassConfig())
        mean, sigma = (spec.radius, spec.sigma) if spec.radius is not None else UNCONFIGURED_RADIUS
        problem_sigma[lab] = sigma
        initial.insert(key, np.array([mean]))
        priors.add(gtsam.PriorFactorVector(key, np.array([mean]), gtsam.noiseModel.Isotropic.Sigma(1, sigma)))

    data_graph = gtsam.NonlinearFactorGraph()
    problem = Problem(list(specs), data_graph, priors, initial, [], radius_keys, fixed_radius, problem_sigma)
    chains = {c: tree.chain(cam.frame) for c, cam in enumerate(data.cameras)}
    cache = ChainCache()
    models: dict[tuple[int, bytes], ChainModel] = {}  # the views of one still segment share their chain
    # (scene, camera, q) -> per view (observation index, radius, the factor's whitening)
    groups: dict[tuple[int, int, bytes], list[tuple[int, float | int, np.ndarray]]] = {}
    pixel_views: list[tuple[int, int]] = []
    covariances: list[np.ndarray] = []  # per observation, m²
    add_intrinsics(problem, cfg, data)
    wanted: dict[int, dict[bytes, np.ndarray]] = {}  # camera -> its joint vectors (first seen first)
    seen: dict[int, list[int]] = {}  # camera -> its 3-D views
    for lm in assoc.landmarks:
        for v in lm.views:
            view = data.views[v]
            if view.kind != "pixel":
                q = np.asarray(view.q, dtype=np.float64)
                wanted.setdefault(view.camera, {}).setdefault(q.tobytes(), q)
                seen.setdefault(view.camera, []).append(v)
    view_cov: dict[int, np.ndarray] = {}  # view -> its covariance (m²), each camera's in one stacked pass
    for c, vs in seen.items():
        stacked = view_covariances(cfg.cameras[c].noise or cfg.noise, np.array([data.views[v].z for v in vs]),
                                   [data.views[v].n for v in vs])
        view_cov.update(zip(vs, stacked))
    for c, qs in wanted.items():  # each camera's chain models in one stacked pass
        joints = data.cameras[c].joints
        built = build_chain_models(chains[c], [dict(zip(joints, q)) for q in qs.values()], tree, origin_key, angle_key)
        models.update(((c, b), model) for b, model in zip(qs, built))
    for lm in assoc.landmarks:
        lkey = keys.L(lm.index)
        initial.insert(lkey, np.asarray(lm.initial, dtype=np.float64))
        problem.landmark_keys.append(lkey)
        for v in lm.views:
            view = data.views[v]
            if view.kind == "pixel":  # a 2-D view: a reprojection factor of its own (add_pixels)
                pixel_views.append((lm.index, v))
                continue
            cam = data.cameras[view.camera]
            q = np.asarray(view.q, dtype=np.float64)
            model = models[(view.camera, q.tobytes())]
            cov = view_cov[v]
            radius: float | int = radius_keys[lm.label] if estimate else fixed_radius[lm.label]
            # GTSAM's whitening of Σ, which treats Σ as diagonal when no off-diagonal exceeds 1e-9 m²
            # (Gaussian.Covariance's "smart" test): kept so the solution is the one per-view factors gave
            white = gtsam.noiseModel.Gaussian.Covariance(cov).R()
            groups.setdefault((view.scene, view.camera, q.tobytes()), []).append(
                (len(problem.observations), radius, white))
            problem.chains.append(model)
            problem.observers.setdefault(cam.frame, set()).add("free")
            problem.observations.append((lm.index, v))
            covariances.append(cov)
    if covariances:  # W with Wᵀ W = Σ⁻¹ per view, in one stacked call (the same numbers as one call per view)
        problem.noise_sqrt_info.extend(np.linalg.cholesky(np.linalg.inv(np.array(covariances))).transpose(0, 2, 1))
    problem.kernel = Kernel(cfg.solver.robust, cfg.solver.robust_k)
    if cfg.solver.robust_curvature and cfg.solver.robust != "none":
        problem.curvature = CurvatureSwitch()
    for members in groups.values():
        rows = np.array([i for i, _, _ in members], dtype=int)
        views = segment_views(problem.chains[rows[0]], [keys.L(problem.observations[i][0]) for i in rows],
                              [data.views[problem.observations[i][1]].z for i in rows],
                              [w for _, _, w in members], [r for _, r, _ in members])
        problem.segments.append(views)
        problem.segment_rows.append(rows)
    problem.batch = SegmentBatch(problem.segments, problem.kernel, problem.curvature)
    for index, views in enumerate(problem.segments):
        data_graph.add(segment_factor(views, problem.kernel, cache, problem.curvature,
                                      partial(problem.batch.serve, index)))
    if pixel_views:
        add_pixels(problem, cfg, tree, data, pixel_views, origin_key, angle_key, cache)
    if assoc.targets:
        add_targets(problem, cfg, tree.with_landmarks(cfg.landmarks), data, assoc.targets, origin_key, angle_key,
                    cache)
    return problem


def point_measurement(problem: Problem, cfg: Config, data: Dataset, view: View,
                      target: Landmark) -> tuple[Measurement, np.ndarray]:
    """A 3-D point view (View.kind "point") of a target point: its PointMeasurement (the point's surface
    offset: association.target_radius) and whitening W (Wᵀ W = Σ⁻¹, graph.factors.view_covariance)."""
    assert target.point is not None
    cov = view_covariance(cfg.cameras[view.camera].noise or cfg.noise, view.z, view.n)
    white = gtsam.noiseModel.Gaussian.Covariance(cov).R()
    return (PointMeasurement(np.asarray(view.z, dtype=np.float64), target.point,
                             target_radius(target.label, cfg.objects.classes)), white)


def pose_measurement(problem: Problem, cfg: Config, data: Dataset, view: View,
                     target: Landmark) -> tuple[Measurement, np.ndarray]:
    """A 6-DOF pose view (View.kind "pose", z = camera_T_target) of a target: its PoseMeasurement and whitening
    diag(1/σ_rot ×3, 1/σ_pos ×3) (noise.pose_rotation, noise.pose_position; graph/poses.py)."""
    return (PoseMeasurement(np.asarray(view.z, dtype=np.float64)),
            pose_sqrt_information(cfg.cameras[view.camera].noise or cfg.noise))


def pixel_measurement(problem: Problem, cfg: Config, data: Dataset, view: View,
                      target: Landmark) -> tuple[Measurement, np.ndarray]:
    """A 2-D view (View.kind "pixel") of a target point: its reprojection measurement (the camera's refined
    intrinsics, ``problem.intrinsics``, when it has them) and whitening (graph/pixels.py)."""
    assert target.point is not None
    return pixel_parts(cfg, data, view, target.point, problem.intrinsics)


# View.kind -> how a fixed or attached landmark's view is measured: (problem, cfg, data, view, target) ->
# (Measurement, whitening). Variables of a measurement's own (intrinsics) are in the problem before.
MEASUREMENTS: dict[str, Callable[[Problem, Config, Dataset, View, Landmark], tuple[Measurement, np.ndarray]]] = {
    "point": point_measurement, "pose": pose_measurement, "pixel": pixel_measurement}


def add_targets(problem: Problem, cfg: Config, tree: KinematicTree, data: Dataset, targets: Sequence[Landmark],
                origin_key: dict[str, int], angle_key: dict[str, int], cache: ChainCache) -> None:
    """The fixed and attached landmarks' views as generic observation factors (graph/targets.py) and the
    fixed landmarks' variables (``keys.T``, at their config index) with their priors, into ``problem``."""
    configs = {lm.name: (i, lm) for i, lm in enumerate(cfg.landmarks)}
    chains = {c: tree.chain(cam.frame) for c, cam in enumerate(data.cameras)}
    goals: dict[str, Target] = {}
    # a fixed landmark whose pose a camera measures is a Pose3 (graph/poses.py), one point or several
    posed = {t.target for t in targets if any(data.views[v].kind == "pose" for v in t.views)}
    for name in dict.fromkeys(t.target for t in targets if t.target is not None):
        i, lm = configs[name]
        if lm.kind == "fixed":
            key = keys.T(i)
            mine = [t for t in targets if t.target == name]
            rigid = lm.rigid or name in posed
            initial = posed_initial(lm, [data.views[v] for t in mine for v in t.views], data, tree) \
                if name in posed else None
            problem.target_unknowns += add_fixed_variable(problem, cfg, lm, key, mine, rigid, initial)
            problem.target_keys[name] = key
            goals[name] = pose_target(key) if rigid else point_target(key)
    models: dict[tuple[str, bytes], ChainModel] = {}
    for t in targets:
        assert t.target is not None and t.point is not None
        for v in t.views:
            view = data.views[v]
            cam = data.cameras[view.camera]
            q = np.asarray(view.q, dtype=np.float64)
            qd = dict(zip(cam.joints, q))
            model = models.get((cam.frame, q.tobytes()))
            if model is None:
                model = models[(cam.frame, q.tobytes())] = build_chain_model(chains[view.camera], qd, tree, origin_key,
                                                                            angle_key)
            goal = goals.get(t.target)
            if goal is None:  # attached: the chain to its frame at this view's joints
                goal = chain_target(build_chain_model(tree.chain(t.target), qd, tree, origin_key, angle_key))
            measurement, white = MEASUREMENTS[view.kind](problem, cfg, data, view, t)
            obs = TargetObservation(model, goal, measurement, white)
            noise = robust(gtsam.noiseModel.Gaussian.SqrtInformation(white), cfg.solver.robust, cfg.solver.robust_k)
            problem.target_factors.append(int(problem.data_graph.size()))
            problem.data_graph.add(target_factor(obs, noise, cache))
            problem.observers.setdefault(cam.frame, set()).add(t.target)
            problem.landmark_configs[t.target] = configs[t.target][1]
            problem.targets.append(obs)
            problem.target_observations.append((t.index, v))


def posed_initial(lm: LandmarkConfig, views: Sequence[View], data: Dataset, tree: KinematicTree) -> np.ndarray:
    """base_T_target of a fixed landmark measured by pose cameras: its xyz/rpy where given, else the mean of
    what its pose views imply under the nominal model (base_T_cam(q)·z)."""
    seen = np.array([tree.fk(data.cameras[v.camera].frame, dict(zip(data.cameras[v.camera].joints, v.q))) @ v.z
                     for v in views if v.kind == "pose"])
    out = mean_pose(seen)
    if lm.rpy is not None:
        out[:3, :3] = se3.rpy_to_matrix(*lm.rpy)
    if lm.xyz is not None:
        out[:3, 3] = lm.xyz
    return out


def add_intrinsics(problem: Problem, cfg: Config, data: Dataset) -> None:
    """The refined intrinsics (``cameras[c].intrinsics.free``) of the cameras with 2-D views: a vector
    variable ``keys.K(c)`` each at the given values, with its prior (graph/pixels.py)."""
    seen = {v.camera for v in data.views if v.kind == "pixel"}
    for c in sorted(seen):
        intr = cfg.cameras[c].intrinsics
        if intr is None or c not in data.intrinsics:
            continue
        var = intrinsics_variable(c, cfg.cameras[c].name, data.intrinsics[c], intr)
        if var is None:
            continue
        problem.intrinsics[c] = var
        problem.initial.insert(var.key, var.mean)
        problem.prior_graph.add(var.prior())


def pixel_parts(cfg: Config, data: Dataset, view: View, point: np.ndarray,
                intrinsics: Mapping[int, IntrinsicsVariable]) -> tuple[PixelMeasurement, np.ndarray]:
    """A 2-D view of a point ``point`` (target frame, m): the reprojection measurement with the camera's
    intrinsics (refined ones when it has them) and its whitening."""
    c = view.camera
    meas = PixelMeasurement(np.asarray(view.z, dtype=np.float64), np.asarray(point, dtype=np.float64),
                            data.intrinsics[c], data.optical[c], intrinsics.get(c))
    cov = pixel_covariance(cfg.cameras[c].noise or cfg.noise, view.n)
    return meas, np.linalg.cholesky(np.linalg.inv(cov)).T


def add_pixels(problem: Problem, cfg: Config, tree: KinematicTree, data: Dataset,
               pixel_views: Sequence[tuple[int, int]], origin_key: Mapping[str, int], angle_key: Mapping[str, int],
               cache: ChainCache) -> None:
    """The free landmarks' 2-D views (landmark index, view) as reprojection factors (graph/pixels.py) on the
    generic observation factor, robust-weighted per view like the 3-D ones."""
    chains = {c: tree.chain(cam.frame) for c, cam in enumerate(data.cameras)}
    models: dict[tuple[int, bytes], ChainModel] = {}
    for lm, v in pixel_views:
        view = data.views[v]
        cam = data.cameras[view.camera]
        q = np.asarray(view.q, dtype=np.float64)
        model = models.get((view.camera, q.tobytes()))
        if model is None:
            model = models[(view.camera, q.tobytes())] = build_chain_model(
                chains[view.camera], dict(zip(cam.joints, q)), tree, dict(origin_key), dict(angle_key))
        obs = TargetObservation(model, point_target(keys.L(lm)),
                                *pixel_parts(cfg, data, view, np.zeros(3), problem.intrinsics))
        noise = robust(gtsam.noiseModel.Gaussian.SqrtInformation(obs.sqrt_info), cfg.solver.robust,
                       cfg.solver.robust_k)
        problem.data_graph.add(target_factor(obs, noise, cache))
        problem.pixels.append(obs)
        problem.pixel_observations.append((lm, v))


def add_fixed_variable(problem: Problem, cfg: Config, lm: LandmarkConfig, key: int,
                       points: Sequence[Landmark], rigid: bool | None = None, initial: np.ndarray | None = None) -> int:
    """Insert fixed landmark ``lm``'s variable (a Point3, or a Pose3 base_T_target when rigid) at its
    config pose, or where its points' nominal positions put it, and its prior (into the data graph: a
    known pose is information about the scene, eliminated with the variable like a landmark); returns
    the number of estimated axes. ``rigid`` (default ``lm.rigid``) and ``initial`` (default
    :func:`fixed_initial`): a pose-measured target's (:func:`posed_initial`)."""
    rigid = lm.rigid if rigid is None else rigid
    nominal = fixed_initial(lm, points) if initial is None else initial
    free = set(lm.free)
    sig_t = lm.prior_translation or cfg.priors.translation
    sig_r = lm.prior_rotation or cfg.priors.rotation
    axes = TRANSLATION_AXES if not rigid else tuple(TANGENT)
    rows: list[str] = []
    sigmas: list[float] = []
    for a in axes:
        given = lm.xyz is not None if a in TRANSLATION_AXES else lm.rpy is not None
        if a not in free or given:  # known: held by the locked prior; estimated: the prior about its nominal
            rows.append(a)
            sigmas.append(LOCKED_SIGMA if a not in free else sig_t if a in TRANSLATION_AXES else sig_r)
    if rigid:
        problem.initial.insert(key, gtsam.Pose3(nominal))
        idx = np.array([TANGENT[a] for a in rows], dtype=int)
    else:
        problem.initial.insert(key, nominal[:3, 3].copy())
        idx = np.array(["xyz".index(a) for a in rows], dtype=int)
    if len(rows):
        problem.fixed_priors[key] = int(problem.data_graph.size())
        problem.data_graph.add(fixed_prior(key, nominal, idx, np.array(sigmas), rigid))
    return len([a for a in axes if a in free])


def fixed_initial(lm: LandmarkConfig, points: Sequence[Landmark]) -> np.ndarray:
    """base_T_target of a fixed landmark: its xyz/rpy where given, else fitted to its points' nominal
    positions (their mean for a point, a rigid fit for a target)."""
    seen: dict[str, list[np.ndarray]] = {}
    for t in points:
        seen.setdefault(t.label, []).append(np.asarray(t.initial, dtype=np.float64))
    labels = sorted(seen)
    base = np.array([np.mean(seen[lab], axis=0) for lab in labels])
    local = np.array([lm.point_labels[lab] for lab in labels], dtype=np.float64)
    rot = se3.rpy_to_matrix(*lm.rpy) if lm.rpy is not None else (
        rigid_rotation(local, base) if lm.rigid else np.eye(3))
    xyz = np.asarray(lm.xyz, dtype=np.float64) if lm.xyz is not None else base.mean(axis=0) - rot @ local.mean(axis=0)
    return se3.transform(rot, xyz)


def rigid_rotation(local: np.ndarray, base: np.ndarray) -> np.ndarray:
    """The rotation R of the least-squares fit base ≈ R·local + t (Kabsch); identity below 2 points."""
    if len(local) < 2:
        return np.eye(3)
    a, b = local - local.mean(axis=0), base - base.mean(axis=0)
    u, _, vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def fixed_prior(key: int, nominal: np.ndarray, idx: np.ndarray, sigmas: np.ndarray, rigid: bool) -> gtsam.CustomFactor:
    """N(nominal, sigma) on the tangent components ``idx`` of a fixed landmark's variable: of X − X₀
    (Point3), or of Log(T₀⁻¹·T) (Pose3, [ω, v])."""
    inv = np.linalg.inv(nominal)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray:
        if rigid:
            xi = np.asarray(gtsam.Pose3.Logmap(gtsam.Pose3(inv @ values.atPose3(key).matrix())), dtype=np.float64)
            if H is not None:
                H[0] = np.ascontiguousarray(np.asarray(gtsam.Pose3.LogmapDerivative(xi))[idx])
            return xi[idx]
        d = np.asarray(values.atPoint3(key), dtype=np.float64) - nominal[:3, 3]
        if H is not None:
            H[0] = np.ascontiguousarray(np.eye(3)[idx])
        return d[idx]

    return gtsam.CustomFactor(gtsam.noiseModel.Diagonal.Sigmas(sigmas), [key], error)
