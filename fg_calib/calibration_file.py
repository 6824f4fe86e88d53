"""calibration.yaml (docs/outputs.md; key names are pinned): the one owner of its layout.

:func:`document` builds it from a solved run (a recalibration's own record, ``RunResult.recalibration``,
included), :func:`write` writes it, :func:`load` and :func:`axis_rows` read it back (the report, the
terminal, ``inspect`` of a result folder, recalibrate's ``--from``).

Stage order: after results and export (it reads a RunResult and uses export's YAML writer and
hashes), before report, which draws the document's rows and correlation. The result folder around it
(calibrated.urdf, objects.csv, the report) is written by result_folder.py, after report.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fg_calib import __version__, analysis, export, noise_model, schema, se3, verdict
from fg_calib.camera_model import Intrinsics, convention
from fg_calib.config import Config
from fg_calib.results import AssociationHistory, HeldParameters, RunResult, SelfCheck, TargetCheck
from fg_calib.stillness import Jitter

NAME = "calibration.yaml"
# it grows with the scenes and parameters (the covariance), not the landmarks: the demo's is 18 kB
MAX_BYTES = 100_000_000
HEADER = f"# fg_calib {__version__} calibration result (fields: docs/outputs.md)\n"
WORST_VIEWS = 5  # listed in calibration.yaml
TRANSLATION_AXES = ("x", "y", "z")


# -- writing ---------------------------------------------------------------------------------------

def parameter_table(run: RunResult) -> dict[str, dict[str, Any]]:
    sig = dict(zip([a.name for a in run.posterior.axes], run.posterior.sigma))
    out: dict[str, dict[str, Any]] = {}
    for s in run.prepared.specs:
        prior = dict(zip(s.free, s.prior_sigma))
        if s.kind == "origin":
            est = se3.xyz_rpy_dict(run.offsets.origin[s.joint])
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


def held_parameter_table(run: RunResult, hold: HeldParameters) -> dict[str, dict[str, Any]]:
    """Hold mode's parameters: the freed ones with their totals (the run's offsets), propagated sigma,
    sigma given the held ones (the run's own posterior) and change; the held ones as the earlier result
    wrote them, marked ``held: true``."""
    sig = dict(zip(hold.covariance_names, np.sqrt(np.clip(np.diag(hold.covariance), 0.0, None))))
    conditional = dict(zip([a.name for a in run.posterior.axes], run.posterior.sigma))
    out: dict[str, Any] = {}
    for s in hold.specs:
        if s.name in hold.earlier:
            earlier = hold.earlier[s.name]
            keep = ("kind", "joint", "free", "estimate", "sigma", "prior_sigma")
            out[s.name] = {**{k: earlier[k] for k in keep if k in earlier}, "held": True}
            continue
        prior = dict(zip(s.free, s.prior_sigma))
        if s.kind == "origin":
            out[s.name] = {
                "kind": "origin", "joint": s.joint, "free": list(s.free),
                "estimate": se3.xyz_rpy_dict(run.offsets.origin[s.joint]),
                "sigma": {a: float(sig.get(f"{s.joint}.{a}", 0.0)) for a in se3.AXES},
                "sigma_given_held": {a: float(conditional.get(f"{s.joint}.{a}", 0.0)) for a in se3.AXES},
                "prior_sigma": prior, "held": False,
                "change": se3.xyz_rpy_dict(hold.change.origin[s.joint]),
            }
        else:
            out[s.name] = {"kind": "angle", "joint": s.joint, "estimate": float(run.offsets.angle[s.joint]),
                           "sigma": float(sig[f"{s.joint}.angle"]),
                           "sigma_given_held": float(conditional[f"{s.joint}.angle"]),
                           "prior_sigma": prior["angle"], "held": False,
                           "change": float(hold.change.angle[s.joint])}
    return out


def correlation(cov: np.ndarray) -> np.ndarray:
    """The correlation matrix calibration.yaml writes (and report.html draws): 6 decimals, 0 where a
    sigma is 0."""
    s = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.round(np.nan_to_num(cov / np.outer(s, s)), 6)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2)))


def _stats(x: np.ndarray) -> dict[str, float]:
    return vars(analysis.Stats.of(x))


def pose_residual_block(run: RunResult) -> dict[str, Any]:
    """Per pose camera (cameras[].observation: pose), the position and orientation differences between the
    measured and the predicted target poses, before and after calibration (mm, deg: industrial_calibration's
    metrics, docs/model.md "Pose observations"); {} without pose observations."""
    out: dict[str, Any] = {}
    index, pos, ang = analysis.pose_residuals(run.problem, run.solution.values)
    if not len(index):
        return out
    _, pos0, ang0 = analysis.pose_residuals(run.problem, run.problem.initial)
    views = run.prepared.data.views
    cams = np.array([views[run.problem.target_observations[i][1]].camera for i in index], dtype=int)
    for c, cam in enumerate(run.prepared.data.cameras):
        m = cams == c
        if m.any():
            out[cam.name] = {"observations": int(m.sum()),
                             "position_mm": {"before": _stats(pos0[m] * 1000.0), "after": _stats(pos[m] * 1000.0)},
                             "orientation_deg": {"before": _stats(np.degrees(ang0[m])),
                                                 "after": _stats(np.degrees(ang[m]))}}
    return out


def residual_breakdown(run: RunResult) -> dict[str, Any]:
    """After solving: per camera, the residual RMS (m) and whitened RMS per axis (≈ 1 when that
    camera's noise settings fit); the views the robust kernel down-weighted (whitened norm above
    solver.robust_k) and the worst views, so that a bad camera or a bad view can be found by name.

    The whitened RMS is scaled by √(3·observations / dof) as the variance factor is (landmarks and
    parameters absorb part of every residual), so that over all cameras it equals √variance factor.
    The same per camera along the viewing ray (1 of the 3 degrees of freedom) and across it (2): a
    noise model that fits has both near 1; their ratio shows a misfit that the 3-D figure averages away.
    """
    prep, cfg = run.prepared, run.prepared.cfg
    white = np.linalg.norm(analysis.data_residuals(run.problem, run.solution.values), axis=1)
    cams = np.array([prep.data.views[v].camera for _, v in run.problem.observations], dtype=int)
    z = np.array([prep.data.views[v].z for _, v in run.problem.observations], dtype=float).reshape(-1, 3)
    ray = analysis.ray_residuals(run.problem, run.solution.values, z / np.linalg.norm(z, axis=1, keepdims=True))
    dof = run.posterior.dof
    absorbed = float(np.sqrt((3 * len(white) + run.problem.data_rows) / dof)) if dof > 0 else float("nan")
    per_camera = {}
    for c, cam in enumerate(prep.data.cameras):
        m = cams == c
        if m.any():
            per_camera[cam.name] = {"observations": int(m.sum()),
                                    "rms": float(np.sqrt(np.mean(run.residual_after[m] ** 2))),
                                    "whitened_rms": absorbed * float(np.sqrt(np.mean(white[m] ** 2) / 3.0)),
                                    "whitened_rms_along_ray": absorbed * float(np.sqrt(np.mean(ray[m, 0]))),
                                    "whitened_rms_across_ray": absorbed * float(np.sqrt(np.mean(ray[m, 1]) / 2.0))}
    worst = []
    for i in np.argsort(-white, kind="stable")[:WORST_VIEWS]:
        lm, v = run.problem.observations[int(i)]
        view = prep.data.views[v]
        worst.append({"scene": view.scene, "landmark": lm, "camera": prep.data.cameras[view.camera].name,
                      "label": view.label, "frames": view.n, "whitened_norm": float(white[i]),
                      "residual": float(run.residual_after[i])})
    out: dict[str, Any] = {"per_camera": per_camera, "worst_views": worst}
    if run.problem.targets:
        out["targets"] = target_residuals(run, absorbed)
    if run.problem.pixels:
        out["pixels"] = pixel_residuals(run, absorbed)
    if cfg.solver.robust != "none":
        out["downweighted"] = {"count": int(np.sum(white > cfg.solver.robust_k)), "of": int(len(white)),
                               "threshold": cfg.solver.robust_k}
    return out


# residuals.targets' unit per observation kind (a pose residual is 3 positions and 3 rotations)
TARGET_UNITS = {"point": "m", "pixel": "px", "pose": "m, rad"}


def target_residuals(run: RunResult, absorbed: float) -> dict[str, Any]:
    """``residuals.targets``: per fixed or attached landmark its observations, residual RMS (m) and
    whitened RMS (scaled like per_camera's), before and after."""
    problem, values = run.problem, run.solution.values
    after = problem.target_residuals(values)
    before = problem.target_residuals(problem.initial)
    kinds = {lm.name: lm.kind for lm in run.prepared.cfg.landmarks}
    names = [run.prepared.assoc.targets[t].target or "" for t, _ in problem.target_observations]
    units = [TARGET_UNITS.get(run.prepared.data.views[v].kind, "?") for _, v in problem.target_observations]
    # a pose residual mixes m and rad: its position and orientation differences (mm, deg) are given apart too
    posed, pos, ang = analysis.pose_residuals(problem, values)
    _, pos0, ang0 = analysis.pose_residuals(problem, problem.initial)
    # a point's or pixel's error as the self-check measures it (the length of its residual): `rms` above is
    # per coordinate, √3 (√2) smaller for the same errors
    nominal_errors = analysis.target_errors(problem, problem.initial)
    lengths = {m: (nominal_errors[m], e)
               for m, e in analysis.target_errors(problem, values).items() if m in ("point_mm", "pixel_px")}
    out: dict[str, Any] = {}
    for name in dict.fromkeys(names):
        rows = [i for i, n in enumerate(names) if n == name]
        white = np.concatenate([problem.targets[i].sqrt_info @ after[i] for i in rows])
        unit = {units[i] for i in rows}
        out[name] = {"kind": kinds.get(name, "?"), "observations": len(rows),
                     "unit": unit.pop() if len(unit) == 1 else "mixed",
                     "rms_before": float(np.sqrt(np.mean(np.concatenate([before[i] for i in rows]) ** 2))),
                     "rms": float(np.sqrt(np.mean(np.concatenate([after[i] for i in rows]) ** 2))),
                     "whitened_rms": absorbed * float(np.sqrt(np.mean(white**2)))}
        for m, (e0, e) in lengths.items():
            own = np.array(rows)[np.isfinite(e[rows])]
            if len(own):
                out[name][m] = {"rms_before": _rms(e0[own]), "rms": _rms(e[own])}
        mine = np.isin(posed, rows)
        if mine.any():
            # the whitened rotation rows [0:3] and position rows [3:6] apart (pose_sqrt_information is diagonal):
            # one noise setting too tight and the other too loose average out in whitened_rms
            white6 = np.array([problem.targets[i].sqrt_info @ after[i] for i in posed[mine]]).reshape(-1, 6)
            out[name]["position_mm"] = {"rms_before": _rms(pos0[mine] * 1000.0), "rms": _rms(pos[mine] * 1000.0),
                                        "whitened_rms": absorbed * _rms(white6[:, 3:])}
            out[name]["orientation_deg"] = {"rms_before": _rms(np.degrees(ang0[mine])),
                                            "rms": _rms(np.degrees(ang[mine])),
                                            "whitened_rms": absorbed * _rms(white6[:, :3])}
    return out


def fixed_landmarks(run: RunResult) -> dict[str, Any]:
    """``fixed_landmarks``: each fixed landmark's estimated pose in the base frame (xyz m, rpy rad)."""
    out: dict[str, Any] = {}
    rigid = {lm.name: lm.rigid for lm in run.prepared.cfg.landmarks}
    for name, t in run.problem.target_poses(run.solution.values).items():
        entry: dict[str, Any] = {"xyz": [float(v) for v in t[:3, 3]]}
        if rigid.get(name):
            entry["rpy"] = [float(v) for v in se3.matrix_to_rpy(t[:3, :3])]
        out[name] = entry
    return out


def pixel_residuals(run: RunResult, absorbed: float) -> dict[str, Any]:
    """``residuals.pixels``: per camera of 2-D views its pixel observations, the residual RMS per axis before and
    after (px) and the whitened RMS per axis (scaled like per_camera's: ≈ 1 when its pixel noise fits)."""
    problem, values, prep = run.problem, run.solution.values, run.prepared
    after, before = problem.pixel_residuals(values), problem.pixel_residuals(problem.initial)
    white = problem.pixel_whitened(values)
    cams = np.array([prep.data.views[v].camera for _, v in problem.pixel_observations], dtype=int)
    out: dict[str, Any] = {}
    for c, cam in enumerate(prep.data.cameras):
        m = cams == c
        if m.any():
            out[cam.name] = {"observations": int(m.sum()), "rms_before_px": float(np.sqrt(np.mean(before[m] ** 2))),
                             "rms_px": float(np.sqrt(np.mean(after[m] ** 2))),
                             "whitened_rms": absorbed * float(np.sqrt(np.mean(white[m] ** 2)))}
    return out


def intrinsics_block(run: RunResult) -> dict[str, Any]:
    """``intrinsics``: per camera of 2-D views where its intrinsics came from, the frame convention, the values
    used (px; distortion unitless) and, when refined, each free entry's estimate, posterior sigma and prior."""
    prep, problem = run.prepared, run.problem
    sig = dict(zip([a.name for a in run.posterior.axes], run.posterior.sigma))
    out: dict[str, Any] = {}
    for c, intr in sorted(prep.data.intrinsics.items()):
        cam = prep.cfg.cameras[c]
        var = problem.intrinsics.get(c)
        theta = var.theta(run.solution.values) if var is not None else intr.vector()
        entry: dict[str, Any] = {"source": intr.source, "distortion_model": intr.model,
                                 "frame": convention(cam.frame, cam.intrinsics.optical if cam.intrinsics else None),
                                 "values": {n: float(x) for n, x in zip(intr.names, theta)}}
        if var is not None:
            entry["refined"] = {n: {"estimate": float(theta[i]), "sigma": float(sig[f"intrinsics.{cam.name}.{n}"]),
                                    "prior": float(intr.vector()[i]), "prior_sigma": float(sd)}
                                for n, i, sd in zip(var.names, var.free, var.sigma)}
            sigmas = np.zeros(len(theta))
            sigmas[var.free] = [sig[f"intrinsics.{cam.name}.{n}"] for n in var.names]
            entry["camera_info"] = camera_info_yaml(cam.name, intr.with_vector(theta))
            entry["camera_info_sigma"] = camera_info_sigma(sigmas)
        out[cam.name] = entry
    return out


def pinhole_matrix(theta: np.ndarray) -> list[float]:
    """K (3x3, row-major, px) of θ = (fx, fy, cx, cy, ...)."""
    fx, fy, cx, cy = (float(x) for x in theta[:4])
    return [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]


def camera_info_yaml(name: str, intr: Intrinsics) -> dict[str, Any]:
    """``intrinsics.CAMERA.camera_info``: the (refined) intrinsics in camera_calibration_parsers' YAML layout
    (the file camera_info_manager loads, ``camera_info_url``): K and D as estimated, R the identity, P = [K | 0]
    (px). image_width/height are the CameraInfo's, 0 when the intrinsics came from the config."""
    k = pinhole_matrix(intr.vector())
    return {"image_width": int(intr.width), "image_height": int(intr.height), "camera_name": name,
            "camera_matrix": {"rows": 3, "cols": 3, "data": k},
            "distortion_model": intr.model,
            "distortion_coefficients": {"rows": 1, "cols": len(intr.d), "data": [float(x) for x in intr.d]},
            "rectification_matrix": {"rows": 3, "cols": 3, "data": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]},
            "projection_matrix": {"rows": 3, "cols": 4, "data": k[:3] + [0.0] + k[3:6] + [0.0] + k[6:] + [0.0]}}


def camera_info_sigma(sigma: np.ndarray) -> dict[str, Any]:
    """``intrinsics.CAMERA.camera_info_sigma``: the posterior sigma of each entry of camera_info's K and D, in
    the same layout (px; D unitless; 0: not refined, or a constant entry of K)."""
    k = [float(sigma[0]), 0.0, float(sigma[2]), 0.0, float(sigma[1]), float(sigma[3]), 0.0, 0.0, 0.0]
    return {"camera_matrix": {"rows": 3, "cols": 3, "data": k},
            "distortion_coefficients": {"rows": 1, "cols": len(sigma) - 4, "data": [float(x) for x in sigma[4:]]}}


def association_block(history: AssociationHistory | None) -> dict[str, Any]:
    """``data.association``: how the solve loop reached the association (docs/outputs.md)."""
    if history is None:
        return {}
    out: dict[str, Any] = {"method": history.method, "solves": history.solves, "rejected": history.rejected}
    if history.method == "fixed":
        out["second_look"] = history.second_look
    else:
        out.update(rounds=history.rounds, landmarks_per_round=list(history.landmarks_per_round),
                   changed_per_round=list(history.changed_per_round))
    return {"association": out}


def jitter_block(jitter: Mapping[str, Jitter]) -> dict[str, Any]:
    """``data.joint_jitter`` (white jitter per chain joint, rad or m) and ``data.joint_step`` (the
    quantisation step found, 0: none), as measured while the joints were still (stillness.py)."""
    return {"joint_jitter": {j: float(x.sigma) for j, x in jitter.items()},
            "joint_step": {j: float(x.step) for j, x in jitter.items()}}


def self_check_block(check: SelfCheck) -> dict[str, Any]:
    """``self_check:`` (docs/outputs.md): the held-out figures against in-sample and nominal, per scene."""
    return {"method": check.method, "folds": check.folds,
            **{k: vars(getattr(check, k)) for k in ("held_out", "in_sample", "nominal")},
            "generalises": check.generalises, "reading": check.reading,
            "outlier_scenes": list(check.outlier_scenes), "scenes": [vars(s) for s in check.scenes],
            "units": "m (per landmark cross-camera distance; held_out: each scene's landmarks under the calibration "
                     "of the other folds)"}


def target_check_block(check: TargetCheck) -> dict[str, Any]:
    """``self_check.targets`` (docs/outputs.md): the fixed and attached landmarks' held-out figures per measure
    against in-sample, nominal and what the noise and the covariance predict, per scene."""
    measures = {m.name: {"unit": m.unit, "observations": m.held_out.count,
                         **{k: vars(getattr(m, k)) for k in ("held_out", "in_sample", "nominal")},
                         "expected_rms": m.expected_rms, "overfits": m.overfits, "fits": m.fits,
                         "outlier_scenes": list(m.outlier_scenes), "reading": m.reading} for m in check.measures}
    return {"method": check.method, "folds": check.folds, "generalises": check.generalises, "reading": check.reading,
            "outlier_scenes": list(check.outlier_scenes), "measures": measures,
            "scenes": [vars(s) for s in check.scenes],
            "units": "per measure in its unit (point_mm, position_mm: mm; pixel_px: px; orientation_deg: degrees), "
                     "per observation of a fixed or attached landmark; held_out: each under the calibration of the "
                     "folds that did not contain it; expected_rms: what the noise settings and the reported "
                     "covariance predict for it"}


def input_hashes(cfg: Config) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if cfg.source is not None:
        out["config"] = {"path": str(cfg.source), "sha256": export.sha256_path(cfg.source)}
    out["urdf"] = {"path": str(cfg.robot.urdf), "sha256": export.sha256_path(cfg.robot.urdf)}
    out["bags"] = [{"path": str(p), "sha256": export.sha256_path(p)} for p, _ in cfg.bag_paths()]
    return out


def leverage_warnings(run: RunResult) -> list[str]:
    """A warning per refined intrinsic that rests on one landmark of 2-D views (analysis.intrinsics_leverage),
    naming the landmark (scene, class, the cameras' views) and the ``intrinsics.free`` entry to drop."""
    prep = run.prepared
    out = []
    for lev in analysis.intrinsics_leverage(run.problem, run.solution.values, run.posterior):
        lm = prep.assoc.landmarks[lev.landmark]
        scene = prep.data.scenes[lm.scene]
        seen: dict[str, int] = {}
        for v in lm.views:
            name = prep.data.cameras[prep.data.views[v].camera].name
            seen[name] = seen.get(name, 0) + 1
        views = ", ".join(f"{n} {k} view{'s' * (k != 1)}" for n, k in seen.items())
        _, cam, entry = lev.axis.split(".", 2)
        c = next(i for i, cc in enumerate(prep.cfg.cameras) if cc.name == cam)
        out.append(lev.warning(f"scene {scene.index} ({scene.bag.name}), {lm.label}, {views}",
                               f"{entry} (drop it from cameras[{c}].intrinsics.free: the given value is then used)"))
    return out


def document(run: RunResult) -> dict[str, Any]:
    """calibration.yaml's content. Hashes every input file: build it once per run."""
    prep, cfg = run.prepared, run.prepared.cfg
    rec = run.recalibration
    hold = rec.hold if rec is not None else None
    doc: dict[str, Any] = {"fg_calib_version": __version__}
    breakdown = residual_breakdown(run)
    warnings = (analysis.run_warnings(run.problem, run.solution.values, run.posterior, cfg.solver.robust,
                                      cfg.solver.robust_k)
                + noise_model.ray_warnings(breakdown["per_camera"], cfg, run.posterior.variance_factor)
                + leverage_warnings(run))
    if warnings:  # only then: a sound run's file keeps the layout it always had
        doc["warnings"] = warnings
    doc.update({
        "robot": {"name": prep.tree.name, "urdf": str(cfg.robot.urdf), "base_frame": prep.tree.base_frame},
        "parameters": parameter_table(run) if hold is None else held_parameter_table(run, hold),
    })
    if run.problem.radius_keys:
        sig = dict(zip([a.name for a in run.posterior.axes], run.posterior.sigma))
        doc["radii"] = {lab: {"estimate": run.radii[lab], "sigma": sig[f"radius.{lab}"]}
                        for lab in run.problem.radius_keys}
    if prep.data.intrinsics:
        doc["intrinsics"] = intrinsics_block(run)
    covariance = _covariance(run)
    poses = pose_residual_block(run)
    noise: dict[str, Any] = {} if run.noise_estimate is None else {"noise_estimate": run.noise_estimate.as_dict()}
    doc.update({
        "covariance": covariance,
        "correlation": {"names": covariance["names"], "matrix": correlation(covariance["matrix"])},
        "unobservable": [d.as_dict() for d in run.observability.unobservable],
        "weakly_observable": [d.as_dict() for d in run.observability.weak],
        "observability": {"eigenvalues": run.observability.eigenvalues, **run.observability.indices,
                          "no_effect": run.observability.no_effect,
                          "units": "direction components and eigenvalues are in prior-sigma units (each axis "
                                   "divided by its prior sigma); eigenvalue = data information / prior information",
                          "covariance_method": run.posterior.method},
        "residuals": {"before": _stats(run.residual_before), "after": _stats(run.residual_after),
                      "variance_factor": run.posterior.variance_factor, "dof": run.posterior.dof,
                      **breakdown, **({"pose": poses} if poses else {}),
                      "units": "m (per observation, camera frame); whitened: in noise sigmas"
                               + ("; pose: mm and deg (measured vs predicted camera_T_target)" if poses else "")},
        **noise,
        **({"fixed_landmarks": fixed_landmarks(run)} if run.problem.target_keys else {}),
        "cross_camera": {"before": _stats(run.cross_before), "after": _stats(run.cross_after),
                         "units": "m (per landmark, distance between the cameras' estimates)",
                         "per_scene": _cross_camera_per_scene(run)},
        "solver": {"method": run.solution.method, "status": run.solution.status,
                   "iterations": run.solution.iterations, "time_s": run.solution.time_s,
                   "initial_error": run.solution.initial_error, "final_error": run.solution.final_error,
                   "robust": cfg.solver.robust, **run.solution.details},
        "data": {"bags": len(prep.data.bag_paths), "scenes": len(prep.data.scenes),
                 "detections": dict(prep.data.detections_per_camera), "views": len(prep.data.views),
                 "landmarks": len(prep.assoc.landmarks), "observations": len(run.problem.observations),
                 **({"target_observations": len(run.problem.targets)} if run.problem.targets else {}),
                 "dropped": dict(prep.data.dropped + prep.assoc.dropped),
                 **association_block(run.association), **jitter_block(prep.data.joint_jitter)},
        "timings_s": run.timings,
        "inputs": input_hashes(cfg),
    })
    if run.pose_check is not None:
        doc["pose_check"] = run.pose_check
    checks = [c for c in (run.self_check, run.target_check) if c is not None]
    if checks:
        doc["self_check"] = self_check_block(run.self_check) if run.self_check is not None else {}
        if run.target_check is not None:
            doc["self_check"]["targets"] = target_check_block(run.target_check)
        doc["timings_s"] = {**run.timings, "self_check": sum(c.time_s for c in checks)}  # times stay in one place
    if rec is not None:
        doc.update({"mode": rec.mode, "freed": list(rec.freed)})
        if hold is not None:
            doc["held"] = list(hold.held)
        doc["parent"] = rec.parent
    # built last, from the finished document; written first (after the version): what a person reads first
    head = {"fg_calib_version": doc.pop("fg_calib_version"), "verdict": verdict.verdict(doc).as_dict()}
    return {**head, **doc}


def _covariance(run: RunResult) -> dict[str, Any]:
    """The posterior over the calibrated axes; a hold-mode recalibration's over every axis, held included."""
    hold = run.recalibration.hold if run.recalibration is not None else None
    if hold is None:
        return {"names": [a.name for a in run.posterior.axes], "matrix": run.posterior.covariance}
    return {"names": list(hold.covariance_names), "matrix": hold.covariance,
            "note": "freed axes include the held parameters' earlier covariance, propagated to "
                    "first order; held blocks are the earlier result's"}


def _cross_camera_per_scene(run: RunResult) -> list[dict[str, Any]]:
    prep = run.prepared
    out = []
    for scene in prep.data.scenes:
        m = np.array([lm.scene == scene.index for lm in prep.assoc.landmarks])
        if m.any():
            out.append({"scene": scene.index, "bag": scene.bag.name, "group": scene.group,
                        "landmarks": int(m.sum()),
                        "median_before": float(np.median(run.cross_before[m])),
                        "median_after": float(np.median(run.cross_after[m]))})
    return out


def write(folder: Path, doc: dict[str, Any]) -> None:
    export.write_yaml(Path(folder) / NAME, doc, HEADER)


# -- reading ---------------------------------------------------------------------------------------

def load(result_dir: Path) -> dict[str, Any]:
    """The calibration.yaml of a result folder, checked to be one (robot and parameters mappings)."""
    path = Path(result_dir) / NAME
    if not path.is_file():
        raise export.OutputError(f"{result_dir} holds no calibration.yaml: give the output.dir of an earlier "
                                 "'fgcalib run'")
    try:
        data = schema.load_yaml(path, MAX_BYTES)
    except schema.YamlLimitError as err:
        raise export.OutputError(f"{path}: {err}") from None
    except yaml.YAMLError as err:
        raise export.OutputError(f"{path} is not valid YAML: {err}".replace("\n", " ")) from err
    if not isinstance(data, dict) or "parameters" not in data:
        raise export.OutputError(f"{path} is not an fg_calib calibration.yaml (no 'parameters')")
    for key in ("robot", "parameters"):
        if not isinstance(data.get(key), dict):
            raise export.OutputError(f"{path}: '{key}' is missing or not a mapping: the file is damaged or not "
                                     "written by fg_calib; rerun 'fgcalib run'")
    return data


def axis_rows(doc: dict[str, Any], radii: bool = False) -> list[dict[str, Any]]:
    """One row per calibrated axis of calibration.yaml: name, unit ('m' or 'rad'), estimate, sigma,
    prior sigma, shrinkage, and whether an unobservable direction involves it (|component| > 0.1);
    with ``radii``, the estimated object radii follow (no prior sigma or shrinkage: None); ``held``:
    a recalibration kept it at the earlier estimate."""
    involved = {n for d in doc["unobservable"] for n, c in d["components"].items() if abs(c) > 0.1}
    rows = []
    for name, p in doc["parameters"].items():
        axes = p["free"] if p["kind"] == "origin" else ["angle"]
        for a in axes:
            # a recalibration's held parameters carry no shrinkage (their sigma is the earlier result's)
            est, sig, prior, shrink = (None if k not in p else p[k][a] if p["kind"] == "origin" else p[k]
                                       for k in ("estimate", "sigma", "prior_sigma", "shrinkage"))
            rows.append({"name": f"{name}.{a}", "unit": "m" if a in TRANSLATION_AXES else "rad",
                         "estimate": est, "sigma": sig, "prior_sigma": prior, "shrinkage": shrink,
                         "unobservable": f"{p['joint']}.{a}" in involved, "held": bool(p.get("held"))})
    for label, r in (doc.get("radii") or {}).items() if radii else ():
        rows.append({"name": f"radius.{label}", "unit": "m", "estimate": r["estimate"], "sigma": r["sigma"],
                     "prior_sigma": None, "shrinkage": None, "unobservable": f"radius.{label}" in involved,
                     "held": False})
    for cam, block in (doc.get("intrinsics") or {}).items() if radii else ():
        for n, r in (block.get("refined") or {}).items():
            name = f"intrinsics.{cam}.{n}"
            rows.append({"name": name, "unit": "px" if n in ("fx", "fy", "cx", "cy") else "", "estimate": r["estimate"],
                         "sigma": r["sigma"], "prior_sigma": r["prior_sigma"], "shrinkage": None,
                         "unobservable": name in involved, "held": False})
    return rows
