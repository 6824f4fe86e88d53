"""``fgcalib recalibrate``: start from an earlier result and correct only what changed (THESIS.md, Exp. 4).

Three modes, all on the bags of CONFIG (the *new* data) and an earlier ``calibration.yaml`` (the
*parent*, which must be for the same robot and the same parameter set):

* **hold** (default, ``--free J1,J2``): every parameter keeps its earlier estimate, baked into the
  robot model (``KinematicTree.with_offsets``); only the named joints' configured parameters are
  estimated, as corrections on top of the earlier estimate (prior N(0, σ_prior) and the bound
  barriers apply to the *change*). Totals: origin Δ_total = Δ_old · Δ_new (conjugated by the earlier
  angle offset when the joint has one, so that origin · Δ_total · motion(q + δ_total) is exact),
  angle δ_total = δ_old + δ_new. The result reports totals; held parameters are marked
  ``held: true`` with the earlier estimate and the *earlier sigma* (they are as uncertain as they
  were: reporting 0 would claim they are exact). The covariance of the freed parameters propagates
  the held ones' earlier covariance to first order (Σ_f = Σ_f|h + K Σ_h Kᵀ, K = H_ff⁻¹ H_fh from the
  new data with landmarks marginalised), so their sigma does not pretend the held parameters are
  exact; ``sigma_given_held`` gives the conditional sigma. Cross-covariances are −K Σ_h.
* **keep_covariance** (``--keep-covariance``): nothing is held; the earlier posterior (estimates and
  full covariance over every free axis) becomes one joint Gaussian prior over all parameters
  (graph/priors.py), replacing the per-parameter priors (the barriers stay, on the totals). Joints
  named with ``--free`` drop out of it and get their configured prior around the earlier estimate
  instead (use it for a link that may have moved). Class radii keep their configured priors. The
  earlier covariance enters without its variance-factor inflation (the new result applies the new
  variance factor, so the inflation is not compounded).
* **check** (``--check``): a change detector. With the earlier parameters fixed, only the landmarks
  are solved on the new data, and the whitened residuals are tested: χ² with
  dof = 3·observations − 3·landmarks (− estimated class radii), divided by the parent's variance
  factor when that exceeds 1 (the same honesty scaling as its error bars). p ≥ α: "consistent".
  Otherwise each configured joint (or each ``--free`` joint) is freed alone as in hold mode and
  the χ² drop is reported; the joint with the largest drop is the link that most likely moved,
  with whether freeing it alone makes the data consistent.

In every mode, the "before" statistics in the result are the *earlier calibration applied to the
new data*; association uses the earlier calibration as its model.
"""

from __future__ import annotations

import difflib
import hashlib
import math
import os
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import gtsam
import numpy as np
import scipy.linalg

from fg_calib import __version__, analysis, export, pipeline, se3
from fg_calib.association import associate
from fg_calib.config import AXES, Config
from fg_calib.graph import ParamSpec, Problem, build_problem, parameter_specs
from fg_calib.graph.params import axis_names, barrier_factor, prior_factor
from fg_calib.graph.priors import PriorError, gaussian_prior_factor
from fg_calib.observations import DataError, load_dataset
from fg_calib.robot import KinematicTree, Offsets
from fg_calib.solve import solve

DEFAULT_ALPHA = 0.01  # significance of the --check chi-square test


class RecalibrationError(Exception):
    """An earlier result that does not fit the config, or recalibrate options that do not fit together."""


# -- the earlier result ------------------------------------------------------------------------

@dataclass(frozen=True)
class Parent:
    dir: Path
    doc: dict[str, Any]
    sha256: str  # of its calibration.yaml
    offsets: Offsets  # its estimates, for every configured parameter
    locals: dict[str, np.ndarray]  # spec name -> free-axis coordinates (Pose3 logmap components, or δ)

    @property
    def variance_factor(self) -> float:
        vf = (self.doc.get("residuals") or {}).get("variance_factor")
        return float(vf) if isinstance(vf, (int, float)) and math.isfinite(vf) else 1.0

    def reference(self) -> dict[str, Any]:
        return {"result": str(self.dir), "sha256": self.sha256,
                "fg_calib_version": self.doc.get("fg_calib_version")}

    def covariance(self, names: Sequence[str]) -> np.ndarray:
        cov = self.doc.get("covariance") or {}
        have = list(cov.get("names") or [])
        missing = [n for n in names if n not in have]
        if missing:
            raise RecalibrationError(f"{self.dir}/calibration.yaml: covariance has no rows for "
                                     f"{', '.join(missing)}: it cannot serve as a prior (rerun without "
                                     "--keep-covariance)")
        m = np.asarray(cov.get("matrix"), dtype=np.float64)
        if m.shape != (len(have), len(have)):
            raise RecalibrationError(f"{self.dir}/calibration.yaml: covariance.matrix is {m.shape}, "
                                     f"expected {len(have)}x{len(have)}")
        idx = [have.index(n) for n in names]
        return m[np.ix_(idx, idx)]

    def sigma(self, spec: ParamSpec) -> Any:
        return self.doc["parameters"][spec.name].get("sigma")


