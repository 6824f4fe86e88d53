"""Association that survives large initial errors (``association.method: predicted``).

Under the current estimate every view implies an object centre p_i in the base frame whose error is
J_i·δ (the calibration axes' error δ, covariance P: the prior before any solve, the posterior after
one) plus the view's noise C_i (rotated into the base frame). Two views of one object differ by
(J_i − J_j)·δ + noise, so their Mahalanobis distance

    d²_ij = Δ_ijᵀ ((J_i − J_j) P (J_i − J_j)ᵀ + C_i + C_j)⁻¹ Δ_ij

is χ²(3) distributed: the gate is wide while the calibration is unknown and shrinks toward the noise
as it converges. Views are merged closest first under that gate (association.cluster_by_distance).

Associate under the prior, solve, associate again under the solution, until the landmark set no
longer changes (``association.max_rounds``); then a last χ² pass rejects the views whose whitened
residual stays beyond CHI2_REJECT, each named in ``Association.dropped`` (scene, camera, label,
stamp). Starting on the unambiguous landmarks only (a Lowe-style ratio test under the prior's gate)
was measured too (bench/association.py): also right, but slower (up to 4 solves in dense scenes
where the full start needs 2), so the start takes every landmark the prior's gate gives.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from fg_calib import analysis, se3
from fg_calib.association import (
    CHI3_MEDIAN,
    REJECT_MAX_FRACTION,
    REJECT_ROUNDS,
    Association,
    Landmark,
    add_landmarks,
    class_radius,
    cluster_by_distance,
    outlying_views,
    views_by_scene,
    without_views,
)
from fg_calib.config import ClassConfig, Config
from fg_calib.graph import ParamSpec, Problem
from fg_calib.graph.build import UNCONFIGURED_RADIUS
from fg_calib.graph.factors import (
    POSE,
    REVOLUTE,
    ChainModel,
    ChainTerm,
    build_chain_model,
    evaluate_chain,
    view_covariance,
)
from fg_calib.observations import DataError, Dataset
from fg_calib.results import Prepared
from fg_calib.robot import KinematicTree, Offsets
from fg_calib.solve import SolveResult

CHI2_GATE = 25.90  # χ²(3) quantile 1 − 1e-5 (5.09 σ): two views of one object pass unless one is an outlier
CHI2_REJECT = 25.90  # χ²(3) quantile 1 − 1e-5 (a whitened norm of 5.09): a correct view is not rejected
STEP = 1e-6  # m or rad: central-difference step of finite_difference_jacobian (the tests' reference)


@dataclass(frozen=True)
class Axis:
    """One calibration unknown the predicted points depend on (the order of analysis.calibration_axes)."""

    kind: str  # origin | angle | radius
    name: str  # the joint, or the class label
    index: int  # tangent index [ω, v] of an origin offset (0 otherwise)


@dataclass(frozen=True)
class Estimate:
    """The current calibration and its covariance over ``axes`` (m², rad²)."""

    offsets: Offsets
    radius: dict[str, float]  # class label -> surface offset (m)
    axes: tuple[Axis, ...]
    covariance: np.ndarray


@dataclass(frozen=True)
class Round:
    """One associate -> solve round: the landmarks solved and what the solution re-associated."""

    landmarks: int
    changed: int  # landmarks whose views differ after re-associating (0: stable)
    variance_factor: float


@dataclass(frozen=True)
class Outcome:
    prepared: Prepared
    problem: Problem
    result: SolveResult
    rounds: tuple[Round, ...]
    solves: int
    rejected: int


def spec_axes(specs: Sequence[ParamSpec], radius_labels: Sequence[str]) -> tuple[Axis, ...]:
    axes = [Axis(s.kind, s.joint, int(i)) for s in specs for i in s.tangent]
    return tuple(axes + [Axis("radius", lab, 0) for lab in radius_labels])


def prior_estimate(cfg: Config, specs: Sequence[ParamSpec], labels: Sequence[str]) -> Estimate:
    """Zero offsets with the priors' covariance (and the class radii's, when they are estimated)."""
    estimate = cfg.objects.surface_offset == "estimate"
    radius, sig = {}, [float(x) for s in specs for x in s.prior_sigma]
    for lab in labels:
        spec = cfg.objects.classes.get(lab, ClassConfig())
        mean, sigma = (spec.radius, spec.sigma) if spec.radius is not None else UNCONFIGURED_RADIUS
        radius[lab] = float(mean) if estimate else class_radius(lab, cfg.objects.surface_offset, cfg.objects.classes)
        if estimate:
            sig.append(float(sigma))
    origin = {s.joint: np.eye(4) for s in specs if s.kind == "origin"}
    angle = {s.joint: 0.0 for s in specs if s.kind == "angle"}
    return Estimate(Offsets(origin, angle), radius, spec_axes(specs, labels if estimate else []),
                    np.diag(np.square(sig)))


def solved_estimate(problem: Problem, values, offsets: Offsets) -> Estimate:
    """The solution ``values`` (``offsets``) with its posterior covariance (scaled by the variance factor)."""
    post = analysis.posterior(problem, values)
    return Estimate(offsets, problem.radii(values), spec_axes(problem.specs, list(problem.radius_keys)),
                    post.covariance)


def perturbed(offsets: Offsets, axis: Axis, h: float) -> Offsets:
    """``offsets`` with ``axis`` moved by ``h`` (an origin offset on the right: Δ·Exp(h·e_index))."""
    if axis.kind == "angle":
        return Offsets(offsets.origin, {**offsets.angle, axis.name: offsets.angle.get(axis.name, 0.0) + h})
    e = np.zeros(3)
    e[axis.index % 3] = 1.0
    step = se3.transform(rotation=se3.rot_axis(e, h)) if axis.index < 3 else se3.transform(translation=h * e)
    return Offsets({**offsets.origin, axis.name: offsets.origin.get(axis.name, np.eye(4)) @ step}, offsets.angle)


@dataclass(frozen=True)
class Predicted:
    points: np.ndarray  # (n, 3) m, base frame
    jacobians: np.ndarray  # (n, 3, axes) ∂point/∂axis
    noise: np.ndarray  # (n, 3, 3) m², base frame


def chain_keys(est: Estimate) -> tuple[dict[str, int], dict[str, int]]:
    """A key per offset joint of ``est`` for graph.factors.build_chain_model (origins first, then angles)."""
    origin = sorted({a.name for a in est.axes if a.kind == "origin"})
    angle = sorted({a.name for a in est.axes if a.kind == "angle"})
    return {j: k for k, j in enumerate(origin)}, {j: len(origin) + k for k, j in enumerate(angle)}


def angle_motion(term: ChainTerm, d: float, k: np.ndarray, k2: np.ndarray) -> np.ndarray:
    """The motion of an angle offset ``d`` (rad or m) along ``term``'s axis (evaluate_chain's ``angle``)."""
    out = np.eye(4)
    if term.kind == REVOLUTE:
        out[:3, :3] = np.eye(3) + np.sin(d) * k + (1.0 - np.cos(d)) * k2
    else:
        out[:3, 3] = term.axis * d
    return out


def chain_jacobian(model: ChainModel, est: Estimate, keys: tuple[dict[str, int], dict[str, int]],
                   points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``base_T_camera`` of ``model`` under ``est`` and ∂point/∂axis (n, 3, axes) of base-frame points
    carried by the camera frame (the radius columns zero).

    With P_i the chain's prefix through term i (rotation R_i, origin o_i) and d = point − o_i: a right
    perturbation Exp([ω, v]) of an origin offset moves the point by R_i·ω × d + R_i·v; an angle offset
    along the base-frame axis w = R_i·a by w × d (revolute) or w (prismatic), as in graph.factors.
    """
    origin_key, angle_key = keys
    parts: list[np.ndarray | float] = []
    by_key: dict[int, int] = {}
    names = {k: j for j, k in (*origin_key.items(), *angle_key.items())}
    for i, term in enumerate(model.terms):
        by_key[term.key] = i
        name = names[term.key]
        parts.append(est.offsets.origin.get(name, np.eye(4)) if term.kind == POSE
                     else float(est.offsets.angle.get(name, 0.0)))
    ev = evaluate_chain(model, parts, angle_motion)
    jac = np.zeros((len(points), 3, len(est.axes)))
    for k, a in enumerate(est.axes):
        key = origin_key.get(a.name) if a.kind == "origin" else angle_key.get(a.name) if a.kind == "angle" else None
        if key is None or key not in by_key:
            continue  # a radius, or an offset off this camera's chain
        i = by_key[key]
        d = points - ev.origins[i]
        if a.kind == "angle":
            w = ev.axes[i]
            jac[:, :, k] = np.cross(w, d) if model.terms[i].kind == REVOLUTE else w
        else:
            column = ev.prefixes[i][:3, a.index % 3]
            jac[:, :, k] = np.cross(column, d) if a.index < 3 else column
    return ev.base_T_camera, jac


