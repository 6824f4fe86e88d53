"""The stages of ``fgcalib run`` in order, as plain functions the commands and tests share.

config -> robot -> bags/observations -> association -> graph -> solve -> analysis -> export.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import gtsam
import numpy as np

from fg_calib import __version__, analysis, export, se3
from fg_calib.association import associate, cross_camera_distances
from fg_calib.config import Config
from fg_calib.graph import ParamSpec, Problem, Values, build_problem, parameter_specs
from fg_calib.observations import DataError, load_dataset
from fg_calib.report import write_report
from fg_calib.results import Prepared, RunResult
from fg_calib.robot import KinematicTree, Offsets
from fg_calib.solve import SolveResult, solve


def prepare(cfg: Config, progress: Callable[[str, int, int], None] | None = None,
            tree: KinematicTree | None = None) -> Prepared:
    """Load the robot, read the bags and associate views into landmarks (no solving)."""
    t_robot = time.perf_counter()
    tree = tree or KinematicTree.load(cfg.robot.urdf, cfg.robot.base_frame)
    specs = parameter_specs(cfg, tree)
    t0 = time.perf_counter()
    data = load_dataset(cfg, tree, progress)
    t1 = time.perf_counter()
    assoc = associate(data, tree, cfg.objects.surface_offset, cfg.objects.classes, cfg.association.gate,
                      cfg.association.labels)
    t2 = time.perf_counter()
    if not assoc.landmarks:
        seen = ", ".join(f"{c}: {n} detections" for c, n in sorted(data.detections_per_camera.items())) \
            or "no detections"
        lost = data.dropped + assoc.dropped
        why = "; dropped: " + ", ".join(f"{reason} ({n})" for reason, n in lost.most_common(3)) if lost else ""
        raise DataError(
            f"no object was seen by two cameras in {len(data.bag_paths)} bag(s) ({seen}; "
            f"{len(data.views)} views{why}): check the cameras' topics and frames, and association.gate "
            f"(now {cfg.association.gate} m; raise it if the nominal model is far off)"
            + (", or set association.labels: ignore if the cameras disagree on classes"
               if cfg.association.labels == "strict" else ""))
    return Prepared(cfg, tree, specs, data, assoc, {"robot": t0 - t_robot, "read": t1 - t0, "associate": t2 - t1})


def offsets_from(values: Values, specs: list[ParamSpec]) -> Offsets:
    origin = {s.joint: s.value(values) for s in specs if s.kind == "origin"}
    angle = {s.joint: float(s.value(values)[0]) for s in specs if s.kind == "angle"}
    return Offsets(origin, angle)


def radii_from(problem: Problem, values: Values) -> dict[str, float]:
    return problem.radii(values)


def calibrate(prep: Prepared, prior_means: Mapping[str, np.ndarray] | None = None,
              initial_locals: Mapping[str, np.ndarray] | None = None,
              progress: Callable[[int, float], None] | None = None,
              solver: Callable[[Problem], SolveResult] | None = None,
              problem_hook: Callable[[Problem], Problem] | None = None) -> RunResult:
    """Build, solve and analyse. ``solver`` replaces the batch solve (e.g. incremental.isam2_solver);
    ``problem_hook`` may edit the built problem first (e.g. recalibrate's joint prior)."""
    cfg = prep.cfg
    t0 = time.perf_counter()
    problem = build_problem(cfg, prep.tree, prep.data, prep.assoc, prep.specs, prior_means, initial_locals)
    if problem_hook is not None:
        problem = problem_hook(problem)
    graph = problem.graph
    t1 = time.perf_counter()
    result = solve(graph, problem.initial, cfg.solver, progress) if solver is None else solver(problem)
    t2 = time.perf_counter()
    post = analysis.posterior(problem, result.values)
    obs = analysis.observability(problem, result.values, post, prep.tree)
    t3 = time.perf_counter()
    offsets = offsets_from(result.values, prep.specs)
    radii = radii_from(problem, result.values)
    before_offsets = offsets_from(problem.initial, prep.specs)
    before_radii = radii_from(problem, problem.initial)
    timings = dict(prep.timings, build=t1 - t0, solve=t2 - t1, covariance=t3 - t2)
    return RunResult(
        prep, problem, result, post, obs, offsets, radii,
        cross_camera_distances(prep.data, prep.assoc, prep.tree, before_offsets, before_radii),
        cross_camera_distances(prep.data, prep.assoc, prep.tree, offsets, radii),
        analysis.residual_norms(problem, problem.initial), analysis.residual_norms(problem, result.values),
        timings)


# -- calibration.yaml -------------------------------------------------------------------------

def parameter_table(run: RunResult) -> dict[str, dict[str, Any]]:
    sig = dict(zip([a.name for a in run.posterior.axes], run.posterior.sigma))
    out: dict[str, dict[str, Any]] = {}
    for s in run.prepared.specs:
        prior = dict(zip(s.free, s.prior_sigma))
        if s.kind == "origin":
            xyz, rpy = se3.matrix_to_xyz_rpy(run.offsets.origin[s.joint])
            est = dict(zip(("x", "y", "z", "roll", "pitch", "yaw"), [*xyz, *rpy]))
            out[s.name] = {
                "kind": "origin", "joint": s.joint, "free": list(s.free), "estimate": est,
                "sigma": {a: sig.get(f"{s.joint}.{a}", 0.0) for a in est},
                "prior_sigma": prior,
                # 1 − posterior/prior sigma: 0 = the data taught nothing, 1 = fully determined by data
                "shrinkage": {a: 1.0 - sig[f"{s.joint}.{a}"] / prior[a] for a in s.free},
            }
        else:
            out[s.name] = {"kind": "angle", "joint": s.joint, "estimate": run.offsets.angle[s.joint],
                           "sigma": sig[f"{s.joint}.angle"], "prior_sigma": prior["angle"],
                           "shrinkage": 1.0 - sig[f"{s.joint}.angle"] / prior["angle"]}
    return out


def _stats(x: np.ndarray) -> dict[str, float]:
    return vars(analysis.Stats.of(x))


WORST_VIEWS = 5  # listed in calibration.yaml


def residual_breakdown(run: RunResult) -> dict[str, Any]:
    """After solving: per camera, the residual RMS (m) and whitened RMS per axis (≈ 1 when that
    camera's noise settings fit); the views the robust kernel down-weighted (whitened norm above
    solver.robust_k) and the worst views, so that a bad camera or a bad view can be found by name.

    The whitened RMS is scaled by √(3·observations / dof) as the variance factor is (landmarks and
    parameters absorb part of every residual), so that over all cameras it equals √variance factor.
    """
    prep, cfg = run.prepared, run.prepared.cfg
    white = np.linalg.norm(analysis.data_residuals(run.problem, run.solution.values), axis=1)
    cams = np.array([prep.data.views[v].camera for _, v in run.problem.observations], dtype=int)
    dof = run.posterior.dof
    absorbed = float(np.sqrt(3 * len(white) / dof)) if dof > 0 else float("nan")
    per_camera = {}
    for c, cam in enumerate(prep.data.cameras):
        m = cams == c
        if m.any():
            per_camera[cam.name] = {"observations": int(m.sum()),
                                    "rms": float(np.sqrt(np.mean(run.residual_after[m] ** 2))),
                                    "whitened_rms": absorbed * float(np.sqrt(np.mean(white[m] ** 2) / 3.0))}
    worst = []
    for i in np.argsort(-white, kind="stable")[:WORST_VIEWS]:
        lm, v = run.problem.observations[int(i)]
        view = prep.data.views[v]
        worst.append({"scene": view.scene, "landmark": lm, "camera": prep.data.cameras[view.camera].name,
                      "label": view.label, "frames": view.n, "whitened_norm": float(white[i]),
                      "residual": float(run.residual_after[i])})
    out: dict[str, Any] = {"per_camera": per_camera, "worst_views": worst}
    if cfg.solver.robust != "none":
        out["downweighted"] = {"count": int(np.sum(white > cfg.solver.robust_k)), "of": int(len(white)),
                               "threshold": cfg.solver.robust_k}
    return out


def calibration_document(run: RunResult) -> dict[str, Any]:
    prep, cfg = run.prepared, run.prepared.cfg
    names = [a.name for a in run.posterior.axes]
    per_scene = []
    for scene in prep.data.scenes:
        m = np.array([lm.scene == scene.index for lm in prep.assoc.landmarks])
        if m.any():
            per_scene.append({"scene": scene.index, "bag": scene.bag.name, "group": scene.group,
                              "landmarks": int(m.sum()),
                              "median_before": float(np.median(run.cross_before[m])),
                              "median_after": float(np.median(run.cross_after[m]))})
    doc: dict[str, Any] = {
        "fg_calib_version": __version__,
        "robot": {"name": prep.tree.name, "urdf": str(cfg.robot.urdf), "base_frame": prep.tree.base_frame},
        "parameters": parameter_table(run),
    }
    if run.problem.radius_keys:
        sig = dict(zip(names, run.posterior.sigma))
        doc["radii"] = {lab: {"estimate": run.radii[lab], "sigma": sig[f"radius.{lab}"]}
                        for lab in run.problem.radius_keys}
    doc.update({
        "covariance": {"names": names, "matrix": run.posterior.covariance},
        "correlation": {"names": names, "matrix": np.round(run.posterior.correlation, 6)},
        "unobservable": [d.as_dict() for d in run.observability.unobservable],
        "weakly_observable": [d.as_dict() for d in run.observability.weak],
        "observability": {"eigenvalues": run.observability.eigenvalues, **run.observability.indices,
                          "no_effect": run.observability.no_effect,
                          "units": "direction components and eigenvalues are in prior-sigma units (each axis "
                                   "divided by its prior sigma); eigenvalue = data information / prior information",
                          "covariance_method": run.posterior.method},
        "residuals": {"before": _stats(run.residual_before), "after": _stats(run.residual_after),
                      "variance_factor": run.posterior.variance_factor, "dof": run.posterior.dof,
                      **residual_breakdown(run),
                      "units": "m (per observation, camera frame); whitened: in noise sigmas"},
        "cross_camera": {"before": _stats(run.cross_before), "after": _stats(run.cross_after),
                         "units": "m (per landmark, distance between the cameras' estimates)",
                         "per_scene": per_scene},
        "solver": {"method": run.solution.method, "status": run.solution.status,
                   "iterations": run.solution.iterations, "time_s": run.solution.time_s,
                   "initial_error": run.solution.initial_error, "final_error": run.solution.final_error,
                   "robust": cfg.solver.robust, **run.solution.details},
        "data": {"bags": len(prep.data.bag_paths), "scenes": len(prep.data.scenes),
                 "detections": dict(prep.data.detections_per_camera), "views": len(prep.data.views),
                 "landmarks": len(prep.assoc.landmarks), "observations": len(run.problem.observations),
                 "dropped": dict(prep.data.dropped + prep.assoc.dropped)},
        "timings_s": run.timings,
        "inputs": input_hashes(cfg),
    })
    doc.update(run.extra)
    return doc


def input_hashes(cfg: Config) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if cfg.source is not None:
        out["config"] = {"path": str(cfg.source), "sha256": export.sha256_path(cfg.source)}
    out["urdf"] = {"path": str(cfg.robot.urdf), "sha256": export.sha256_path(cfg.robot.urdf)}
    out["bags"] = [{"path": str(p), "sha256": export.sha256_path(p)} for p, _ in cfg.bag_paths()]
    return out


def object_rows(run: RunResult) -> list[list[Any]]:
    prep = run.prepared
    rows = []
    try:
        marg = gtsam.Marginals(run.problem.graph, run.solution.values)
    except RuntimeError:
        marg = None
    for lm, key in zip(prep.assoc.landmarks, run.problem.landmark_keys):
        p = run.solution.values.atPoint3(key)
        sigma = float(np.sqrt(np.trace(marg.marginalCovariance(key)) / 3)) if marg is not None else float("nan")
        counts = [sum(1 for v in lm.views if prep.data.views[v].camera == c) for c in range(len(prep.data.cameras))]
        rows.append([prep.data.scenes[lm.scene].index, lm.index, lm.label, *map(float, p), sigma, *counts])
    return rows


def write_result(run: RunResult, out_dir: Path, report: bool = True) -> Path:
    cfg = run.prepared.cfg
    inputs = [cfg.robot.urdf] + [p for p, _ in cfg.bag_paths()] + ([cfg.source] if cfg.source else [])
    export.check_not_input(out_dir, inputs)
    doc = calibration_document(run)
    with export.atomic_dir(out_dir) as tmp:
        export.write_yaml(tmp / "calibration.yaml", doc, export.VERSION_HEADER)
        urdf = run.prepared.tree.calibrated_urdf(
            run.offsets, f" calibrated by fg_calib {__version__} from {cfg.source or 'config'}; "
                         "angle offsets are baked into the joint origins ")
        (tmp / "calibrated.urdf").write_bytes(urdf)
        cams = [c.name for c in run.prepared.data.cameras]
        export.write_csv(tmp / "objects.csv",
                         ["scene", "landmark", "label", "x", "y", "z", "sigma"] + [f"views_{c}" for c in cams],
                         object_rows(run))
        if report:
            write_report(run, doc, tmp)
    return out_dir