def _file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _origin_matrix(est: Any, where: str) -> np.ndarray:
    if not isinstance(est, dict) or any(not isinstance(est.get(a), (int, float)) for a in AXES):
        raise RecalibrationError(f"{where}: expected an estimate {{x, y, z, roll, pitch, yaw}}")
    return se3.xyz_rpy_to_matrix(np.array([est[a] for a in AXES[:3]], dtype=np.float64),
                                 np.array([est[a] for a in AXES[3:]], dtype=np.float64))


def _check_same_urdf(doc: dict[str, Any], tree: KinematicTree, specs: Sequence[ParamSpec], where: str) -> None:
    """The earlier offsets are corrections of the URDF that result was calibrated against: refuse a config
    URDF whose calibrated joints differ from it (e.g. the earlier calibrated.urdf, which would apply the
    offsets twice). Unchecked when that URDF is no longer on disk."""
    urdf = ((doc.get("inputs") or {}).get("urdf") or {})
    if tree.path is None or urdf.get("sha256") in (None, export.sha256_path(tree.path)):
        return
    earlier = Path(str(urdf.get("path", "")))
    if not earlier.is_file():
        return
    try:
        other = KinematicTree.load(earlier, tree.base_frame)
    except Exception:  # noqa: BLE001 - an unreadable old file: nothing to compare against
        return
    for s in specs:
        j = other.joints.get(s.joint)
        if j is None or not np.allclose(j.origin, tree.joints[s.joint].origin, atol=1e-12):
            raise RecalibrationError(
                f"{where} corrects the URDF {earlier}, but the config's robot.urdf {tree.path} has another origin "
                f"for {s.joint}: the earlier offsets would not fit it (if it is the earlier calibrated.urdf, they "
                "would be applied twice); set robot.urdf to the URDF the earlier run used")


def load_parent(result_dir: Path, tree: KinematicTree, specs: Sequence[ParamSpec]) -> Parent:
    """Read an earlier result and check that it is for this robot and this parameter set."""
    result_dir = Path(result_dir)
    if not result_dir.is_dir():
        raise RecalibrationError(f"--from {result_dir}: no such folder: give the output folder of an earlier "
                                 "'fgcalib run' (the one holding calibration.yaml)")
    doc = export.load_calibration(result_dir)
    where = f"{result_dir}/calibration.yaml"
    robot = doc.get("robot") or {}
    if robot.get("name") != tree.name:
        raise RecalibrationError(f"{where} is a calibration of robot {robot.get('name')!r}, but the config's URDF "
                                 f"{tree.path} is robot {tree.name!r}: give a result of this robot")
    if robot.get("base_frame", tree.base_frame) != tree.base_frame:
        raise RecalibrationError(f"{where} was calibrated in base frame {robot.get('base_frame')!r}, the config "
                                 f"uses {tree.base_frame!r}: set robot.base_frame to match")
    _check_same_urdf(doc, tree, specs, where)
    params = doc["parameters"]
    if not isinstance(params, dict):
        raise RecalibrationError(f"{where}: 'parameters' is not a mapping")
    mine = {s.name: s for s in specs}
    problems = []
    only_here = [n for n in mine if n not in params]
    only_there = [n for n in params if n not in mine]
    if only_here:
        problems.append(f"not in the result: {', '.join(only_here)}")
    if only_there:
        problems.append(f"not in the config: {', '.join(only_there)}")
    for name, s in mine.items():
        p = params.get(name)
        if not isinstance(p, dict):
            continue
        if p.get("kind") != s.kind or p.get("joint", s.joint) != s.joint:
            problems.append(f"{name} is a {s.kind} offset of {s.joint} here but a {p.get('kind')} offset of "
                            f"{p.get('joint')} there")
        elif s.kind == "origin" and list(p.get("free") or []) != list(s.free):
            problems.append(f"{name} frees [{', '.join(s.free)}] here but [{', '.join(p.get('free') or [])}] there")
    if problems:
        raise RecalibrationError(f"{where} was calibrated with another parameter set than the config "
                                 f"({'; '.join(problems)}): recalibrate needs the same 'parameters:' as the "
                                 "earlier run (or run 'fgcalib run' for a new parameter set)")
    origin: dict[str, np.ndarray] = {}
    angle: dict[str, float] = {}
    local: dict[str, np.ndarray] = {}
    for s in specs:
        est = params[s.name].get("estimate")
        if s.kind == "origin":
            m = _origin_matrix(est, f"{where}: parameters.{s.name}.estimate")
            origin[s.joint] = m
            local[s.name] = gtsam.Pose3.Logmap(gtsam.Pose3(m))[s.tangent]
        else:
            if not isinstance(est, (int, float)):
                raise RecalibrationError(f"{where}: parameters.{s.name}.estimate: expected a number")
            angle[s.joint] = float(est)
            local[s.name] = np.array([float(est)])
    return Parent(result_dir, doc, _file_sha256(result_dir / "calibration.yaml"), Offsets(origin, angle), local)