def predict(cfg: Config, data: Dataset, tree: KinematicTree, est: Estimate) -> Predicted:
    """Every view's object centre under ``est``, its Jacobian in the calibration axes and its noise.

    The views of one still segment (camera, joint vector) share one FK and one chain evaluation
    (graph.factors.build_chain_model, analytic Jacobians)."""
    n, m = len(data.views), len(est.axes)
    points, jac, noise = np.zeros((n, 3)), np.zeros((n, 3, m)), np.zeros((n, 3, 3))
    keys = chain_keys(est)
    segments: dict[tuple[int, bytes], list[int]] = {}
    for i, v in enumerate(data.views):
        if v.kind == "pose":  # a target's pose: associated by label, nothing to predict (its row stays zero)
            continue
        segments.setdefault((v.camera, np.asarray(v.q, dtype=np.float64).tobytes()), []).append(i)
    for (c, _q), idx in segments.items():
        cam = data.cameras[c]
        q = dict(zip(cam.joints, data.views[idx[0]].q))
        pose = tree.fk(cam.frame, q, est.offsets)
        for i in idx:
            v = data.views[i]
            radius = est.radius.get(v.label, class_radius(v.label, cfg.objects.surface_offset, cfg.objects.classes))
            centre = v.z + radius * v.z / np.linalg.norm(v.z)  # as observations.view_point_base, to the bit
            points[i] = se3.apply(pose, centre)
            cov = view_covariance(cfg.cameras[v.camera].noise or cfg.noise, v.z, v.n)
            noise[i] = pose[:3, :3] @ cov @ pose[:3, :3].T
        model = build_chain_model(tree.chain(cam.frame), q, tree, *keys)
        jac[idx] = chain_jacobian(model, est, keys, points[idx])[1]
        for k, a in enumerate(est.axes):
            if a.kind == "radius":
                for i in idx:
                    v = data.views[i]
                    if a.name == v.label:
                        jac[i, :, k] = pose[:3, :3] @ (v.z / np.linalg.norm(v.z))
    return Predicted(points, jac, noise)


