"""The config schema (docs/config.md; key names are pinned) as frozen dataclasses, and its YAML loader.

Every error names the file and the key path (``parameters[2].free[1]``) and, for unknown keys, the
closest known key. Paths in the file are relative to the config file.
"""

from __future__ import annotations

import glob
import os
import stat
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import yaml

from fg_calib.camera_model import PINHOLE, coefficient_names, full_distortion
from fg_calib.errors import ConfigError, InputError, SchemaError
from fg_calib.schema import YamlLimitError, build, check, fail, load_yaml, suggest
from fg_calib.se3 import AXES


@dataclass(frozen=True)
class RobotConfig:
    urdf: Path
    base_frame: str | None = None


@dataclass(frozen=True)
class MeasurementField:
    """One observation each entry of a measurement file holds (docs/config.md, "Plain-file datasets")."""

    key: str  # the entry's key that holds it
    topic: str  # the camera (cameras[].topic) that measured it
    label: str  # its detection label (a landmark's label)
    kind: Literal["pose", "point"] = "pose"  # {x, y, z, qw, qx, qy, qz} (m, unit quaternion) | {x, y, z} (m)
    frame: str | None = None  # the frame it is given in (default: the camera's frame)


@dataclass(frozen=True)
class MeasurementMapping:
    """How a foreign measurement file (a mapping of entries, e.g. industrial_calibration's
    measurements.yaml) reads as a plain-file dataset."""

    observations: tuple[MeasurementField, ...] = field(
        metadata=check("non-empty", message="the list is empty: name the key of at least one observation"))
    # entry key -> the joints its list of positions is for, in order (rad or m)
    joints: dict[str, tuple[str, ...]] = field(default_factory=dict)
    # stamp: the entry keys are times in s (e.g. Unix time); id: sample ids, stamped 0, 1, 2, ... s in file order
    keys: Literal["stamp", "id"] = "stamp"


@dataclass(frozen=True)
class BagConfig:
    path: str  # a file/dir or a glob, relative to the config file
    group: str | None = None
    # s without any detection that starts a new scene; None: one scene per bag
    scene_gap: float | None = field(default=1.0, metadata=check("> 0"))
    # auto: a .yaml/.yml/.csv file is a plain-file dataset (format samples), anything else a ROS bag;
    # measurements: a foreign measurement file read through `mapping`
    format: Literal["auto", "ros", "samples", "measurements"] = "auto"
    mapping: MeasurementMapping | None = None


@dataclass(frozen=True)
class KinematicsConfig:
    source: Literal["joint_states", "tf"] = "joint_states"
    topic: str = "/joint_states"
    # s: a detection further than this from any joint sample is dropped
    sync_tolerance: float = field(default=0.05, metadata=check("> 0"))
    # rad or m: joints moving less than this count as still (views merge)
    static_tolerance: float = field(default=1e-3, metadata=check(">= 0"))
    # auto: still while no joint moves beyond its measured jitter (static_tolerance the floor);
    # fixed: while no joint leaves the segment's first position by more than static_tolerance
    stillness: Literal["auto", "fixed"] = "auto"


@dataclass(frozen=True)
class IntrinsicsConfig:
    """A pixel camera's pinhole and distortion (docs/config.md, "cameras[i].intrinsics"): read from a
    sensor_msgs/CameraInfo topic, or given here; optionally refined (``free``) under their priors."""

    camera_info: str | None = None  # a sensor_msgs/CameraInfo topic; else fx, fy, cx, cy below
    fx: float | None = field(default=None, metadata=check("> 0"))  # px
    fy: float | None = field(default=None, metadata=check("> 0"))  # px
    cx: float | None = None  # px
    cy: float | None = None  # px
    distortion_model: str = "plumb_bob"  # plumb_bob | rational_polynomial (CameraInfo's names)
    distortion: tuple[float, ...] = ()  # CameraInfo's D order; empty: none
    # the camera frame's axes: true: optical (z forward, x right, y down); false: a REP 103 body frame
    # (x forward, y left, z up), rotated to the optical one; None: optical when the name ends in _optical_frame
    optical: bool | None = None
    free: tuple[str, ...] = ()  # refined intrinsics: fx, fy, cx, cy and the model's coefficients (k1, p1, ...)
    sigma_focal: float = field(default=10.0, metadata=check("> 0"))  # px, prior sigma of a free fx, fy
    sigma_center: float = field(default=10.0, metadata=check("> 0"))  # px, prior sigma of a free cx, cy
    sigma_distortion: float = field(default=0.05, metadata=check("> 0"))  # prior sigma of a free coefficient

    @property
    def names(self) -> tuple[str, ...]:
        """fx, fy, cx, cy and the distortion model's coefficients: what ``free`` may name."""
        return PINHOLE + coefficient_names(self.distortion_model)