def resolve_free(names: Sequence[str], specs: Sequence[ParamSpec], tree: KinematicTree) -> list[str]:
    """The joints named by --free, checked against the configured parameters (in config order)."""
    configured = list(dict.fromkeys(s.joint for s in specs))
    out = []
    for n in names:
        if n in configured:
            if n not in out:
                out.append(n)
            continue
        close = difflib.get_close_matches(n, configured, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        what = ("is a joint of the URDF but has no configured parameter" if n in tree.joints
                else "is not a joint with a configured parameter")
        raise RecalibrationError(f"--free: {n!r} {what}{hint}; the config's 'parameters:' cover "
                                 f"{', '.join(configured)}")
    return [j for j in configured if j in out]


def compose(tree: KinematicTree, parent: Offsets, change: Offsets) -> Offsets:
    """Totals of a correction ``change`` estimated on ``tree.with_offsets(parent)``.

    origin · Δ_old · motion(δ_old) · Δ_new · motion(q + δ_new) = origin · Δ_tot · motion(q + δ_tot)
    with δ_tot = δ_old + δ_new and Δ_tot = Δ_old · M · Δ_new · M⁻¹, M = motion(δ_old).
    """
    origin = dict(parent.origin)
    angle = dict(parent.angle)
    for j, d_new in change.origin.items():
        m = tree.joints[j].motion(parent.angle.get(j, 0.0))
        origin[j] = parent.origin.get(j, np.eye(4)) @ m @ d_new @ se3.inverse(m)
    for j, d in change.angle.items():
        angle[j] = parent.angle.get(j, 0.0) + d
    return Offsets(origin, angle)


# -- data ----------------------------------------------------------------------------------------

@dataclass
class Session:
    """Everything a recalibration needs: the config, the original robot, the parent, the new data."""

    cfg: Config
    tree: KinematicTree  # the config's URDF, as written
    specs: list[ParamSpec]
    parent: Parent
    prep: pipeline.Prepared  # new data, associated with the earlier calibration; tree = original


def open_session(cfg: Config, result_dir: Path, free: Sequence[str] = (),
                 progress: Callable[[str, int, int], None] | None = None) -> tuple[Session, list[str]]:
    """Check the parent and --free before reading any bag, then read and associate the new data."""
    tree = KinematicTree.load(cfg.robot.urdf, cfg.robot.base_frame)
    specs = parameter_specs(cfg, tree)
    parent = load_parent(result_dir, tree, specs)
    freed = resolve_free(free, specs, tree)
    data = load_dataset(cfg, tree, progress)  # /tf angles are read with the URDF as written
    model = tree.with_offsets(parent.offsets)
    assoc = associate(data, model, cfg.objects.surface_offset, cfg.objects.classes, cfg.association.gate,
                      cfg.association.labels)
    if not assoc.landmarks:
        raise DataError(f"no object was seen by two cameras in {len(data.bag_paths)} bag(s) under the earlier "
                        f"calibration ({len(data.views)} views): check the cameras' topics and frames, and "
                        f"association.gate (now {cfg.association.gate} m)")
    prep = pipeline.Prepared(cfg, tree, specs, data, assoc)
    return Session(cfg, tree, specs, parent, prep), freed


def _held_prep(session: Session, specs: Sequence[ParamSpec]) -> pipeline.Prepared:
    """The new data on the model with the earlier calibration baked in, estimating only ``specs``."""
    model = session.tree.with_offsets(session.parent.offsets)
    return replace(session.prep, tree=model, specs=list(specs), timings=dict(session.prep.timings))


def _subset(specs: Sequence[ParamSpec], joints: Sequence[str]) -> list[ParamSpec]:
    return [s for s in specs if s.joint in joints]


# -- hold mode -----------------------------------------------------------------------------------

def _propagate_held(session: Session, run: pipeline.RunResult, held: Sequence[ParamSpec]
                    ) -> tuple[list[str], np.ndarray]:
    """Joint covariance over (freed axes + radii, held axes), to first order.

    The freed estimate depends on the held values through the new data: x_f(x_h) with
    ∂x_f/∂x_h = −H_ff⁻¹ H_fh (landmarks marginalised, H from the data and the freed priors). With the
    held parameters' earlier covariance Σ_h: Σ_f = Σ_f|h + K Σ_h Kᵀ, Σ_fh = −K Σ_h, K = H_ff⁻¹ H_fh.
    """
    post = run.posterior
    f_names = [a.name for a in post.axes]
    h_names = axis_names(held)
    sigma_h = session.parent.covariance(h_names) if h_names else np.zeros((0, 0))
    if not h_names:
        return f_names, post.covariance
    # the same graph with the held parameters as variables at zero change
    model = session.tree.with_offsets(session.parent.offsets)
    problem = build_problem(session.cfg, model, session.prep.data, session.prep.assoc,
                            list(run.prepared.specs) + list(held))
    graph = gtsam.NonlinearFactorGraph()
    graph.push_back(problem.data_graph)
    graph.push_back(run.problem.prior_graph)  # priors/barriers of the freed parameters and the radii only
    present: set[int] = set()
    for i in range(graph.size()):
        present.update(graph.at(i).keys())
    values = gtsam.Values(run.solution.values)
    for s in held:
        if s.key in present:
            values.insert(s.key, gtsam.Pose3() if s.kind == "origin" else np.zeros(1))
    axes = post.axes
    held_axes = [analysis.Axis(n, s.key, int(i), float(sg)) for s in held if s.key in present
                 for n, i, sg in zip(s.axis_names, s.tangent, s.prior_sigma)]
    keys = list(dict.fromkeys([a.key for a in axes] + [a.key for a in held_axes]))
    zero = values.zeroVectors()
    dims = {k: len(zero.at(k)) for k in keys}
    ordering = gtsam.Ordering()
    for k in keys + list(problem.landmark_keys):
        ordering.push_back(k)
    h, _ = graph.linearize(values).hessian(ordering)
    n = sum(dims.values())
    hpp, hpl, hll = h[:n, :n], h[:n, n:], h[n:, n:]
    if hll.size:
        x = np.zeros_like(hpl)
        for b in range(0, hll.shape[0], 3):
            x[:, b:b + 3] = np.linalg.solve(hll[b:b + 3, b:b + 3], hpl[:, b:b + 3].T).T
        hpp = hpp - x @ hpl.T
    offset, pos = {}, 0
    for k in keys:
        offset[k], pos = pos, pos + dims[k]
    fi = [offset[a.key] + a.index for a in axes]
    hi = [offset[a.key] + a.index for a in held_axes]
    # columns of held axes no data factor touches stay zero
    h_fh = np.zeros((len(fi), len(h_names)))
    present_names = [a.name for a in held_axes]
    h_fh[:, [h_names.index(nm) for nm in present_names]] = hpp[np.ix_(fi, hi)]
    k_gain = np.linalg.solve(hpp[np.ix_(fi, fi)], h_fh)
    cov_f = post.covariance + k_gain @ sigma_h @ k_gain.T
    cov_fh = -k_gain @ sigma_h
    full = np.block([[cov_f, cov_fh], [cov_fh.T, sigma_h]])
    return f_names + h_names, 0.5 * (full + full.T)


def _origin_estimate(m: np.ndarray) -> dict[str, float]:
    xyz, rpy = se3.matrix_to_xyz_rpy(m)
    return dict(zip(AXES, map(float, [*xyz, *rpy])))


def _parameters_doc(session: Session, totals: Offsets, freed_specs: Sequence[ParamSpec], names: list[str],
                    cov: np.ndarray, conditional: dict[str, float], change: Offsets) -> dict[str, Any]:
    sig = dict(zip(names, np.sqrt(np.clip(np.diag(cov), 0.0, None))))
    freed = {s.name for s in freed_specs}
    out: dict[str, Any] = {}
    for s in session.specs:
        earlier = session.parent.doc["parameters"][s.name]
        if s.name not in freed:
            entry = {k: earlier[k] for k in ("kind", "joint", "free", "estimate", "sigma", "prior_sigma")
                     if k in earlier}
            entry["held"] = True
            out[s.name] = entry
            continue
        prior = dict(zip(s.free, s.prior_sigma))
        if s.kind == "origin":
            est = _origin_estimate(totals.origin[s.joint])
            out[s.name] = {
                "kind": "origin", "joint": s.joint, "free": list(s.free), "estimate": est,
                "sigma": {a: float(sig.get(f"{s.joint}.{a}", 0.0)) for a in AXES},
                "sigma_given_held": {a: float(conditional.get(f"{s.joint}.{a}", 0.0)) for a in AXES},
                "prior_sigma": prior, "held": False,
                "change": _origin_estimate(change.origin[s.joint]),
            }
        else:
            out[s.name] = {"kind": "angle", "joint": s.joint, "estimate": float(totals.angle[s.joint]),
                           "sigma": float(sig[f"{s.joint}.angle"]),
                           "sigma_given_held": float(conditional[f"{s.joint}.angle"]),
                           "prior_sigma": prior["angle"], "held": False,
                           "change": float(change.angle[s.joint])}
    return out


def _correlation(cov: np.ndarray) -> np.ndarray:
    s = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.round(np.nan_to_num(cov / np.outer(s, s)), 6)


def recalibrate_held(session: Session, freed: Sequence[str],
                     progress: Callable[[int, float], None] | None = None) -> pipeline.RunResult:
    """Hold every parameter but those of the ``freed`` joints at the parent's estimate (see module doc)."""
    if not freed:
        raise RecalibrationError("--free: name the joint(s) whose parameters may have changed, e.g. "
                                 f"--free {session.specs[0].joint} (or use --keep-covariance or --check)")
    freed_specs = _subset(session.specs, freed)
    held = [s for s in session.specs if s not in freed_specs]
    run = pipeline.calibrate(_held_prep(session, freed_specs), progress=progress)
    change = run.offsets
    totals = compose(session.tree, session.parent.offsets, change)
    names, cov = _propagate_held(session, run, held)
    conditional = dict(zip([a.name for a in run.posterior.axes], run.posterior.sigma))
    params = _parameters_doc(session, totals, freed_specs, names, cov, conditional, change)
    # order the covariance like a full run: parameters in config order, then radii
    order = axis_names(session.specs) + [n for n in names if n.startswith("radius.")]
    idx = [names.index(n) for n in order]
    cov = cov[np.ix_(idx, idx)]
    extra = {
        "parameters": params,
        "covariance": {"names": order, "matrix": cov,
                       "note": "freed axes include the held parameters' earlier covariance, propagated to "
                               "first order; held blocks are the earlier result's"},
        "correlation": {"names": order, "matrix": _correlation(cov)},
        "mode": "hold",
        "freed": list(freed),
        "held": [s.name for s in held],
        "parent": session.parent.reference(),
    }
    # write from the URDF as written, with the totals: calibrated.urdf is drop-in
    return replace(run, prepared=replace(run.prepared, tree=session.tree), offsets=totals,
                   extra={**run.extra, **extra})


# -- keep-covariance mode ------------------------------------------------------------------------

def _local_jacobian(spec: ParamSpec, parent: Parent) -> np.ndarray:
    """∂(free-axis local coordinates)/∂(free tangent) at the parent's estimate."""
    if spec.kind != "origin":
        return np.eye(1)
    xi = gtsam.Pose3.Logmap(gtsam.Pose3(parent.offsets.origin[spec.joint]))
    return np.asarray(gtsam.Pose3.LogmapDerivative(xi))[np.ix_(spec.tangent, spec.tangent)]


def recalibrate_keep_covariance(session: Session, freed: Sequence[str] = (),
                                progress: Callable[[int, float], None] | None = None) -> pipeline.RunResult:
    """The parent's posterior as one joint prior over all parameters (``freed`` joints excepted)."""
    parent = session.parent
    reset = _subset(session.specs, freed)
    kept = [s for s in session.specs if s not in reset]
    mean = np.concatenate([parent.locals[s.name] for s in kept]) if kept else np.zeros(0)
    # the earlier covariance is in the tangent space at its estimate (Δ·Exp(ε)); the prior is in local
    # coordinates l = Logmap(Δ): Σ_l = J Σ_ε Jᵀ with J = ∂l/∂ε (needed: near-null directions with large
    # sigma would otherwise leak into the well-determined ones)
    # The earlier covariance was scaled by max(1, its variance factor); the prior uses it unscaled (the
    # earlier information in noise-model units), and the new result is scaled by the new variance
    # factor as usual, so the scaling is not applied twice (same data twice: sigma / sqrt(2) exactly).
    cov = parent.covariance(axis_names(kept)) / max(1.0, parent.variance_factor) if kept else np.zeros((0, 0))
    jac = scipy.linalg.block_diag(*[_local_jacobian(s, parent) for s in kept]) if kept else np.zeros((0, 0))
    cov = jac @ cov @ jac.T
    try:
        joint = gaussian_prior_factor(kept, mean, cov) if kept else None
    except PriorError as err:
        raise RecalibrationError(f"{parent.dir}/calibration.yaml: covariance: {err}: it cannot serve as a "
                                 "prior (rerun without --keep-covariance)") from err

    def hook(problem: Problem) -> Problem:
        priors = gtsam.NonlinearFactorGraph()
        radius = set(problem.radius_keys.values())
        for i in range(problem.prior_graph.size()):
            f = problem.prior_graph.at(i)
            if set(f.keys()) <= radius:
                priors.add(f)
        for s in problem.specs:
            priors.add(barrier_factor(s))
        for s in reset:
            priors.add(prior_factor(s, parent.locals[s.name]))
        if joint is not None:
            priors.add(joint)
        problem.prior_graph = priors
        return problem

    prep = replace(session.prep, timings=dict(session.prep.timings))
    run = pipeline.calibrate(prep, initial_locals=parent.locals, progress=progress, problem_hook=hook)
    extra = {"mode": "keep_covariance", "freed": list(freed), "parent": parent.reference()}
    return replace(run, extra={**run.extra, **extra})


def check_options(free: Sequence[str], keep_covariance: bool, out_dir: Path, parent_dir: Path) -> None:
    """Option errors that need no data (so they are reported before any bag is read)."""
    if not free and not keep_covariance:
        raise RecalibrationError("--free: name the joint(s) whose parameters may have changed, e.g. "
                                 "--free chest_camera_joint (or use --keep-covariance or --check)")
    parent, out = Path(parent_dir).resolve(), Path(out_dir).resolve()
    if out == parent or out in parent.parents:
        raise RecalibrationError(f"the output folder {out_dir} would replace the earlier result {parent_dir} "
                                 "(an input of this run): give another folder with --out")


def write(run: pipeline.RunResult, session: Session, out_dir: Path, report: bool = True) -> Path:
    check_options(run.extra.get("freed") or ["-"], True, out_dir, session.parent.dir)
    return pipeline.write_result(run, out_dir, report=report)


# -- check mode ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class NullDistribution:
    """χ² of the fixed-parameter fit under "nothing changed", with the earlier estimates' own error.

    The earlier estimates are off by δ ~ N(0, Σ_old), which adds J·δ to the new residuals: the
    statistic is Σ wᵢ χ²₁ with weights 1 (dof − n times) and 1 + λᵢ, λ = eig(Σ_old^½ I_new Σ_old^½),
    I_new the new data's information on the held parameters (landmarks and radii marginalised).
    Its p-value uses the moment-matched c·χ²_ν (Satterthwaite). With λ = 0 it is the plain χ²_dof.
    """

    dof: int
    eigenvalues: np.ndarray  # λ

    @property
    def excess(self) -> float:
        """Expected χ² above dof because the earlier estimates are not exact: tr(Σ_old I_new)."""
        return float(np.sum(self.eigenvalues))

    def moments(self) -> tuple[float, float]:
        lam = np.clip(self.eigenvalues, 0.0, None)
        plain = max(self.dof - len(lam), 0)
        mean = plain + float(np.sum(1.0 + lam))
        var = 2.0 * (plain + float(np.sum((1.0 + lam) ** 2)))
        return mean, var

    def sf(self, statistic: float) -> float:
        from scipy.stats import chi2

        if self.dof <= 0:
            return float("nan")
        mean, var = self.moments()
        c, nu = var / (2.0 * mean), 2.0 * mean * mean / var
        return float(chi2.sf(statistic / c, nu))


@dataclass(frozen=True)
class LinkTest:
    joint: str
    parameters: list[str]
    axes: int
    statistic: float  # χ² (scaled) with this joint freed alone
    dof: int
    drop: float  # statistic with everything fixed minus with this joint freed
    p_value: float
    consistent: bool  # freeing this joint alone makes the data consistent
    change: dict[str, Any]  # spec name -> estimated change (xyz/rpy or δ)


@dataclass(frozen=True)
class CheckResult:
    parent: dict[str, Any]
    alpha: float
    observations: int
    landmarks: int
    chi2: float  # sum of squared whitened residuals, earlier parameters fixed
    dof: int
    scale: float  # the parent's variance factor when > 1, else 1
    excess: float  # expected χ² above dof from the earlier estimates' uncertainty
    p_value: float  # with the earlier uncertainty (the verdict's p)
    p_plain: float  # χ²_dof, as if the earlier estimates were exact
    consistent: bool
    links: list[LinkTest] = field(default_factory=list)
    most_likely: str | None = None

    @property
    def statistic(self) -> float:
        return self.chi2 / self.scale

    @property
    def verdict(self) -> str:
        return "consistent" if self.consistent else "inconsistent"

    def document(self) -> dict[str, Any]:
        doc: dict[str, Any] = {
            "fg_calib_version": __version__,
            "parent": self.parent,
            "test": {"verdict": self.verdict, "p_value": self.p_value, "alpha": self.alpha,
                     "chi2": self.chi2, "scale": self.scale, "statistic": self.statistic, "dof": self.dof,
                     "statistic_per_dof": self.statistic / self.dof if self.dof > 0 else float("nan"),
                     "expected_excess": self.excess, "p_value_plain": self.p_plain,
                     "observations": self.observations, "landmarks": self.landmarks,
                     "method": "earlier parameters fixed, landmarks (and class radii) solved by least squares on "
                               "the new data; statistic = chi2 of the whitened residuals / max(1, earlier variance "
                               "factor), dof = 3 obs - 3 landmarks - radii; p_value accounts for the earlier "
                               "estimates' covariance (expected_excess = tr(Sigma_old I_new)), p_value_plain "
                               "treats them as exact"},
        }
        if self.links:
            doc["links"] = [{"joint": t.joint, "parameters": t.parameters, "axes": t.axes,
                             "statistic": t.statistic, "dof": t.dof, "drop": t.drop, "p_value": t.p_value,
                             "consistent_when_freed": t.consistent, "change": t.change} for t in self.links]
        if self.most_likely is not None:
            best = next(t for t in self.links if t.joint == self.most_likely)
            doc["most_likely_moved"] = {"joint": best.joint, "drop": best.drop,
                                        "explains_the_data": best.consistent}
        return doc


def _fit(session: Session, specs: Sequence[ParamSpec]) -> tuple[float, int, Problem, gtsam.Values]:
    """Solve the new data with only ``specs`` free (on the earlier model); chi2 and dof of the data."""
    # plain least squares: the test statistic is the minimum of the sum of squares over the free
    # variables (a robust kernel's minimiser would overstate it, and converges slowly when misfit)
    cfg = replace(session.cfg, solver=replace(session.cfg.solver, robust="none"))
    prep = _held_prep(session, specs)
    problem = build_problem(cfg, prep.tree, prep.data, prep.assoc, list(specs))
    result = solve(problem.graph, problem.initial, cfg.solver)
    r = analysis.data_residuals(problem, result.values)
    free_axes = sum(len(s.free) for s in specs) + len(problem.radius_keys)
    return float(np.sum(r**2)), r.size - 3 * len(problem.landmark_keys) - free_axes, problem, result.values


def _new_information(session: Session, values: gtsam.Values) -> tuple[list[str], np.ndarray]:
    """The new data's information on every parameter axis at the fixed-parameter fit (landmarks
    marginalised, class radii marginalised with their priors), in axis_names(specs) order."""
    cfg = replace(session.cfg, solver=replace(session.cfg.solver, robust="none"))
    prep = _held_prep(session, session.specs)
    problem = build_problem(cfg, prep.tree, prep.data, prep.assoc, session.specs)
    v = gtsam.Values(values)
    for s in session.specs:
        v.insert(s.key, gtsam.Pose3() if s.kind == "origin" else np.zeros(1))
    axes = analysis.calibration_axes(problem)
    info, _ = analysis.schur_information(problem, v, axes)
    names = [a.name for a in axes]
    p = [i for i, a in enumerate(axes) if not a.name.startswith("radius.")]
    r = [i for i, a in enumerate(axes) if a.name.startswith("radius.")]
    out = info[np.ix_(p, p)]
    if r:
        prior = np.diag([1.0 / axes[i].prior_sigma**2 for i in r])
        out = out - info[np.ix_(p, r)] @ np.linalg.solve(info[np.ix_(r, r)] + prior, info[np.ix_(r, p)])
    return [names[i] for i in p], 0.5 * (out + out.T)


def _null(dof: int, info: np.ndarray | None, cov: np.ndarray | None, free: Sequence[int], scale: float
          ) -> NullDistribution:
    """Null distribution with the axes ``free`` re-estimated (they become nuisance: Schur them out)."""
    if info is None or cov is None:
        return NullDistribution(dof, np.zeros(0))
    held = [i for i in range(len(info)) if i not in set(free)]
    i_h = info[np.ix_(held, held)]
    if free:
        f = list(free)
        i_ff = info[np.ix_(f, f)]
        i_h = i_h - info[np.ix_(held, f)] @ np.linalg.pinv(i_ff) @ info[np.ix_(f, held)]
    c = cov[np.ix_(held, held)] / scale  # the statistic is divided by the scale, so is the excess
    w, v = np.linalg.eigh(0.5 * (c + c.T))
    root = v * np.sqrt(np.clip(w, 0.0, None))
    lam = np.linalg.eigvalsh(root.T @ i_h @ root)
    return NullDistribution(dof, np.clip(lam, 0.0, None))


def check(session: Session, alpha: float = DEFAULT_ALPHA, candidates: Sequence[str] = ()) -> CheckResult:
    if not 0.0 < alpha < 1.0:
        raise RecalibrationError(f"--alpha: expected a significance level in (0, 1), got {alpha}")
    chi2, dof, problem, values = _fit(session, [])
    if dof <= 0:
        raise DataError(f"the new data has {len(problem.observations)} observations of "
                        f"{len(problem.landmark_keys)} landmarks: too few to test (dof {dof}); record more scenes")
    scale = max(1.0, session.parent.variance_factor)
    names = axis_names(session.specs)
    try:
        cov: np.ndarray | None = session.parent.covariance(names)
        _, info = _new_information(session, values)
    except RecalibrationError:
        cov, info = None, None  # no usable earlier covariance: the plain test
    stat = chi2 / scale
    null = _null(dof, info, cov, [], scale)
    p = null.sf(stat)
    res = CheckResult(session.parent.reference(), alpha, len(problem.observations), len(problem.landmark_keys),
                      chi2, dof, scale, null.excess, p, NullDistribution(dof, np.zeros(0)).sf(stat), p >= alpha)
    if res.consistent:
        return res
    joints = list(candidates) or list(dict.fromkeys(s.joint for s in session.specs))
    links = []
    for j in joints:
        specs = _subset(session.specs, [j])
        c2, d2, _, fitted = _fit(session, specs)
        change: dict[str, Any] = {}
        for s in specs:
            if s.kind == "origin":
                est = _origin_estimate(fitted.atPose3(s.key).matrix())
                change[s.name] = {a: est[a] for a in s.free}
            else:
                change[s.name] = float(fitted.atVector(s.key)[0])
        free = [i for i, n in enumerate(names) if n in set(axis_names(specs))]
        pj = _null(d2, info, cov, free, scale).sf(c2 / scale)
        links.append(LinkTest(j, [s.name for s in specs], sum(len(s.free) for s in specs), c2 / scale, d2,
                              (chi2 - c2) / scale, pj, pj >= alpha, change))
    best = max(links, key=lambda t: t.drop) if links else None
    return replace(res, links=links, most_likely=best.joint if best else None)


def write_check(result: CheckResult, out_dir: Path, inputs: Sequence[Path]) -> Path:
    """Write ``check.yaml`` into ``out_dir`` (created if needed; other files there are left alone)."""
    out_dir = Path(out_dir)
    export.check_not_input(out_dir, list(inputs))
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".check.yaml.tmp-", dir=out_dir)
        os.close(fd)
    except OSError as err:
        raise export.OutputError(f"cannot write into {out_dir}: {err.strerror}") from err
    try:
        export.write_yaml(Path(tmp), result.document(),
                          f"# fg_calib {__version__} recalibrate --check: is the new data consistent with the earlier "
                          "calibration?\n")
        os.replace(tmp, out_dir / "check.yaml")
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return out_dir / "check.yaml"


