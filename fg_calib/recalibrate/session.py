"""The earlier result (:class:`Parent`, checked against the config), ``--free``, :func:`compose` and the
new data (:class:`Session`), shared by every recalibrate mode (see the package doc)."""

from __future__ import annotations

import difflib
import hashlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from fg_calib import calibration_file, export, pipeline, se3
from fg_calib.config import AXES, Config
from fg_calib.errors import RecalibrationError
from fg_calib.graph import ParamSpec, parameter_specs
from fg_calib.results import Prepared
from fg_calib.robot import KinematicTree, Offsets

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
        m = m[np.ix_(idx, idx)]
        if not np.isfinite(m).all():
            row = names[int(np.flatnonzero(~np.isfinite(m).all(axis=1))[0])]
            raise RecalibrationError(f"{self.dir}/calibration.yaml: covariance row {row} is not finite: it cannot "
                                     "serve as a prior (rerun without --keep-covariance)")
        return m

    def sigma(self, spec: ParamSpec) -> Any:
        return self.doc["parameters"][spec.name].get("sigma")

    @property
    def intrinsics(self) -> dict[str, dict[str, float]]:
        """Camera name -> the intrinsics the earlier run refined (calibration.yaml's ``intrinsics.CAMERA.values``,
        px or unitless), for the cameras it refined; what the new data is projected with."""
        block = self.doc.get("intrinsics") or {}
        return {cam: dict(entry.get("values") or {}) for cam, entry in block.items()
                if isinstance(entry, dict) and entry.get("refined")}


def _file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


_NOT_FINITE = ("is {value}, not a finite number: that result cannot be the starting point; rerun "
               "'fgcalib run' for a new one, or give the result folder of another run")


def _origin_matrix(est: Any, where: str) -> np.ndarray:
    if not isinstance(est, dict) or any(not isinstance(est.get(a), (int, float)) for a in AXES):
        raise RecalibrationError(f"{where}: expected an estimate {{x, y, z, roll, pitch, yaw}}")
    for a in AXES:
        if not math.isfinite(est[a]):
            raise RecalibrationError(f"{where}.{a} " + _NOT_FINITE.format(value=est[a]))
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
    doc = calibration_file.load(result_dir)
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
            local[s.name] = s.local_of(m)
        else:
            if not isinstance(est, (int, float)):
                raise RecalibrationError(f"{where}: parameters.{s.name}.estimate: expected a number")
            if not math.isfinite(est):
                raise RecalibrationError(f"{where}: parameters.{s.name}.estimate " + _NOT_FINITE.format(value=est))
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
    prep: Prepared  # new data, associated with the earlier calibration; tree = original


def open_session(cfg: Config, result_dir: Path, free: Sequence[str] = (),
                 progress: Callable[[str, int, int], None] | None = None) -> tuple[Session, list[str]]:
    """Check the parent and --free before reading any bag, then read and associate the new data
    (pipeline.prepare; /tf angles are read with the URDF as written, association uses the earlier
    calibration)."""
    tree = KinematicTree.load(cfg.robot.urdf, cfg.robot.base_frame).with_landmarks(cfg.landmarks)
    specs = parameter_specs(cfg, tree)
    parent = load_parent(result_dir, tree, specs)
    freed = resolve_free(free, specs, tree)
    prep = pipeline.prepare(cfg, progress, tree=tree, model=tree.with_offsets(parent.offsets),
                            intrinsics=parent.intrinsics)
    return Session(cfg, tree, specs, parent, prep), freed


def held_prep(session: Session, specs: Sequence[ParamSpec]) -> Prepared:
    """The new data on the robot with the earlier calibration baked in, estimating only ``specs`` (as
    corrections on it): what hold mode solves and what the change detector fits."""
    model = session.tree.with_offsets(session.parent.offsets)
    return replace(session.prep, tree=model, specs=list(specs), timings=dict(session.prep.timings))


def specs_of(specs: Sequence[ParamSpec], joints: Sequence[str]) -> list[ParamSpec]:
    """The parameters of ``joints`` (a --free list), in config order."""
    return [s for s in specs if s.joint in joints]