@dataclass(frozen=True)
class CameraConfig:
    name: str
    frame: str
    topic: str
    # this camera's noise: the config's `noise:` with the keys given under the camera's own `noise:`
    # replaced (a wrist ZED mini and a chest ZED 2 differ); None: the config's `noise:` as it is
    noise: NoiseConfig | None = None
    # the detector's class id (as the message gives it, e.g. ROS 1 vision_msgs' int64 id) -> object label;
    # ids not listed are used as the label text
    labels: dict[str, str] = field(default_factory=dict)
    # what the camera measures: point (a 3-D point in its frame, m), pixel (an image point, px) or pose
    # (a target's 6-DOF pose); the graph's measurement function of the camera-frame point (graph/targets.py)
    observation: Literal["point", "pixel", "pose"] = "point"
    # a camera of 2-D detections (vision_msgs/Detection2DArray): its pinhole and distortion
    intrinsics: IntrinsicsConfig | None = None
    # a 2-D detection's image point: its bbox centre, or its best hypothesis' pose position (x, y) in px
    pixel: Literal["bbox_center", "result_pose"] = "bbox_center"


@dataclass(frozen=True)
class AssociationConfig:
    labels: Literal["strict", "ignore"] = "strict"
    gate: float = field(default=0.10, metadata=check("> 0"))  # m
    # a per-camera track needs this many frames (drops flickering false positives)
    min_detections: int = field(default=3, metadata=check("> 0"))
    min_score: float = 0.0  # detections with a lower detector score are dropped (messages without scores: 1.0)
    # fixed: one association under the nominal model within ``gate`` (then pipeline's second look);
    # predicted: a Mahalanobis gate from the predicted uncertainty, re-associated after every solve
    method: Literal["fixed", "predicted"] = "predicted"
    max_rounds: int = field(default=6, metadata=check("> 0"))  # associate -> solve rounds (method: predicted)


@dataclass(frozen=True)
class ClassConfig:
    # m; the surface offset for this class (or the prior mean when estimated)
    radius: float | None = field(default=None, metadata=check(">= 0"))
    # m; prior sigma of the radius when surface_offset is 'estimate'
    sigma: float = field(default=0.01, metadata=check("> 0"))


@dataclass(frozen=True)
class ObjectsConfig:
    surface_offset: float | Literal["estimate"] = field(default=0.0, metadata=check(">= 0"))
    classes: dict[str, ClassConfig] = field(default_factory=dict)


@dataclass(frozen=True)
class ParameterConfig:
    joints: tuple[str, ...]
    offset: Literal["origin", "angle"]
    free: tuple[str, ...] = AXES
    # this entry's prior sigmas (and bounds) instead of priors.translation / priors.rotation: a camera
    # stand's pose known to decimetres next to DH offsets known to millimetres; None: the priors: ones
    prior_translation: float | None = field(default=None, metadata=check("> 0"))  # m
    prior_rotation: float | None = field(default=None, metadata=check("> 0"))  # rad