def finite_difference_jacobian(tree: KinematicTree, frame: str, q: dict[str, float], est: Estimate,
                               point: np.ndarray) -> np.ndarray:
    """∂(base_T_frame · point)/∂axis (3, axes) by central differences through tree.fk (step STEP; the
    radius columns zero): the reference chain_jacobian is tested against. ``point`` in the frame, m."""
    out = np.zeros((3, len(est.axes)))
    for k, a in enumerate(est.axes):
        if a.kind != "radius":
            hi = tree.fk(frame, q, perturbed(est.offsets, a, STEP))
            lo = tree.fk(frame, q, perturbed(est.offsets, a, -STEP))
            out[:, k] = (se3.apply(hi, point) - se3.apply(lo, point)) / (2 * STEP)
    return out


def mahalanobis(pred: Predicted, covariance: np.ndarray, idx: Sequence[int]) -> np.ndarray:
    """Pairwise Mahalanobis distances (whitened norm) between the views ``idx`` under ``covariance``."""
    n = len(idx)
    d = np.zeros((n, n))
    a, b = np.triu_indices(n, 1)
    if not len(a):
        return d
    i, j = np.asarray(idx)[a], np.asarray(idx)[b]
    jd = pred.jacobians[i] - pred.jacobians[j]
    s = jd @ covariance @ jd.transpose(0, 2, 1) + pred.noise[i] + pred.noise[j]
    delta = pred.points[i] - pred.points[j]
    dist = np.sqrt(np.einsum("pa,pa->p", delta, np.linalg.solve(s, delta[:, :, None])[:, :, 0]))
    d[a, b] = d[b, a] = dist
    return d


def gated_association(cfg: Config, data: Dataset, pred: Predicted, covariance: np.ndarray,
                      initial: np.ndarray) -> Association:
    """Landmarks under the predicted points and their Mahalanobis gate. A landmark starts at the mean
    of its views' ``initial`` points (the nominal model's, as association.associate: the solve then
    does not depend on the rounds that found the landmarks)."""
    dropped: Counter[str] = Counter()
    landmarks: list[Landmark] = []
    strict = cfg.association.labels == "strict"
    gate = float(np.sqrt(CHI2_GATE))
    for scene, idx in views_by_scene(data):
        vs = [data.views[i] for i in idx]
        d = mahalanobis(pred, covariance, idx)
        add_landmarks(cluster_by_distance(d, vs, gate, strict), scene, idx, vs, initial[idx], landmarks, dropped)
    return Association(landmarks, dropped)