def _p(p: float) -> str:
    return "<1e-300" if p == 0.0 else f"{p:.3g}"


def print_check(result: CheckResult, console) -> None:
    from rich.table import Table

    per = result.statistic / result.dof
    scale = f" (scaled by the earlier variance factor {result.scale:.2f})" if result.scale > 1 else ""
    console.print(f"new data vs the earlier calibration {result.parent['result']}: {result.observations} observations "
                  f"of {result.landmarks} landmarks")
    console.print(f"chi-square {result.statistic:.1f} on {result.dof} dof{scale}, {per:.2f} per dof "
                  f"(expected excess from the earlier estimates' uncertainty {result.excess:.1f}): "
                  f"p = {_p(result.p_value)} (alpha {result.alpha:g}): {result.verdict}")
    if not result.links:
        return
    table = Table(title="freeing one link at a time (earlier estimates for all others)")
    for col in ("link", "axes", "chi-square", "drop", "p", "consistent", "change (m, rad)"):
        table.add_column(col, justify="left" if col in ("link", "change (m, rad)") else "right")
    for t in sorted(result.links, key=lambda t: -t.drop):
        parts = []
        for name, c in t.change.items():
            if isinstance(c, dict):
                parts.append(" ".join(f"{a} {v:+.4f}" for a, v in c.items()))
            else:
                parts.append(f"{name} {c:+.4f}")
        table.add_row(t.joint, str(t.axes), f"{t.statistic:.1f}", f"{t.drop:.1f}", _p(t.p_value),
                      "yes" if t.consistent else "no", "; ".join(parts))
    console.print(table)
    best = next(t for t in result.links if t.joint == result.most_likely)
    console.print(f"most likely moved: {best.joint} (chi-square drop {best.drop:.1f}; "
                  + ("freeing it alone makes the data consistent)" if best.consistent
                     else "freeing it alone does not make the data consistent: more than one link may have "
                          "moved, try --free with several)"))