@dataclass(frozen=True)
class PriorsConfig:
    translation: float = field(default=0.05, metadata=check("> 0"))  # m, prior sigma of free translation axes
    # rad, prior sigma of free rotation axes and angle offsets
    rotation: float = field(default=0.3927, metadata=check("> 0"))
    bound_translation: float | None = field(default=None, metadata=check("> 0"))  # m; None: same as `translation`
    bound_rotation: float | None = field(default=None, metadata=check("> 0"))  # rad; None: same as `rotation`

    @property
    def bounds(self) -> tuple[float, float]:
        return (self.bound_translation or self.translation, self.bound_rotation or self.rotation)


@dataclass(frozen=True)
class NoiseConfig:
    model: Literal["isotropic", "stereo"] = "stereo"
    sigma: float = field(default=0.005, metadata=check("> 0"))  # m, isotropic per-frame sigma
    sigma_lateral: float = field(default=0.003, metadata=check("> 0"))  # m, stereo: across the viewing ray
    range_a: float = field(default=0.002, metadata=check("> 0"))  # m, stereo: sigma_range(r) = a + b r^2
    range_b: float = field(default=0.004, metadata=check(">= 0"))  # 1/m
    # m, an extra isotropic per-view part (on top of static_share's) that does not average down over frames
    view_sigma: float = field(default=0.002, metadata=check(">= 0"))
    # share of the per-frame covariance that repeats in every frame of a view (does not average down):
    # a view of n frames has Σ_frame·(s + (1 − s)/n); 0: every frame independent
    static_share: float = field(default=0.0, metadata=check(">= 0", "<= 1"))
    # the same across the viewing ray, when it differs from along it (what noise.estimate finds);
    # None: static_share
    static_share_across: float | None = field(default=None, metadata=check(">= 0", "<= 1"))
    # estimate this camera's noise from the data (noise_model.py): the frames' scatter within views gives
    # the i.i.d. part, the residuals the static part, along and across the ray
    estimate: bool = False
    # 6-DOF pose observations (cameras[].observation: pose): sigma of each position axis (m) and of each
    # rotation axis (rad) of the measured camera_T_target, in the target frame
    pose_position: float = field(default=0.001, metadata=check("> 0"))
    pose_rotation: float = field(default=0.001, metadata=check("> 0"))
    # px, a 2-D detection's per-frame sigma in u and v (cameras with intrinsics); a view of n frames has
    # pixel_sigma²·(s + (1 − s)/n) + pixel_view_sigma² per axis (s = static_share)
    pixel_sigma: float = field(default=1.0, metadata=check("> 0"))
    pixel_view_sigma: float = field(default=0.0, metadata=check(">= 0"))  # px, per view, does not average down


@dataclass(frozen=True)
class SolverConfig:
    method: Literal["levenberg_marquardt", "dogleg", "gauss_newton"] = "levenberg_marquardt"
    robust: Literal["none", "huber", "cauchy"] = "huber"
    # whitened units: the norm of a 3-D inlier residual follows a chi(3) law, which stays below
    # sqrt(chi2_3(0.95)) = 2.80 95% of the time; a 1-D threshold such as 2.0 would down-weight a
    # quarter of the good views (and IRLS then converges slowly: 18 LM iterations on the demo, not 11)
    robust_k: float = field(default=2.8, metadata=check("> 0"))
    max_iterations: int = field(default=100, metadata=check("> 0"))
    relative_tolerance: float = field(default=1e-10, metadata=check(">= 0"))
    # m or rad: converged when no variable moves more than this in an iteration
    step_tolerance: float = field(default=1e-9, metadata=check(">= 0"))
    # once the fit has settled, linearise the robust kernel with its curvature (same minimum as IRLS,
    # fewer iterations: docs/model.md, "Robust kernels"); false: IRLS throughout (GTSAM's Robust)
    robust_curvature: bool = False


LANDMARK_KINDS = ("free", "fixed", "attached")
TRANSLATION_AXES = ("x", "y", "z")