def in_order_of(assoc: Association, reference: Association) -> Association:
    """``assoc`` with its landmarks in ``reference``'s order where they are the same (by scene, then
    the reference's order, then the first view): the same landmarks as association.associate give the
    same problem, to the last bit."""
    where = {lm.views: k for k, lm in enumerate(reference.landmarks)}
    # the reference's own landmark where the views agree: its initial point is the same mean summed in
    # the same order (a different order changes the last bit, and the unobservable directions with it)
    same = [reference.landmarks[where[lm.views]] if lm.views in where else lm for lm in assoc.landmarks]
    ordered = sorted(same, key=lambda lm: (lm.scene, where.get(lm.views, len(where)), lm.views))
    return Association([replace(lm, index=k) for k, lm in enumerate(ordered)], Counter(assoc.dropped),
                       reference.targets)


def view_name(data: Dataset, v: int) -> str:
    view = data.views[v]
    return f"scene {view.scene}, {data.cameras[view.camera].name} camera, {view.label}, stamp {view.stamp:.3f} s"


def offsets_of(values, specs: Sequence[ParamSpec]) -> Offsets:
    origin = {s.joint: s.value(values) for s in specs if s.kind == "origin"}
    angle = {s.joint: float(s.value(values)[0]) for s in specs if s.kind == "angle"}
    return Offsets(origin, angle)


def associate_and_solve(prep: Prepared, build_and_solve: Callable[[Prepared], tuple[Problem, SolveResult]],
                        status: Callable[[str], None] | None = None) -> Outcome:
    """Associate under the prior, then solve and associate again under the
    solution until the landmarks no longer change (at most ``association.max_rounds`` solves), then
    reject the views still beyond CHI2_REJECT (one per landmark a round) and solve again."""
    cfg = prep.cfg
    say = status or (lambda _text: None)
    labels = sorted({v.label for v in prep.data.views})
    est = prior_estimate(cfg, prep.specs, labels)
    start = predict(cfg, prep.data, prep.tree, est)
    assoc = gated_association(cfg, prep.data, start, est.covariance, start.points)
    if not assoc.landmarks:  # nothing within the prior's gate: start from the nominal association
        assoc = prep.assoc
    rounds: list[Round] = []
    solves, nominal, fallback = 0, prep.assoc, False
    while True:
        assoc = in_order_of(assoc, nominal)
        prep = replace(prep, assoc=assoc)
        say(f"association round {len(rounds) + 1}: solving {len(assoc.landmarks)} landmarks")
        try:
            problem, result = build_and_solve(prep)
        except DataError:
            if rounds or fallback:
                raise
            # too few landmarks within the prior's gate to determine the calibration: start from the nominal ones
            assoc, fallback = nominal, True
            continue
        solves += 1
        est = solved_estimate(problem, result.values, offsets_of(result.values, prep.specs))
        again = gated_association(cfg, prep.data, predict(cfg, prep.data, prep.tree, est), est.covariance,
                                  start.points)
        changed = len({lm.views for lm in again.landmarks} ^ {lm.views for lm in assoc.landmarks})
        rounds.append(Round(len(assoc.landmarks), changed, analysis.variance_factor(problem, result.values)[0]))
        if not changed or len(rounds) >= cfg.association.max_rounds or not again.landmarks:
            break
        assoc = again
    kept = {v for lm in assoc.landmarks for v in lm.views}
    for v in sorted({v for lm in nominal.landmarks for v in lm.views} - kept):
        assoc.dropped[f"view matched under the nominal model only (beyond the predicted gate after the solve): "
                      f"{view_name(prep.data, v)}"] += 1
    first, rejected = len(problem.observations), 0
    for _round in range(REJECT_ROUNDS):
        white = np.linalg.norm(analysis.data_residuals(problem, result.values), axis=1)
        scale = max(1.0, float(np.median(white)) / CHI3_MEDIAN) if len(white) else 1.0
        threshold = float(np.sqrt(CHI2_REJECT)) * scale
        bad = outlying_views(problem.observations, white, threshold)
        if not bad or rejected + len(bad) > REJECT_MAX_FRACTION * first:
            break
        rejected += len(bad)
        prep = replace(prep, assoc=without_views(prep.data, prep.assoc, bad, threshold))
        say(f"χ² pass: solving without {rejected} views")
        problem, result = build_and_solve(prep)
        solves += 1
    return Outcome(prep, problem, result, tuple(rounds), solves, rejected)
