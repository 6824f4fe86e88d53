"""What the solution means: posterior covariance, variance factor, observability, residual statistics.

Observability (docs/model.md, "Observability"): linearise the *data* factors only, Schur-complement
the landmarks out, keep the free axes (locked axes are conditioned on), scale each axis by its prior
sigma and eigen-decompose. An eigenvalue is the data's information along a direction in units of the
prior: numerically zero means the data says nothing there (null); a posterior sigma along it above
WEAK_RATIO of the prior's means the data leave it mostly to the prior (weak). Each such direction
carries its effect on the calibration's objects: how far a 1σ move along it shifts the cameras'
estimates of them, against each other and all together.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import gtsam
import numpy as np

from fg_calib.graph import keys
from fg_calib.graph.build import Problem
from fg_calib.graph.marginals import key_dims, marginal_information, touched_keys
from fg_calib.graph.params import TANGENT, ParamSpec
from fg_calib.graph.pixels import PixelMeasurement
from fg_calib.graph.poses import PoseMeasurement, observed_pose_differences
from fg_calib.graph.targets import TargetObservation
from fg_calib.robot import MOVABLE, Joint, KinematicTree

# eigenvalue / largest eigenvalue at or below this: numerically zero, a null direction of the data. The
# rounding of the Schur complement leaves exact gauges near 1e-16 of the largest; anything the data
# really see, however little (a mobile manipulator's 2e-5 against 1e6), lies well above 1e-12.
NULL_RELATIVE = 1e-12
# posterior sigma / prior sigma along a direction above this: the data leave it mostly to the prior
# (weakly observable); with independent priors, an eigenvalue below 1/0.2² − 1 = 24
WEAK_RATIO = 0.2
HARMLESS_MM = 0.1  # a 1σ move changing how the views agree on an object by less than this is harmless
COMPONENT_MIN = 0.05  # components smaller than this are left out of a direction's text
# when a run's result deserves a warning (docs/outputs.md, "warnings"); the demo is far from all of them
AT_BOUND = 0.99  # |estimate| ≥ this × bound: the barrier is active, the bound holds the estimate
BOUND_TIGHT = 10.0  # data σ > this × bound: the bound, not the data, decides the axis (wherever it sits)
# a refined intrinsic whose posterior sigma would grow by more than this without one landmark rests on that
# landmark: one wrong match of 2-D views (two unrelated rays that cross by chance) then pulls it, and the
# camera's mount along its near-gauge, far off without a visible residual (docs/model.md, "Pixel observations")
LANDMARK_LEVERAGE = 3.0
VARIANCE_FACTOR_RANGE = (0.3, 3.0)  # outside: the noise model does not describe the residuals
DOWNWEIGHTED_SHARE = 0.25  # more views than this beyond the robust kernel's threshold: not a few outliers
LISTED = 4  # axes named in one warning


@dataclass(frozen=True)
class Axis:
    """One scalar calibration unknown: a free axis of a parameter, or a class radius."""

    name: str
    key: int
    index: int  # index in the variable's tangent vector
    prior_sigma: float


# why a direction is poorly determined: its joints are on no camera's chain; a free-rotation mount
# absorbs an angle offset; another null direction of the data; weak (posterior sigma > WEAK_RATIO prior sigma)
DirectionKind = Literal["no_effect", "structural", "null", "weak", "landmark"]


@dataclass(frozen=True)
class Gauge:
    """A null direction a rig with fixed or attached landmarks brings by construction: the axes it may
    involve (names as in Axis.name), what it is and what to do about it."""

    axes: frozenset[str]
    note: str
    advice: str


@dataclass(frozen=True)
class Direction:
    components: dict[str, float]  # axis name -> coefficient (unit vector in prior-scaled coordinates)
    eigenvalue: float  # data information in prior units
    sigma_ratio: float  # posterior sigma / prior sigma along the direction
    note: str
    kind: DirectionKind  # decides the suggestion; not written (note says it in words)
    # a 1σ (posterior) move along it, at the calibration's objects (mm): the largest change of the
    # distance between two views' estimates of one object, and the largest shift of an object's estimate
    effect_mm: float = float("nan")
    shift_mm: float = float("nan")
    advice: str = ""  # the suggestion, when the kind's own does not fit (a landmark gauge's)

    @property
    def effect(self) -> str:
        """What a 1σ move along the direction does to the objects, in words."""
        if not np.isfinite(self.effect_mm):  # measured on free objects only: a rig of targets has none
            if self.kind in ("structural", "landmark"):  # exact gauges of the rig
                return "none on any prediction: every observation is unchanged along it, at every pose"
            return "not measured: the run has no free objects to measure it on"
        together = f"; it moves them together by up to {self.shift_mm:.1f} mm" if self.shift_mm >= HARMLESS_MM else ""
        if self.effect_mm < HARMLESS_MM:
            return (f"harmless for the objects: a 1σ move along it changes how the views agree on the "
                    f"calibration's objects by less than {HARMLESS_MM:g} mm{together}")
        return (f"a 1σ move along it changes how the views agree on the calibration's objects by up to "
                f"{self.effect_mm:.1f} mm{together}")

    @property
    def suggestion(self) -> str:
        """What the user can do about it, in their parameter names."""
        main = [n for n, c in self.components.items() if abs(c) >= 0.3] or list(self.components)[:1]
        if self.advice:
            return self.advice
        if self.kind == "structural":
            angle = next((n for n in self.components if n.endswith(".angle")), "the angle offset")
            return f"lock {angle} (remove it from parameters): the camera mount then carries it exactly"
        if self.kind == "no_effect":
            joints = sorted({n.rsplit(".", 1)[0] for n in main})
            return f"remove {', '.join(joints)} from parameters: no camera's chain passes through it"
        return ("lock one of " + ", ".join(main) + " (drop that axis from 'free' or that angle offset), or add "
                "data that separates them: more varied arm poses, objects in other regions")

    def as_dict(self) -> dict[str, Any]:
        return {"direction": self.text, "components": {k: round(v, 6) for k, v in self.components.items()},
                "eigenvalue": self.eigenvalue, "sigma_ratio": self.sigma_ratio, "note": self.note,
                "suggestion": self.suggestion, "effect_mm": self.effect_mm, "shift_mm": self.shift_mm,
                "effect": self.effect}

    @property
    def text(self) -> str:
        parts = [(n, c) for n, c in self.components.items() if abs(c) >= COMPONENT_MIN]
        out = ""
        for i, (n, c) in enumerate(parts):
            sign = "−" if c < 0 else ("+" if i else "")
            out += (f" {sign} " if i else sign) + f"{abs(c):.2f}·{n}"
        return out


@dataclass(frozen=True)
class Observability:
    axes: list[Axis]
    eigenvalues: np.ndarray  # ascending
    unobservable: list[Direction]
    weak: list[Direction]
    no_effect: list[str]  # parameters no camera chain depends on
    indices: dict[str, float]


@dataclass(frozen=True)
class Posterior:
    axes: list[Axis]
    covariance: np.ndarray  # over axes, scaled by max(1, variance factor)
    variance_factor: float  # chi²/dof of the whitened data residuals
    dof: int
    method: str  # gtsam.Marginals | dense pseudo-inverse (fallback)

    @property
    def sigma(self) -> np.ndarray:
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    @property
    def correlation(self) -> np.ndarray:
        s = self.sigma
        with np.errstate(divide="ignore", invalid="ignore"):
            c = self.covariance / np.outer(s, s)
        return np.nan_to_num(c)


def calibration_axes(problem: Problem) -> list[Axis]:
    axes = []
    for s in problem.specs:
        for name, idx, sig in zip(s.axis_names, s.tangent, s.prior_sigma):
            axes.append(Axis(name, s.key, int(idx), float(sig)))
    for label, key in problem.radius_keys.items():
        axes.append(Axis(f"radius.{label}", key, 0, float(problem.radius_prior_sigma[label])))
    for var in problem.intrinsics.values():  # refined intrinsics: one axis per free entry (px or unitless)
        for i, (name, sig) in enumerate(zip(var.names, var.sigma)):
            axes.append(Axis(f"intrinsics.{var.camera}.{name}", var.key, i, float(sig)))
    return axes


def data_residuals(problem: Problem, values: gtsam.Values) -> np.ndarray:
    """Whitened residual vectors (n_obs, 3) of the observation factors, without the robust weights."""
    r = problem.observation_residuals(values)
    if not len(r):
        return r
    return np.einsum("nab,nb->na", np.asarray(problem.noise_sqrt_info), r)


def ray_residuals(problem: Problem, values: gtsam.Values, rays: np.ndarray) -> np.ndarray:
    """Per observation, its squared whitened residual along the viewing ray and across it (n_obs, 2;
    1 and 2 degrees of freedom), ``rays`` the unit rays (n_obs, 3, camera frame) its covariance was built
    around (graph.factors.view_covariance: the ray is an eigenvector, so the two parts add up to the
    whole squared whitened norm). Without the robust weights."""
    out = np.zeros((len(problem.observations), 2))
    residuals = problem.observation_residuals(values)
    for i, (r, sqrt_info, u) in enumerate(zip(residuals, problem.noise_sqrt_info, rays)):
        total = float(np.sum((sqrt_info @ r) ** 2))
        along = float(u @ r) ** 2 / float(np.sum(np.linalg.solve(sqrt_info.T, u) ** 2))  # (uᵀr)² / uᵀΣu
        out[i] = along, max(total - along, 0.0)
    return out


@dataclass(frozen=True)
class LinearModel:
    """The data factors linearised at a solution, without their noise weights (what noise_model's
    variance-component estimate re-weights): per observation its residual, its Jacobians over its
    landmark and over the calibration axes, the covariance it was built with; the priors as the
    quadratic ½·δᵀHδ + gᵀδ they add over the axes (locked axes held).

    Observations in the problem's order: the free landmarks' 3-D views (``problem.observations``), then
    their 2-D views (``problem.pixel_observations``), then the fixed and attached landmarks' views
    (``problem.targets``). Each has d rows, d the largest measurement's (3; 6 with pose views): a
    measurement of fewer rows (a pixel's 2, a point's 3 among poses) fills the first ones, the rest are
    zero in every array (so they add nothing anywhere). A view of no free landmark (a target's) has a
    zero landmark Jacobian and the index ``len(problem.landmark_keys)`` (one extra, empty landmark). The
    fixed landmarks' estimated axes are columns after the calibration axes (``axes`` names them
    ``landmark.<name>.<axis>``), their priors in the quadratic."""

    residuals: np.ndarray  # (n, d) h − z (m, camera frame; px; [rad, m])
    landmark_jacobians: np.ndarray  # (n, d, 3)
    axis_jacobians: np.ndarray  # (n, d, axes), physical units per axis
    landmarks: np.ndarray  # (n,) index into problem.landmark_keys
    covariances: np.ndarray  # (n, d, d) m² (px², rad² and m²): each factor's noise covariance
    prior_information: np.ndarray  # (axes, axes)
    prior_gradient: np.ndarray  # (axes,)
    axes: list[Axis]


def fixed_landmark_axes(problem: Problem) -> list[Axis]:
    """The fixed landmarks' estimated axes (``landmarks[].free``) as columns of the linear model: of
    their Point3 (x, y, z) or Pose3 (graph.params.TANGENT) variable; their prior σ where the config
    gives a nominal (NaN: none)."""
    out = []
    for name, key in problem.target_keys.items():
        lm = problem.landmark_configs[name]
        rigid = any(o.target.key == key and o.target.kind == "pose" for o in problem.targets)
        for a in lm.free:
            if rigid:
                out.append(Axis(f"landmark.{name}.{a}", key, TANGENT[a], float("nan")))
            elif a in "xyz":
                out.append(Axis(f"landmark.{name}.{a}", key, "xyz".index(a), float("nan")))
    return out


def linear_model(problem: Problem, values: gtsam.Values) -> LinearModel:
    """:class:`LinearModel` of ``problem`` at ``values``: the data factors' plain (unwhitened,
    unweighted) residuals and Jacobians, per observation (the class docstring's order)."""
    extra = list(problem.pixels) + list(problem.targets)
    fixed_axes = fixed_landmark_axes(problem)
    axes = calibration_axes(problem) + fixed_axes
    column = {(a.key, a.index): j for j, a in enumerate(axes)}
    position = {k: i for i, k in enumerate(problem.landmark_keys)}
    n0 = len(problem.observations)
    n = n0 + len(extra)
    d = max([3] + [o.measurement.dim for o in extra])
    res, jl, jt = np.zeros((n, d)), np.zeros((n, d, 3)), np.zeros((n, d, len(axes)))
    landmarks = np.zeros(n, dtype=int)
    for views, rows, jac in zip(problem.segments, problem.segment_rows, problem.segment_jacobians(values)):
        res[rows, :3], jl[rows, :3] = jac.residual, jac.d_landmark
        landmarks[rows] = [position[k] for k in views.landmark_keys]
        for term, start in zip(views.model.terms, views.starts):
            for t in range(int(key_dims(values, [term.key])[term.key])):
                j = column.get((term.key, t))
                if j is not None:
                    jt[rows, :3, j] = jac.d_terms[:, :, start + t]
        for v, key in enumerate(views.radius_keys):
            j = column.get((key, 0)) if key is not None else None
            if j is not None:
                jt[rows[v], :3, j] = jac.d_radius[v]
    w = np.asarray(problem.noise_sqrt_info).reshape(n0, 3, 3)
    cov = np.zeros((n, d, d))
    if n0:
        cov[:n0, :3, :3] = np.linalg.inv(np.einsum("nba,nbc->nac", w, w))
    landmarks[n0:] = len(problem.landmark_keys)
    for i, o in enumerate(extra, start=n0):
        m = o.measurement.dim
        r, jacs = o.evaluate(values, True)
        res[i, :m] = r
        cov[i, :m, :m] = np.linalg.inv(o.sqrt_info.T @ o.sqrt_info)
        for key, jk in zip(o.keys, jacs):
            if key in position:  # a free landmark's 2-D view
                landmarks[i] = position[key]
                jl[i, :m] = jk
                continue
            for t in range(jk.shape[1]):
                j = column.get((key, t))
                if j is not None:
                    jt[i, :m, j] = jk[:, t]
    priors = problem.prior_graph
    if fixed_axes and problem.fixed_priors:  # the fixed landmarks' priors are data factors: add them here
        priors = gtsam.NonlinearFactorGraph()
        priors.push_back(problem.prior_graph)
        for f in problem.fixed_priors.values():
            priors.add(problem.data_graph.at(f))
    keys = [k for k in dict.fromkeys(a.key for a in axes) if k in touched_keys(priors)]
    dims = key_dims(values, keys)
    offset, pos = {}, 0
    for k in keys:
        offset[k], pos = pos, pos + dims[k]
    info, grad = np.zeros((len(axes), len(axes))), np.zeros(len(axes))
    if keys:
        ordering = gtsam.Ordering()
        for k in keys:
            ordering.push_back(k)
        h, eta = priors.linearize(values).hessian(ordering)
        idx = [j for j, a in enumerate(axes) if a.key in offset]
        sel = [offset[axes[j].key] + axes[j].index for j in idx]
        info[np.ix_(idx, idx)] = h[np.ix_(sel, sel)]
        grad[idx] = -np.asarray(eta)[sel]  # hessian() gives ½xᵀΛx − ηᵀx
    return LinearModel(res, jl, jt, landmarks, cov, info, grad, axes)


def variance_factor(problem: Problem, values: gtsam.Values) -> tuple[float, int]:
    """chi²/dof of the data, dof = 3·observations − 3·landmarks − free axes (with fixed and attached
    landmarks: + their observations' rows − the fixed landmarks' estimated axes)."""
    r = data_residuals(problem, values)
    chi2 = float(np.sum(r**2))
    dof = r.size - 3 * len(problem.landmark_keys) - len(calibration_axes(problem))
    if problem.targets:
        t = problem.target_whitened(values)
        chi2 += float(np.sum(t**2))
        dof += t.size - problem.target_unknowns
    if problem.pixels:  # 2 rows per pixel observation
        px = problem.pixel_whitened(values)
        chi2 += float(np.sum(px**2))
        dof += px.size
    return (chi2 / dof if dof > 0 else float("nan")), dof


def posterior(problem: Problem, values: gtsam.Values) -> Posterior:
    """Covariance of the calibration axes on the full graph (with priors).

    gtsam.Marginals when the data fit their noise model (variance factor ≤ 1). When the residuals
    say the noise was underestimated (variance factor > 1), the *data* information is divided by the
    variance factor before inverting (dense), so the error bars of observable directions grow by
    √factor while directions only the prior decides keep the prior's sigma.
    """
    axes = calibration_axes(problem)
    keys = list(dict.fromkeys(a.key for a in axes))
    dims = key_dims(values, keys)
    offset, pos = {}, 0
    for k in keys:
        offset[k], pos = pos, pos + dims[k]
    vf, dof = variance_factor(problem, values)
    if np.isfinite(vf) and vf > 1.0:
        full = parameter_covariance(problem, values, keys, data_scale=1.0 / vf)
        method = f"dense inverse with the data information divided by the variance factor {vf:.3g}"
    else:
        try:
            graph = problem.graph
            with problem.prepare(values):  # what Marginals(graph, values) would linearise, in one pass
                linear = graph.linearize(values)
            marg = gtsam.Marginals(linear, values)
            joint = marg.jointMarginalCovariance(gtsam.KeyVector(keys))
            full = np.zeros((pos, pos))
            for a in keys:
                for b in keys:
                    full[offset[a]:offset[a] + dims[a], offset[b]:offset[b] + dims[b]] = joint.at(a, b)
            method = "gtsam.Marginals"
        except RuntimeError:
            full = parameter_covariance(problem, values, keys)
            method = "dense pseudo-inverse (singular system: sigmas along null directions are not meaningful)"
    sel = [offset[a.key] + a.index for a in axes]
    return Posterior(axes, full[np.ix_(sel, sel)], vf, dof, method)


def parameter_covariance(problem: Problem, values: gtsam.Values, keys: list[int],
                         data_scale: float = 1.0) -> np.ndarray:
    """(H_prior + data_scale·S_data)⁻¹ over the parameter keys, S_data the data's information with the
    landmarks eliminated. The landmarks are in data factors only, so this is the parameter block of
    the whole graph's (H_prior + data_scale·H_data)⁻¹; only the parameter-sized matrix is dense."""
    data = problem.data_information(values, keys).matrix
    h = marginal_information(problem.prior_graph, values, keys).matrix + data_scale * data
    try:
        return np.linalg.inv(h)
    except np.linalg.LinAlgError:
        return np.linalg.pinv(h, rcond=1e-15)


@dataclass(frozen=True)
class Measure:
    """One figure of a target observation's error: ``name`` (calibration.yaml's key), its unit, the observation
    kind it measures, and the rows of that measurement's residual it is the length of (a pose residual is
    [rotation, position])."""

    name: str
    unit: str  # mm | px | deg
    kind: str  # point | pixel | pose
    rows: slice


# per observation kind, the measures of its error: a 3-D point's distance (mm), a 2-D view's (px), a pose's
# position and orientation differences (mm, deg: residuals.pose's metrics)
MEASURES: tuple[Measure, ...] = (
    Measure("point_mm", "mm", "point", slice(0, 3)), Measure("pixel_px", "px", "pixel", slice(0, 2)),
    Measure("position_mm", "mm", "pose", slice(3, 6)), Measure("orientation_deg", "deg", "pose", slice(0, 3)))
SCALE = {"mm": 1000.0, "px": 1.0, "deg": float(np.degrees(1.0))}  # m, px, rad -> the measure's unit


def measurement_kind(obs: TargetObservation) -> str:
    """point | pixel | pose: what a target observation measures."""
    m = obs.measurement
    return "pose" if isinstance(m, PoseMeasurement) else "pixel" if isinstance(m, PixelMeasurement) else "point"


def measures_of(problem: Problem) -> list[Measure]:
    """The measures of the observation kinds among the problem's target observations, in MEASURES order."""
    kinds = {measurement_kind(o) for o in problem.targets}
    return [m for m in MEASURES if m.kind in kinds]


def target_errors(problem: Problem, values: gtsam.Values) -> dict[str, np.ndarray]:
    """Per measure of the target observations, per observation (``problem.targets`` order) its error at
    ``values`` in the measure's unit (the length of a point's or pixel's residual; a pose's position and
    orientation differences, :func:`pose_residuals`), NaN for observations of other kinds."""
    kinds = np.array([measurement_kind(o) for o in problem.targets])
    residuals = problem.target_residuals(values)
    index, pos, ang = pose_residuals(problem, values)
    out: dict[str, np.ndarray] = {}
    for m in measures_of(problem):
        e = np.full(len(kinds), np.nan)
        if m.kind == "pose":
            e[index] = (pos if m.name == "position_mm" else ang) * SCALE[m.unit]
        else:
            rows = np.flatnonzero(kinds == m.kind)
            e[rows] = [float(np.linalg.norm(residuals[i])) * SCALE[m.unit] for i in rows]
        out[m.name] = e
    return out


def prediction_covariances(problem: Problem, values: gtsam.Values) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per target observation (``problem.targets`` order), the covariance of its residual at a new measurement
    under the solved model, in two parts (the measurement's units): the measurement noise (WᵀW)⁻¹ as
    configured, and J·Σ·Jᵀ with Σ the posterior covariance of every variable but the free landmarks that the
    target observations touch (the calibration axes as :func:`posterior` reports them, scaled by the variance
    factor when it exceeds 1; the fixed landmarks' variables with them). The noise is not scaled: the variance
    factor comes from the same residuals, and a model that does not fit them would then predict its own
    misfit."""
    if not problem.targets:
        return [], []
    landmarks = set(problem.landmark_keys)
    keys = list(dict.fromkeys(k for o in problem.targets for k in o.keys if k not in landmarks))
    vf, _ = variance_factor(problem, values)
    scale = vf if np.isfinite(vf) and vf > 1.0 else 1.0
    cov = parameter_covariance(problem, values, keys, data_scale=1.0 / scale)
    dims = key_dims(values, keys)
    offset = dict(zip(keys, np.cumsum([0] + [dims[k] for k in keys[:-1]]).tolist()))
    noise, params = [], []
    for o in problem.targets:
        _, jac = o.evaluate(values, True)
        j = np.zeros((o.measurement.dim, len(cov)))
        for k, block in zip(o.keys, jac):
            if k in offset:
                j[:, offset[k]:offset[k] + dims[k]] = block
        noise.append(np.linalg.inv(o.sqrt_info.T @ o.sqrt_info))
        params.append(j @ cov @ j.T)
    return noise, params


def schur_information(problem: Problem, values: gtsam.Values, axes: Sequence[Axis]) -> tuple[np.ndarray, int]:
    """Data-only information of the calibration axes with landmarks marginalised (unscaled)."""
    info = problem.data_information(values, list(dict.fromkeys(a.key for a in axes))).block(
        [(a.key, a.index) for a in axes])
    rows_m = 3 * len(problem.observations) + problem.data_rows
    return 0.5 * (info + info.T), rows_m


def group_information(problem: Problem, values: gtsam.Values, axes: Sequence[Axis],
                      groups: Sequence[Sequence[int]]) -> list[np.ndarray]:
    """Per group of data factors (indices into ``problem.data_graph``), the data-only information of the
    calibration axes with that group's landmarks eliminated (symmetric, over ``axes``). Groups that share
    no landmark add: this is what a planner sums over candidate poses."""
    keys = [a.key for a in axes]
    block = [(a.key, a.index) for a in axes]
    poses = {s.key for s in problem.specs if s.kind == "origin"}
    points = set(problem.landmark_keys)
    out = []
    for idx in groups:
        g = gtsam.NonlinearFactorGraph()
        for i in idx:
            g.add(problem.data_graph.at(int(i)))
        # the group's own values: the elimination's dimension look-ups then cost the group's size, not the graph's
        local = gtsam.Values()
        for k in set(keys) | touched_keys(g):
            if k in poses:
                local.insert(k, values.atPose3(k))
            elif k in points:
                local.insert(k, values.atPoint3(k))
            else:
                local.insert(k, values.atVector(k))
        info = marginal_information(g, local, keys).block(block) if len(idx) else np.zeros((len(axes),) * 2)
        out.append(0.5 * (info + info.T))
    return out


def absorbing_mounts(problem: Problem, tree: KinematicTree) -> dict[str, str]:
    """Angle offsets that a free-rotation mount always absorbs: angle joint -> mount joint.

    A mount whose origin offset frees roll, pitch and yaw, with no movable joint between it and a
    joint J, can reproduce any rotation about J's axis: no data separates J's offset from it.
    """
    angles = {s.joint for s in problem.specs if s.kind == "angle"}
    out = {}
    for s in problem.specs:
        if s.kind != "origin" or not {"roll", "pitch", "yaw"} <= set(s.free):
            continue
        link = tree.joints[s.joint].parent
        while link != tree.root:
            j = tree.parent_joint(link)
            if j.movable:
                if j.name in angles:
                    out[j.name] = s.joint
                break
            link = j.parent
    return out


def _commuting(joint: Joint, spec: ParamSpec) -> list[str]:
    """The free axes of ``joint``'s origin offset that commute with its motion (an origin offset Δ comes
    right before the motion: origin·Δ·motion(q)): the rotation about a revolute joint's axis and the
    translation along it; for a prismatic joint every translation and the rotation about its axis. Only for
    an axis along a coordinate axis of the joint frame, where these are single tangent coordinates."""
    k = np.flatnonzero(np.abs(joint.axis) > 1.0 - 1e-12)
    if len(k) != 1 or joint.type not in MOVABLE:
        return []
    rot, trans = ("roll", "pitch", "yaw")[int(k[0])], ("x", "y", "z")[int(k[0])]
    keep = {rot, "x", "y", "z"} if joint.type == "prismatic" else {rot, trans}
    return [f"{joint.name}.{a}" for a in spec.free if a in keep]


def absorbed_constants(problem: Problem, tree: KinematicTree) -> dict[str, frozenset[str]]:
    """Free 6-DoF mounts of a rig that sees only fixed or attached landmarks, each with the calibration
    axes it absorbs exactly, whatever the joint positions (docs/model.md, "Observability").

    Every such observation depends on one relative product, ``base_T_A(q)⁻¹ · base_T_B(q)`` (camera and
    attached target; the base and the camera for a fixed landmark of known pose), the shared prefix
    cancelling. Between two movable joints' motions the product is a run of constants; a mount whose six
    axes are free reproduces any change of a constant in its run (and of the part of an origin offset that
    commutes with its joint's motion, which may cross that motion). A mount absorbs an axis when the two
    share a run in every product either appears in. Free objects (whose positions move with the cameras'
    common frame, per scene) and fixed landmarks of free pose (landmark_gauges) are left out: {} then.
    """
    if any("free" in seen for seen in problem.observers.values()):
        return {}
    origin = {s.joint: s for s in problem.specs if s.kind == "origin"}
    pairs: set[tuple[str, str]] = set()
    for camera, seen in problem.observers.items():
        for name in seen:
            lm = problem.landmark_configs[name]
            if lm.kind == "attached":
                pairs.add((camera, name))
            elif lm.free:
                return {}
            else:
                pairs.add((tree.base_frame, camera))
    where: list[tuple[dict[str, set[int]], dict[str, int]]] = []  # per product: axis -> runs, mount -> run
    for a, b in sorted(pairs):
        ca, cb = tree.chain(a), tree.chain(b)
        n = 0
        while n < min(len(ca), len(cb)) and ca[n].name == cb[n].name:
            n += 1
        # the product as a sequence of (joint, "O" origin | "M" motion), A's part inverted
        seq = [(j, part) for j in reversed(ca[n:]) for part in ("M", "O")] + \
              [(j, part) for j in cb[n:] for part in ("O", "M")]
        axes: dict[str, set[int]] = {}
        mounts: dict[str, int] = {}
        run = 0
        for i, (j, part) in enumerate(seq):
            if part == "M":
                run += int(j.movable)
                continue
            spec = origin.get(j.name)
            if spec is None:
                continue
            for name in spec.axis_names:
                axes.setdefault(name, set()).add(run)
            if len(spec.free) == 6:
                mounts[j.name] = run
            if j.movable:  # the commuting part crosses its own motion, on A's side before it, on B's after
                across = run - 1 if i > 0 and seq[i - 1][0] is j and seq[i - 1][1] == "M" else run + 1
                for name in _commuting(j, spec):
                    axes[name].add(across)
        where.append((axes, mounts))
    names = {n for s in problem.specs for n in s.axis_names}
    out: dict[str, frozenset[str]] = {}
    for mount in sorted({m for _, ms in where for m in ms}):
        absorbed = {k for k in names
                    if all((k in axes) == (mount in ms) and (mount not in ms or ms[mount] in axes[k])
                           for axes, ms in where)}
        out[mount] = frozenset(absorbed)
    return out


def object_jacobians(problem: Problem, values: gtsam.Values, axes: Sequence[Axis]) -> np.ndarray:
    """Per observation, how the camera's estimate of its object (base frame, m) moves with the axes
    (n_obs, 3, n_axes), the measurement held: h(θ, L) = z gives ∂L/∂θ = −(∂h/∂L)⁻¹ ∂h/∂θ. The
    factors' whitening (noise and robust weight) would multiply both blocks alike and cancel, so the
    unwhitened Jacobians of the segment factors' views are used."""
    column = {(a.key, a.index): j for j, a in enumerate(axes)}
    n = len(problem.observations)
    d_landmark, d_theta = np.zeros((n, 3, 3)), np.zeros((n, 3, len(axes)))
    columns: dict[tuple[int, ...], tuple[list[int], list[int]]] = {}  # chain terms -> (their columns, axes)
    for views, rows, ev in zip(problem.segments, problem.segment_rows, problem.segment_jacobians(values)):
        terms = tuple(t.key for t in views.model.terms)
        if terms not in columns:
            starts = views.starts
            pairs = [(int(starts[i]) + t, column[(term.key, t)]) for i, term in enumerate(views.model.terms)
                     for t in range(starts[i + 1] - starts[i]) if (term.key, t) in column]
            columns[terms] = ([a for a, _ in pairs], [b for _, b in pairs])
        src, dst = columns[terms]
        d_landmark[rows] = ev.d_landmark
        part = np.zeros((views.size, 3, len(axes)))
        part[:, :, dst] = ev.d_terms[:, :, src]
        radius = [(i, column[(key, 0)]) for i, key in enumerate(views.radius_keys)
                  if key is not None and (key, 0) in column]
        if radius:
            idx = np.array([i for i, _ in radius])
            part[idx, :, np.array([j for _, j in radius])] = ev.d_radius[idx]
        d_theta[rows] = part
    # one stacked solve (per view, the same LAPACK call as view by view)
    return -np.linalg.solve(d_landmark, d_theta) if n else d_theta


def object_effect(jac: np.ndarray, landmarks: np.ndarray, step: np.ndarray) -> tuple[float, float]:
    """For a parameter step (physical units per axis): the largest change, over objects, of the distance
    between two views' estimates of one object, and the largest shift of an object's mean estimate (mm)."""
    moved = jac @ step  # (n_obs, 3)
    if not len(moved):
        return 0.0, 0.0
    order = np.argsort(landmarks, kind="stable")  # each object's views together, in their order
    _, first, counts = np.unique(landmarks[order], return_index=True, return_counts=True)
    d = moved[order]
    size = np.repeat(counts, counts)  # per view, how many views its object has
    i = np.repeat(np.arange(len(d)), size)  # every ordered pair (i, j) of views of one object
    j = np.repeat(np.repeat(first, counts), size) + np.arange(len(i)) - np.repeat(np.cumsum(size) - size, size)
    effect = float(np.max(np.linalg.norm(d[i] - d[j], axis=1)))
    shift = max(float(np.linalg.norm(d[f:f + c].mean(axis=0))) for f, c in zip(first, counts))
    return 1000.0 * effect, 1000.0 * shift


def observability(problem: Problem, values: gtsam.Values, post: Posterior | None = None,
                  tree: KinematicTree | None = None) -> Observability:
    axes = calibration_axes(problem)
    info, m = schur_information(problem, values, axes)
    d = np.array([a.prior_sigma for a in axes])
    scaled = d[:, None] * info * d[None, :]
    w, v = np.linalg.eigh(scaled)
    wmax = float(w.max()) if len(w) else 0.0
    structural = absorbing_mounts(problem, tree) if tree is not None else {}
    no_effect = []
    present = touched_keys(problem.data_graph)
    for s in problem.specs:
        if s.key not in present:
            no_effect.append(s.name)
    cov_s = None if post is None else post.covariance / np.outer(d, d)
    gauges = landmark_gauges(problem, tree) if tree is not None and problem.targets else []
    absorbed = absorbed_constants(problem, tree) if tree is not None and problem.targets else {}
    jac: np.ndarray | None = None  # object_jacobians, computed once there is a direction to report
    landmarks = np.array([lm for lm, _ in problem.observations], dtype=int)
    unobs: list[Direction] = []
    weak: list[Direction] = []
    for i in range(len(w)):
        vec = v[:, i]
        vec = vec * np.sign(vec[np.argmax(np.abs(vec))])
        order = np.argsort(-np.abs(vec))
        comps = {axes[j].name: float(vec[j]) for j in order if abs(vec[j]) >= 1e-3}
        # without a posterior, the ratio independent priors give: 1/√(1 + λ)
        ratio = (float(np.sqrt(max(vec @ cov_s @ vec, 0.0))) if cov_s is not None
                 else float(1.0 / np.sqrt(1.0 + max(w[i], 0.0))))
        null = w[i] <= NULL_RELATIVE * wmax
        if null or ratio > WEAK_RATIO:
            kind, note = _classify(comps, null, ratio, no_effect, structural)
            gauge = landmark_gauge(comps, gauges) if null and kind == "null" else None
            if gauge is not None:
                kind, note = "landmark", gauge.note
            advice = gauge.advice if gauge is not None else ""
            mount = next((m for m, axes in absorbed.items() if set(comps) <= axes), None) \
                if null and kind == "null" else None
            if mount is not None:
                others = sorted(n for n in comps if not n.startswith(f"{mount}."))
                kind = "structural"
                note = (f"structural: the free mount {mount} absorbs {', '.join(others) or 'it'} exactly (constants "
                        "with no joint motion between them, at any joint positions): no pose can separate them; "
                        "the prior decides the split")
                advice = (f"lock {', '.join(others)} (drop them from 'free'): {mount} then carries them exactly"
                          if others else f"lock some of {mount}'s axes")
            if jac is None:
                jac = object_jacobians(problem, values, axes)
            effect, shift = (object_effect(jac, landmarks, d * vec * (ratio if np.isfinite(ratio) else 1.0))
                             if problem.observations else (float("nan"), float("nan")))  # no free objects
            (unobs if null else weak).append(Direction(comps, float(max(w[i], 0.0)), ratio, note, kind,
                                                       effect, shift, advice))
    return Observability(axes, w, unobs, weak, no_effect, _indices(w, m))


def landmark_gauge(comps: dict[str, float], gauges: Sequence[Gauge]) -> Gauge | None:
    """The first of ``gauges`` that holds every main component (>= 0.3) of a null direction."""
    main = {n for n in comps if abs(comps[n]) >= 0.3}
    return next((g for g in gauges if main and main <= g.axes), None)


def landmark_gauges(problem: Problem, tree: KinematicTree) -> list[Gauge]:
    """The null directions fixed and attached landmarks bring by construction (docs/model.md,
    "Observability"), for the cameras that see only such landmarks (free objects, seen by two cameras,
    tie the cameras together):

    * a fixed landmark with an estimated position seen by one camera only: the camera's mounts before
      its first movable joint move with it (a stand camera's whole pose), and that joint's angle offset
      turns both about its axis;
    * a camera that sees only attached landmarks (a stand camera watching the gripper) whose chains share
      a first movable joint it is not on: a free 6-DoF mount turns with that joint's angle offset.
    """
    specs = {s.joint: s for s in problem.specs}
    names = {(s.joint, s.kind): s.axis_names for s in problem.specs}
    out: list[Gauge] = []

    def chain_specs(frame: str) -> list[str]:
        return [n for j in tree.chain(frame) for kind in ("origin", "angle") for n in names.get((j.name, kind), [])]

    def first_movable(frame: str) -> str | None:
        return next((j.name for j in tree.chain(frame) if j.movable), None)

    for camera, seen in sorted(problem.observers.items()):
        if "free" in seen:
            continue
        configs = [problem.landmark_configs[n] for n in sorted(seen)]
        fixed = [c for c in configs if c.kind == "fixed" and {"x", "y", "z"} <= set(c.free)]
        alone = [c for c in fixed if [cam for cam, s in problem.observers.items() if c.name in s] == [camera]]
        if alone and len(alone) == len(configs):
            what = ", ".join(c.name for c in alone)
            chain = tree.chain(camera)
            still = chain[:next((k for k, j in enumerate(chain) if j.movable), len(chain))]  # before any joint
            mounts = [n for j in still for n in names.get((j.name, "origin"), [])]
            if mounts:
                out.append(Gauge(frozenset(mounts), f"structural: the free position of fixed landmark(s) {what} "
                                                    f"absorbs the pose of the camera {camera}, the only one that "
                                                    "sees them: only their relative pose is seen",
                                 f"give {what} a known pose (xyz/rpy, drop its free axes), or lock the camera "
                                 "mount's axes, or let a second camera (or free objects) see it"))
            first = first_movable(camera)
            if first is not None and (first, "angle") in names:
                out.append(Gauge(frozenset(chain_specs(camera)),
                                 f"structural: the free pose of fixed landmark(s) {what} absorbs {first}'s angle "
                                 f"offset: everything that sees {what} turns with {first} about its axis",
                                 f"lock {names[(first, 'angle')][0]} (remove it from parameters), or give {what} a "
                                 "known pose"))
            continue
        attached = [c for c in configs if c.kind == "attached"]
        if len(attached) != len(configs):
            continue
        firsts = {first_movable(c.name) for c in attached}
        first = next(iter(firsts)) if len(firsts) == 1 else None
        on_camera = {j.name for j in tree.chain(camera)}
        mount = next((specs[j.name] for j in tree.chain(camera) if j.name in specs and specs[j.name].kind == "origin"
                      and {"roll", "pitch", "yaw"} <= set(specs[j.name].free)), None)
        if first is None or first in on_camera or (first, "angle") not in names or mount is None:
            continue
        seen_names = ", ".join(c.name for c in attached)
        out.append(Gauge(frozenset(names[(first, "angle")]) | frozenset(mount.axis_names),
                         f"structural: the free mount of {camera} ({mount.joint}) absorbs {first}'s angle offset: "
                         f"the camera sees only landmarks on the robot ({seen_names}), which all turn with {first}",
                         f"lock {names[(first, 'angle')][0]} (remove it from parameters), or lock the mount's "
                         f"rotation, or let {camera} see something that does not turn with {first}"))
    return out


def _classify(comps: dict[str, float], null: bool, ratio: float, no_effect: list[str],
              structural: dict[str, str]) -> tuple[DirectionKind, str]:
    """What kind of direction it is, and the note that says so (``comps``: axis name -> component)."""
    names = {n.split(".")[0] for n in comps if abs(comps[n]) >= COMPONENT_MIN}
    names_all = {n for n in comps if abs(comps[n]) >= 0.3}
    if names and names <= set(no_effect):
        return "no_effect", "affects no camera: the joint is on no camera's chain"
    if null and structural and any(
            f"{j}.angle" in names_all and any(f"{m}.{r}" in names_all for r in ("roll", "pitch", "yaw"))
            for j, m in structural.items()):
        joint, mount = next((j, m) for j, m in structural.items() if f"{j}.angle" in names_all)
        return "structural", (f"structural: the free rotation of {mount}'s mount absorbs {joint}'s angle offset "
                              "(no data can separate them); the prior decides the split")
    if null:
        return "null", "the data cannot determine this combination; the prior decides it"
    return "weak", (f"weakly determined: the posterior sigma along it is {ratio:.0%} of the "
                    "prior sigma (the data leave it mostly to the prior)")


def _indices(w: np.ndarray, rows: int) -> dict[str, float]:
    """Observability indices of the prior-scaled information's eigenvalues ``w`` over ``rows`` residuals.
    An eigenvalue at or below NULL_RELATIVE of the largest (a null direction) counts as zero: its
    value is rounding, whose sign and size depend on the order of the elimination's sums."""
    wmax = float(w.max()) if len(w) else 0.0
    s = np.sqrt(np.where(w <= NULL_RELATIVE * wmax, 0.0, w))
    if not len(s):
        return {}
    smin, smax = float(s.min()), float(s.max())
    return {
        "smallest_singular_value": smin,
        "condition_number": float(smax / smin) if smin > 0 else float("inf"),
        "O1": float(np.exp(np.mean(np.log(np.clip(s, 1e-300, None)))) / np.sqrt(max(rows, 1))),
        "O4": float(smin**2 / smax) if smax > 0 else 0.0,
    }


@dataclass(frozen=True)
class Stats:
    count: int
    median: float
    mean: float
    rms: float
    p95: float
    max: float

    @classmethod
    def of(cls, x: np.ndarray) -> Stats:
        x = np.asarray(x, dtype=np.float64)
        if x.size == 0:
            return cls(0, *(float("nan"),) * 5)
        return cls(int(x.size), float(np.median(x)), float(np.mean(x)), float(np.sqrt(np.mean(x**2))),
                   float(np.percentile(x, 95)), float(np.max(x)))


def landmark_sigmas(problem: Problem, values: gtsam.Values) -> np.ndarray:
    """Per landmark (in ``problem.landmark_keys`` order), √(trace Σ / 3) of its position on the full
    graph (m); NaN for all when the graph is singular."""
    try:
        marg = gtsam.Marginals(problem.graph, values)
    except RuntimeError:
        return np.full(len(problem.landmark_keys), np.nan)
    return np.array([float(np.sqrt(np.trace(marg.marginalCovariance(k)) / 3)) for k in problem.landmark_keys])


def pose_residuals(problem: Problem, values: gtsam.Values) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 6-DOF pose observations (cameras[].observation: pose): their indices into
    ``problem.target_observations``, and per observation the position difference (m) and orientation
    difference (rad) between measured and predicted camera_T_target (docs/model.md, "Pose observations")."""
    return observed_pose_differences(problem.targets, values)


def residual_norms(problem: Problem, values: gtsam.Values) -> np.ndarray:
    """Per observation, the residual length in metres (unwhitened)."""
    return np.linalg.norm(problem.observation_residuals(values), axis=1)


def bound_warnings(problem: Problem, values: gtsam.Values, post: Posterior) -> list[str]:
    """One warning per ``priors.bound_*`` key that pins a free axis: the estimate at its bound (the
    barrier active), or a bound so much tighter than the data's σ that the bound decides the axis."""
    sigma = dict(zip([a.name for a in post.axes], post.sigma))
    pinned: dict[str, list[tuple[str, float, float, float]]] = {}
    for s in problem.specs:
        x = s.logmap(values)[s.tangent]
        for name, axis, xi, bound in zip(s.axis_names, s.free, x, s.bound):
            sig = float(sigma.get(name, 0.0))
            if abs(xi) >= AT_BOUND * bound or sig > BOUND_TIGHT * bound:
                translation = axis in ("x", "y", "z") or (s.kind == "angle" and s.joint_type == "prismatic")
                key = "priors.bound_translation" if translation else "priors.bound_rotation"
                pinned.setdefault(key, []).append((name, float(xi), sig, float(bound)))
    out = []
    for key, rows in pinned.items():
        unit = "m" if key.endswith("translation") else "rad"
        named = ", ".join(f"{n} (estimate {x:+.3g}, data sigma {sig:.3g})" for n, x, sig, _ in rows[:LISTED])
        more = f" and {len(rows) - LISTED} more" if len(rows) > LISTED else ""
        bounds = ", ".join(f"{b:.3g}" for b in sorted({b for *_, b in rows}))
        axes = "axis" if len(rows) == 1 else "axes"
        out.append(f"the bound pins {len(rows)} {axes} ({key} = {bounds} {unit}; "
                   f"estimate at >= {AT_BOUND:g} x the bound, or data sigma over {BOUND_TIGHT:g} x it): {named}{more}: "
                   f"the bound, not the data, decides them; raise {key}")
    return out


def fit_warnings(problem: Problem, values: gtsam.Values, post: Posterior, robust: str,
                 robust_k: float) -> list[str]:
    """Warnings about the fit: a variance factor far from 1, and (with a robust kernel) more than
    DOWNWEIGHTED_SHARE of the views beyond its threshold."""
    out = []
    vf = post.variance_factor
    low, high = VARIANCE_FACTOR_RANGE
    if np.isfinite(vf) and vf > high:
        out.append(f"variance factor {vf:.3g} (above {high:g}): the residuals are {np.sqrt(vf):.2g} x what the noise "
                   f"model expects, and the error bars were widened by that much; check the noise settings "
                   "(noise.*), the URDF and the cameras' frames, and priors.bound_* (a bound that pins the solution "
                   "leaves the data unfit)")
    elif np.isfinite(vf) and vf < low:
        out.append(f"variance factor {vf:.3g} (below {low:g}): the residuals are {np.sqrt(vf):.2g} x what the noise "
                   "model expects, so the error bars are too wide; set noise.* to the detector's real noise")
    if robust != "none" and problem.observations:
        white = np.linalg.norm(data_residuals(problem, values), axis=1)
        n, m = int(np.sum(white > robust_k)), len(white)
        if n > DOWNWEIGHTED_SHARE * m:
            out.append(f"the robust kernel down-weighted {n} of {m} views ({100 * n / m:.0f} %, beyond "
                       f"{robust_k:g} sigma; more than {DOWNWEIGHTED_SHARE:.0%}): the model does not fit most of "
                       "the data, these are not a few outliers; check the URDF, the cameras' frames, the noise "
                       "settings and priors.bound_* (residuals.worst_views names the worst)")
    return out


def run_warnings(problem: Problem, values: gtsam.Values, post: Posterior, robust: str, robust_k: float) -> list[str]:
    """What calibration.yaml's ``warnings`` lists and the terminal prints (plain ASCII: the file escapes
    anything else): bounds that pin the solution, a variance factor far from 1, most views down-weighted
    (empty for a sound run)."""
    return bound_warnings(problem, values, post) + fit_warnings(problem, values, post, robust, robust_k)


@dataclass(frozen=True)
class Leverage:
    """A refined intrinsic (``axis``, px or unitless) that rests on one landmark of 2-D views: its posterior sigma
    with all landmarks and without landmark ``landmark`` (its index in the problem), and the direction (axis name
    -> component, prior-scaled unit vector) the landmark alone determines: its near-gauge."""

    axis: str
    landmark: int
    sigma: float
    sigma_without: float
    direction: dict[str, float]

    def warning(self, landmark: str, lock: str) -> str:
        """The warning, with the landmark described as ``landmark`` and the config key to drop as ``lock``."""
        partners = " ".join(f"{'-' if c < 0 else '+'}{abs(c):.2f}*{n}" for n, c in self.direction.items()
                            if abs(c) >= 0.2).lstrip("+")  # plain ASCII, as every warning
        return (f"{self.axis} rests on one landmark ({landmark}): without it its sigma would be "
                f"{self.sigma_without:.3g} instead of {self.sigma:.3g} (x{self.sigma_without / self.sigma:.1f}); "
                f"that landmark alone determines the direction {partners}, a near-gauge of the camera's intrinsics "
                "and its mount (for objects near one plane a shift of the camera and of the principal point, with the "
                "focal length, look alike), so a wrong match there (two unrelated rays that cross by chance) pulls "
                f"them off without a visible residual: check that landmark, or lock {lock}, or record objects at "
                "different heights and depths")


def intrinsics_leverage(problem: Problem, values: gtsam.Values, post: Posterior,
                        threshold: float = LANDMARK_LEVERAGE) -> list[Leverage]:
    """Per refined intrinsic, the landmark of 2-D views only whose removal would grow its posterior sigma by more
    than ``threshold`` (the largest such one), if any. Each landmark's information on the calibration axes is its
    pixel observations' whitened Jacobians with the landmark eliminated (no robust weights); without it the
    posterior information is the run's (``post``, priors included) minus that."""
    if not problem.intrinsics or not problem.pixels:
        return []
    axes = post.axes
    names = [a.name for a in axes]
    refined = [i for i, n in enumerate(names) if n.startswith("intrinsics.")]
    if not refined:
        return []
    d = np.array([a.prior_sigma for a in axes])
    cov_s = post.covariance / np.outer(d, d)
    try:
        h = np.linalg.inv(cov_s)
    except np.linalg.LinAlgError:
        return []
    scale = max(1.0, post.variance_factor) if np.isfinite(post.variance_factor) else 1.0
    solid = {lm for lm, _ in problem.observations}  # landmarks with 3-D views: their views share segment factors
    rows: dict[int, list[int]] = {}
    for i, (lm, _) in enumerate(problem.pixel_observations):
        if lm not in solid:
            rows.setdefault(lm, []).append(i)
    column = {(a.key, a.index): j for j, a in enumerate(axes)}
    out: dict[str, Leverage] = {}
    for lm, obs in rows.items():
        point = keys.L(lm)
        jc, jl = [], []
        for i in obs:
            o = problem.pixels[i]
            _, jac = o.evaluate(values, True)
            c = np.zeros((o.sqrt_info.shape[0], len(axes)))
            pt = np.zeros((o.sqrt_info.shape[0], 3))
            for k, jk in zip(o.keys, jac):
                if k == point:
                    pt = o.sqrt_info @ jk
                    continue
                for t in range(jk.shape[1]):
                    if (k, t) in column:
                        c[:, column[(k, t)]] = (o.sqrt_info @ jk)[:, t]
            jc.append(c * d[None, :])
            jl.append(pt)
        a, b = np.vstack(jc), np.vstack(jl)
        lam = a.T @ a - a.T @ b @ np.linalg.pinv(b.T @ b) @ b.T @ a  # the landmark eliminated
        without = h - lam / scale
        try:
            cov_without = np.linalg.inv(0.5 * (without + without.T))
        except np.linalg.LinAlgError:
            continue
        for i in refined:
            ratio = float(np.sqrt(max(cov_without[i, i], 0.0) / cov_s[i, i]))
            if ratio > threshold and (names[i] not in out or ratio > out[names[i]].sigma_without / out[names[i]].sigma):
                # the direction the landmark alone determines: the most information with it against without it
                # (the largest generalised eigenvector of lam against the information without it)
                chol = np.linalg.cholesky(0.5 * (without + without.T))
                m = np.linalg.solve(chol, np.linalg.solve(chol, lam / scale).T)
                _, v = np.linalg.eigh(0.5 * (m + m.T))
                vec = np.linalg.solve(chol.T, v[:, -1])
                vec = vec / np.linalg.norm(vec)
                vec = vec * np.sign(vec[np.argmax(np.abs(vec))])
                comps = {names[j]: float(vec[j]) for j in np.argsort(-np.abs(vec)) if abs(vec[j]) >= COMPONENT_MIN}
                out[names[i]] = Leverage(names[i], lm, float(d[i] * np.sqrt(cov_s[i, i])),
                                         float(d[i] * np.sqrt(cov_without[i, i])), comps)
    return [out[names[i]] for i in refined if names[i] in out]