@dataclass(frozen=True)
class TargetPointConfig:
    """One point of a rigid target (a marker corner, an LED): its detection label and its position in
    the target's frame (m)."""

    label: str
    xyz: tuple[float, ...] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class LandmarkConfig:
    """One entry of ``landmarks:`` (docs/config.md, "landmarks"): what a detection label is.

    ``free``: a point per scene, associated by the gate (today's objects). ``fixed``: one variable for all
    scenes (a marker or board on the table): ``xyz``/``rpy`` its base-frame pose (optional: default from
    the data, then every axis is estimated). ``attached``: fixed in ``link``'s frame (an LED, a marker on
    the flange): ``xyz``/``rpy`` is link_T_target, a fixed frame ``<name>`` on joint ``<name>_joint``.
    ``free`` lists the pose's estimated axes (default none: known); ``prior_*`` their prior sigmas."""

    name: str
    kind: Literal["free", "fixed", "attached"]
    link: str | None = None
    labels: tuple[str, ...] = ()
    xyz: tuple[float, ...] | None = None  # m
    rpy: tuple[float, ...] | None = None  # rad, URDF's fixed-axis roll-pitch-yaw
    points: tuple[TargetPointConfig, ...] = ()  # default: one point at the target's origin
    free: tuple[str, ...] = ()
    prior_translation: float | None = field(default=None, metadata=check("> 0"))  # m; None: priors.translation
    prior_rotation: float | None = field(default=None, metadata=check("> 0"))  # rad; None: priors.rotation

    @property
    def joint(self) -> str:
        """The fixed joint an attached target hangs from (its frame is ``name``)."""
        return f"{self.name}_joint"

    @property
    def rigid(self) -> bool:
        """A target with several points: its variable (fixed) is a Pose3, else a Point3."""
        return len(self.points) >= 2

    @property
    def point_labels(self) -> dict[str, tuple[float, float, float]]:
        """Detection label -> the point it is, in the target's frame (m)."""
        if self.points:
            return {p.label: (float(p.xyz[0]), float(p.xyz[1]), float(p.xyz[2])) for p in self.points}
        return {label: (0.0, 0.0, 0.0) for label in self.labels}

    @property
    def pose(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The nominal (xyz, rpy), zeros where not given (m, rad)."""
        return self.xyz or (0.0, 0.0, 0.0), self.rpy or (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class OutputConfig:
    dir: Path


@dataclass(frozen=True)
class Config:
    robot: RobotConfig
    bags: tuple[BagConfig, ...] = field(metadata=check("non-empty", message="the list is empty: name at least one bag"))
    cameras: tuple[CameraConfig, ...] = field(
        metadata=check("non-empty", message="the list is empty: name at least two cameras"))
    parameters: tuple[ParameterConfig, ...]
    output: OutputConfig
    kinematics: KinematicsConfig = KinematicsConfig()
    association: AssociationConfig = AssociationConfig()
    objects: ObjectsConfig = ObjectsConfig()
    priors: PriorsConfig = PriorsConfig()
    noise: NoiseConfig = NoiseConfig()
    solver: SolverConfig = SolverConfig()
    source: Path | None = None  # the file this was loaded from
    base_dir: Path = Path(".")
    # what detection labels are (docs/config.md, "landmarks"); empty: every object is free (today)
    landmarks: tuple[LandmarkConfig, ...] = ()

    def landmark_of_label(self) -> dict[str, LandmarkConfig]:
        """Detection label -> the fixed or attached landmark it belongs to (free ones are not listed)."""
        return {label: lm for lm in self.landmarks if lm.kind != "free" for label in lm.point_labels}

    def bag_paths(self) -> list[tuple[Path, BagConfig]]:
        """Every bag the config names, globs expanded (sorted, so runs are deterministic)."""
        out: list[tuple[Path, BagConfig]] = []
        named: dict[Path, int] = {}
        for i, b in enumerate(self.bags):
            pattern = str(self.base_dir / b.path)
            hits = sorted(glob.glob(pattern)) if any(c in b.path for c in "*?[") else [pattern]
            if pattern.endswith(".bag") and hits != [pattern]:
                # a killed `rosbag record` leaves X.bag.active: list it, so reading says to reindex it
                hits = sorted(hits + glob.glob(pattern + ".active"))
            hits = [h for h in hits if os.path.lexists(h)]  # a dangling link is named below, not skipped
            if not hits:
                raise ConfigError(f"{self.source}: bags[{i}].path: no bag at {pattern}: "
                                  "fix the path (relative to the config file)", file=self.source, key=f"bags[{i}].path")
            for h in hits:
                # reading a FIFO or a device blocks forever, a symlink loop reads as no file at all
                kind = special_file(Path(h))
                if kind is not None:
                    raise ConfigError(f"{self.source}: bags[{i}].path: {h} is {kind}: a bag must be a regular file "
                                      "or a ROS 2 bag folder; fix the path or remove it", file=self.source,
                                      key=f"bags[{i}].path")
                first = named.setdefault(Path(h).resolve(), i)
                if first != i:
                    raise ConfigError(f"{self.source}: bags[{i}].path: {h} is already named by bags[{first}]: "
                                      "list each bag once (its data would count twice)", file=self.source,
                                      key=f"bags[{i}].path")
            out += [(Path(h), b) for h in hits]
        return out


def special_file(path: Path) -> str | None:
    """What ``path`` is when it is neither a regular file nor a folder (following symlinks): "a FIFO",
    "a socket", "a device", "a symbolic link that leads nowhere (dangling or a loop)"; None otherwise."""
    try:
        mode = path.stat().st_mode
    except OSError as err:  # ENOENT through a dangling link, ELOOP for a loop
        return ("a symbolic link that leads nowhere (dangling or a loop)" if path.is_symlink()
                else f"not accessible ({err.strerror})")
    if stat.S_ISREG(mode) or stat.S_ISDIR(mode):
        return None
    return ("a FIFO (named pipe)" if stat.S_ISFIFO(mode) else "a socket" if stat.S_ISSOCK(mode)
            else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else "not a regular file")


def joint_names(entry: Any, here: str) -> list[str]:
    """The joints an entry of ``parameters:`` (or of a scenario's ``truth:``) names: ``joint: NAME`` or
    ``joints: [NAMES]``, exactly one of them; the entry must also give its ``offset``."""
    if not isinstance(entry, dict):
        fail(here, "expected a mapping")
    if ("joint" in entry) == ("joints" in entry):
        fail(here, "give exactly one of 'joint: NAME' or 'joints: [NAMES]'")
    key = "joint" if "joint" in entry else "joints"
    names = [entry[key]] if key == "joint" else entry[key]
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        fail(f"{here}.{key}", "expected a joint name" if key == "joint" else "expected a list of joint names")
    if "offset" not in entry:
        fail(f"{here}.offset", "required key is missing (origin or angle)")
    return names


def parse_parameters(raw: Any, where: str) -> tuple[ParameterConfig, ...]:
    """The ``parameters:`` list (the scenario's ``calibrate:``): ``joint``/``joints`` entries, free axes in
    canonical order; SchemaError at ``where`` (the list's key) for a bad entry."""
    if not isinstance(raw, list) or not raw:
        fail(where, "expected a non-empty list of {joint: NAME, offset: origin|angle, free: [...]}")
    out = []
    for i, entry in enumerate(raw):
        here = f"{where}[{i}]"
        names = joint_names(entry, here)
        entry = {k: v for k, v in entry.items() if k not in ("joint", "joints")}
        p = build(entry, ParameterConfig, here, skip=("joints",), extra={"joints": tuple(names)})
        for k, axis in enumerate(p.free):
            if axis not in AXES:
                fail(f"{here}.free[{k}]", f"unknown axis {axis!r}" + suggest(axis, list(AXES)))
        if p.offset == "angle" and "free" in entry:
            fail(f"{here}.free", "an angle offset has one value; 'free' applies to origin offsets only")
        if len(set(p.free)) != len(p.free) or not p.free:
            fail(f"{here}.free", "list each axis once, at least one")
        free = tuple(a for a in AXES if a in p.free)
        out.append(replace(p, joints=tuple(names), free=free))
    return tuple(out)


def _resolve(p: Path) -> Path:
    """Absolute, normalised path (so messages and outputs name files unambiguously)."""
    return Path(p).resolve()


def parse(data: Any, source: Path | None = None) -> Config:
    """Build a Config from already-parsed YAML (paths resolved against ``source``'s folder)."""
    base = source.parent if source else Path(".")
    try:
        if not isinstance(data, dict):
            fail("config", "the file must hold a mapping of sections (robot, bags, cameras, ...)")
        data = dict(data)
        params = parse_parameters(data.pop("parameters", None), "parameters")
        out_dir = base / _output_dir(data.pop("output", None), source)
        data["parameters"] = []
        data["output"] = {"dir": "."}
        overrides = _pop_camera_noise(data)
        cfg = build(data, Config, "", skip=("source", "base_dir"))
        cfg = replace(cfg, cameras=_with_camera_noise(cfg, overrides))
        _check_unique(cfg, params)
        _check_bag_formats(cfg)
        _check_intrinsics(cfg)
        _check_landmarks(cfg)
    except SchemaError as err:
        raise ConfigError.in_file(source, err, name=str(source) if source else "config") from None
    return Config(
        robot=RobotConfig(_resolve(base / cfg.robot.urdf), cfg.robot.base_frame),
        bags=cfg.bags, cameras=cfg.cameras, parameters=params,
        output=OutputConfig(out_dir.resolve() if source else out_dir),
        kinematics=cfg.kinematics, association=cfg.association, objects=cfg.objects,
        priors=cfg.priors, noise=cfg.noise, solver=cfg.solver,
        source=source, base_dir=base, landmarks=cfg.landmarks,
    )


def _output_dir(out: Any, source: Path | None) -> str:
    """``output.dir`` as given, relative to the config's folder (default ``out/<config name>``)."""
    out = out or {}
    if not isinstance(out, dict) or set(out) - {"dir"}:
        fail("output", "expected {dir: PATH}")
    if "dir" in out and not isinstance(out["dir"], str):
        fail("output.dir", f"expected a path, got {out['dir']!r}")
    return str(out.get("dir", f"out/{source.stem if source else 'result'}"))


def _pop_camera_noise(data: dict[str, Any]) -> dict[int, Any]:
    """Take the cameras' own ``noise:`` blocks out of ``data`` (they apply on top of ``noise:``, once
    that is built)."""
    overrides: dict[int, Any] = {}
    if isinstance(data.get("cameras"), list):
        data["cameras"] = [dict(c) if isinstance(c, dict) else c for c in data["cameras"]]
        for i, c in enumerate(data["cameras"]):
            if isinstance(c, dict) and "noise" in c:
                overrides[i] = c.pop("noise")
    return overrides


def _with_camera_noise(cfg: Config, overrides: dict[int, Any]) -> tuple[CameraConfig, ...]:
    cameras = list(cfg.cameras)
    for i, raw in overrides.items():
        if not isinstance(raw, dict):
            fail(f"cameras[{i}].noise", "expected a mapping of noise keys (they replace those of noise: "
                                        "for this camera)")
        cameras[i] = replace(cameras[i], noise=build({**asdict(cfg.noise), **raw}, NoiseConfig,
                                                     f"cameras[{i}].noise"))
    return tuple(cameras)


def _check_bag_formats(cfg: Config) -> None:
    """A measurement file needs its mapping, and only it has one."""
    for i, b in enumerate(cfg.bags):
        if b.format == "measurements" and b.mapping is None:
            fail(f"bags[{i}].mapping", "format measurements needs a mapping: which keys hold the joint positions "
                                       "and the observations (docs/config.md, \"Plain-file datasets\")")
        if b.format != "measurements" and b.mapping is not None:
            fail(f"bags[{i}].mapping", f"a mapping applies to format: measurements only (this entry's format is "
                                       f"{b.format})")


def _check_intrinsics(cfg: Config) -> None:
    """Each camera's intrinsics: a CameraInfo topic or all of fx, fy, cx, cy; a known distortion model with a D
    of its length; free names that the model has."""
    for i, cam in enumerate(cfg.cameras):
        intr = cam.intrinsics
        if cam.observation == "pixel" and intr is None:
            fail(f"cameras[{i}].intrinsics", "required for observation: pixel: give camera_info: TOPIC (a "
                                             "sensor_msgs/CameraInfo topic) or fx, fy, cx, cy (px)")
        if intr is None:
            continue
        here = f"cameras[{i}].intrinsics"
        if cam.observation != "pixel":
            fail(here, f"a camera of observation {cam.observation!r} has no intrinsics: set observation: pixel "
                       "for a camera of 2-D detections, or remove intrinsics")
        given = [k for k in PINHOLE if getattr(intr, k) is not None]
        if intr.camera_info is not None and given:
            fail(here, f"give either camera_info (a sensor_msgs/CameraInfo topic) or fx, fy, cx, cy, not both "
                       f"(got camera_info and {', '.join(given)})")
        if intr.camera_info is None and len(given) != len(PINHOLE):
            missing = [k for k in PINHOLE if k not in given]
            fail(here, f"missing {', '.join(missing)}: give camera_info: TOPIC (a sensor_msgs/CameraInfo topic) "
                       "or all of fx, fy, cx, cy (px)")
        try:
            names = intr.names
        except ValueError as err:
            fail(f"{here}.distortion_model", str(err))
        if intr.camera_info is None:
            try:
                full_distortion(intr.distortion_model, intr.distortion)
            except ValueError as err:
                fail(f"{here}.distortion", str(err))
        for k, name in enumerate(intr.free):
            if name not in names:
                fail(f"{here}.free[{k}]", f"unknown intrinsic {name!r} for distortion_model {intr.distortion_model}"
                     + suggest(name, list(names)))
        if len(set(intr.free)) != len(intr.free):
            fail(f"{here}.free", "list each intrinsic once")


def _check_unique(cfg: Config, params: tuple[ParameterConfig, ...]) -> None:
    """Camera names are unique; a joint has at most one offset of each kind."""
    names = [c.name for c in cfg.cameras]
    if len(set(names)) != len(names):
        fail("cameras", f"camera names must be unique, got {names}")
    seen: dict[tuple[str, str], int] = {}
    for i, p in enumerate(params):
        for j in p.joints:
            if seen.get((j, p.offset)) == i:
                raise SchemaError(f"parameters[{i}].joints", f"joint {j!r} is listed twice: list each joint once",
                                  joint=j)
            if (j, p.offset) in seen:
                raise SchemaError(f"parameters[{i}]", f"joint {j!r} already has an {p.offset} offset "
                                                      f"in parameters[{seen[(j, p.offset)]}]", joint=j)
            seen[(j, p.offset)] = i


def _check_landmarks(cfg: Config) -> None:
    """Names unique, a label claimed by one landmark, and each kind's keys consistent (SchemaError at
    the key). Whether ``link`` is a link of the URDF is the robot's check (robot.py, with_landmarks)."""
    names: dict[str, int] = {}
    claimed: dict[str, str] = {}
    for i, lm in enumerate(cfg.landmarks):
        here = f"landmarks[{i}]"
        if lm.name in names:
            fail(f"{here}.name", f"landmark {lm.name!r} is already landmarks[{names[lm.name]}]: give each its own name")
        names[lm.name] = i
        _check_landmark(lm, here, any(c.observation == "pose" for c in cfg.cameras))
        for k, label in enumerate(lm.point_labels):
            if label in claimed:
                key = f"{here}.points[{k}].label" if lm.points else f"{here}.labels[{k}]"
                fail(key, f"label {label!r} is already landmark {claimed[label]!r}'s: a detection label is one "
                          "landmark (or one point of a target)")
            claimed[label] = lm.name


def _check_landmark(lm: LandmarkConfig, here: str, poses: bool = False) -> None:
    """One entry's keys against its kind; ``poses``: a camera measures 6-DOF poses (then a target of
    fewer than 3 points still has an orientation to estimate)."""
    for key in ("xyz", "rpy"):
        v = getattr(lm, key)
        if v is not None and len(v) != 3:
            fail(f"{here}.{key}", f"expected 3 numbers, got {len(v)}")
    for k, p in enumerate(lm.points):
        if len(p.xyz) != 3:
            fail(f"{here}.points[{k}].xyz", f"expected 3 numbers, got {len(p.xyz)}")
    if lm.points and lm.labels:
        fail(f"{here}.labels", "give either labels (a one-point landmark) or points (each with its label), not both")
    if len({p.label for p in lm.points}) != len(lm.points):
        fail(f"{here}.points", "each point needs its own label")
    if not lm.point_labels:
        fail(f"{here}.labels", "required: the detection labels of this landmark (or points with labels)")
    for k, axis in enumerate(lm.free):
        if axis not in AXES:
            fail(f"{here}.free[{k}]", f"unknown axis {axis!r}" + suggest(axis, list(AXES)))
    if len(set(lm.free)) != len(lm.free):
        fail(f"{here}.free", "list each axis once")
    if lm.kind == "free":
        for key in ("link", "xyz", "rpy"):
            if getattr(lm, key) is not None:
                fail(f"{here}.{key}", "a free landmark is a new point in every scene: it has no "
                                      f"{key}; use kind fixed or attached")
        if lm.free:
            fail(f"{here}.free", "a free landmark has no pose axes to estimate (it is estimated anyway): "
                                 "remove 'free', or use kind fixed or attached")
        if lm.points:
            fail(f"{here}.points", "a free landmark is one point: use kind fixed or attached for a rigid target")
        return
    if lm.kind == "attached" and not lm.link:
        fail(f"{here}.link", "required for an attached landmark: the URDF link it is fixed to")
    if lm.kind == "fixed" and lm.link is not None:
        fail(f"{here}.link", "a fixed landmark is in the base frame: remove 'link', or use kind attached")
    rotations = [a for a in lm.free if a not in TRANSLATION_AXES]
    if rotations and len(lm.points) < 3 and not poses:
        fail(f"{here}.free", f"{', '.join(rotations)}: a target of {len(lm.points) or 1} point(s) has no orientation "
                             "the data can fix: free only x, y, z, or give 3 or more points")
    if lm.kind == "fixed" and lm.xyz is None:
        need = list(TRANSLATION_AXES) + (["roll", "pitch", "yaw"] if lm.rigid and lm.rpy is None else [])
        lacking = [a for a in need if a not in lm.free]
        if lacking:
            fail(f"{here}.free", f"{', '.join(lacking)} not free, but no xyz"
                                 f"{'/rpy' if len(lacking) > 3 else ''} gives it: give the known pose, "
                                 "or free every axis (then the data place it)")


def read_yaml(path: Path, error: type[InputError] = ConfigError, what: str = "config file") -> Any:
    """Parse a YAML input file, raising ``error`` (the caller's layer) with the path in the message."""
    path = Path(path)
    if not path.exists():
        raise error(f"{what} {path} does not exist", file=path)
    if not path.is_file():
        raise error(f"{what} {path} is not a file (a folder or a device): give the path of a YAML file", file=path)
    try:
        return load_yaml(path)
    except YamlLimitError as err:
        raise error(f"{path}: {err}", file=path) from None
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise error(f"{path}: not valid YAML: {err}".replace("\n", " "), file=path) from err
    except OSError as err:
        raise error(f"{what} {path} cannot be read ({err.strerror}): check its permissions", file=path) from err


def load(path: Path) -> Config:
    return parse(read_yaml(path), Path(path))
