"""Assemble the factor graph: observation factors, parameter priors and barriers, initial values."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TypeAlias

import gtsam
import numpy as np

from fg_calib.association import Association, class_radius
from fg_calib.config import ClassConfig, Config
from fg_calib.graph import keys
from fg_calib.graph.factors import ChainCache, ChainModel, build_chain_model, observation_factor, view_covariance
from fg_calib.graph.params import ParamSpec, barrier_factor, prior_factor
from fg_calib.graph.segment import (
    CurvatureSwitch,
    Kernel,
    SegmentViews,
    segment_evaluate,
    segment_factor,
    segment_views,
)
from fg_calib.observations import Dataset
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

    @property
    def graph(self) -> gtsam.NonlinearFactorGraph:
        g = gtsam.NonlinearFactorGraph()
        g.push_back(self.data_graph)
        g.push_back(self.prior_graph)
        return g

    @property
    def parameter_keys(self) -> list[int]:
        return [s.key for s in self.specs] + list(self.radius_keys.values())

    def landmark_positions(self, values: gtsam.Values) -> np.ndarray:
        """(n, 3) landmark positions in the base frame (m), in ``landmark_keys`` order."""
        return np.array([values.atPoint3(k) for k in self.landmark_keys], dtype=np.float64).reshape(-1, 3)

    @property
    def settled(self) -> Callable[[bool], None] | None:
        """solve.solve's ``settled``: the setter of the curvature switch, or None without one."""
        return self.curvature.set if self.curvature is not None else None

    def observation_residuals(self, values: gtsam.Values) -> np.ndarray:
        """(n_obs, 3) residuals h − z (m, camera frame) in ``observations`` order, unwhitened."""
        out = np.zeros((len(self.observations), 3))
        for views, rows in zip(self.segments, self.segment_rows):
            out[rows] = segment_evaluate(views, values, False).residual
        return out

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

    def replace_parameter_priors(self, factors: Sequence[gtsam.NonlinearFactor]) -> None:
        """Swap the calibration parameters' priors and barriers for ``factors``; the class radii keep
        theirs (e.g. recalibrate's joint prior from an earlier posterior)."""
        priors = self.radius_priors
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
    for lm in assoc.landmarks:
        lkey = keys.L(lm.index)
        initial.insert(lkey, np.asarray(lm.initial, dtype=np.float64))
        problem.landmark_keys.append(lkey)
        for v in lm.views:
            view = data.views[v]
            cam = data.cameras[view.camera]
            q = np.asarray(view.q, dtype=np.float64)
            model = models.get((view.camera, q.tobytes()))
            if model is None:
                model = build_chain_model(chains[view.camera], dict(zip(cam.joints, q)), tree, origin_key,
                                          angle_key)
                models[(view.camera, q.tobytes())] = model
            cov = view_covariance(cfg.cameras[view.camera].noise or cfg.noise, view.z, view.n)
            radius: float | int = radius_keys[lm.label] if estimate else fixed_radius[lm.label]
            # GTSAM's whitening of Σ, which treats Σ as diagonal when no off-diagonal exceeds 1e-9 m²
            # (Gaussian.Covariance's "smart" test): kept so the solution is the one per-view factors gave
            white = gtsam.noiseModel.Gaussian.Covariance(cov).R()
            groups.setdefault((view.scene, view.camera, q.tobytes()), []).append(
                (len(problem.observations), radius, white))
            problem.chains.append(model)
            problem.observations.append((lm.index, v))
            problem.noise_sqrt_info.append(np.linalg.cholesky(np.linalg.inv(cov)).T)
    problem.kernel = Kernel(cfg.solver.robust, cfg.solver.robust_k)
    if cfg.solver.robust_curvature and cfg.solver.robust != "none":
        problem.curvature = CurvatureSwitch()
    for members in groups.values():
        rows = np.array([i for i, _, _ in members], dtype=int)
        views = segment_views(problem.chains[rows[0]], [keys.L(problem.observations[i][0]) for i in rows],
                              [data.views[problem.observations[i][1]].z for i in rows],
                              [w for _, _, w in members], [r for _, r, _ in members])
        data_graph.add(segment_factor(views, problem.kernel, cache, problem.curvature))
        problem.segments.append(views)
        problem.segment_rows.append(rows)
    return problem
