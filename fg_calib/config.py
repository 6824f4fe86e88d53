"""The config schema (DESIGN.md, "Inputs", pinned) as frozen dataclasses, and its YAML loader.

Every error names the file and the key path (``parameters[2].free[1]``) and, for unknown keys, the
closest known key. Paths in the file are relative to the config file.
"""

from __future__ import annotations

import difflib
import glob
import math
import types
import typing
from dataclasses import MISSING, asdict, dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any, Literal, Union, get_args, get_origin

import yaml

from fg_calib.errors import ConfigError

AXES = ("x", "y", "z", "roll", "pitch", "yaw")


@dataclass(frozen=True)
class RobotConfig:
    urdf: Path
    base_frame: str | None = None


@dataclass(frozen=True)
class BagConfig:
    path: str  # a file/dir or a glob, relative to the config file
    group: str | None = None
    scene_gap: float | None = 1.0  # s without any detection that starts a new scene; None: one scene per bag


@dataclass(frozen=True)
class KinematicsConfig:
    source: Literal["joint_states", "tf"] = "joint_states"
    topic: str = "/joint_states"
    sync_tolerance: float = 0.05  # s: a detection further than this from any joint sample is dropped
    static_tolerance: float = 1e-3  # rad or m: joints moving less than this count as still (views merge)


@dataclass(frozen=True)
class CameraConfig:
    name: str
    frame: str
    topic: str
    # this camera's noise: the config's `noise:` with the keys given under the camera's own `noise:`
    # replaced (a wrist ZED mini and a chest ZED 2 differ); None: the config's `noise:` as it is
    noise: NoiseConfig | None = None


@dataclass(frozen=True)
class AssociationConfig:
    labels: Literal["strict", "ignore"] = "strict"
    gate: float = 0.10  # m
    min_detections: int = 3  # a per-camera track needs this many frames (drops flickering false positives)
    min_score: float = 0.0  # detections with a lower detector score are dropped (messages without scores: 1.0)


@dataclass(frozen=True)
class ClassConfig:
    radius: float | None = None  # m; the surface offset for this class (or the prior mean when estimated)
    sigma: float = 0.01  # m; prior sigma of the radius when surface_offset is 'estimate'


@dataclass(frozen=True)
class ObjectsConfig:
    surface_offset: float | Literal["estimate"] = 0.0
    classes: dict[str, ClassConfig] = field(default_factory=dict)


@dataclass(frozen=True)
class ParameterConfig:
    joints: tuple[str, ...]
    offset: Literal["origin", "angle"]
    free: tuple[str, ...] = AXES


@dataclass(frozen=True)
class PriorsConfig:
    translation: float = 0.05  # m, prior sigma of free translation axes
    rotation: float = 0.3927  # rad, prior sigma of free rotation axes and angle offsets
    bound_translation: float | None = None  # m; None: same as `translation`
    bound_rotation: float | None = None  # rad; None: same as `rotation`

    @property
    def bounds(self) -> tuple[float, float]:
        return (self.bound_translation or self.translation, self.bound_rotation or self.rotation)


@dataclass(frozen=True)
class NoiseConfig:
    model: Literal["isotropic", "stereo"] = "stereo"
    sigma: float = 0.005  # m, isotropic per-frame sigma
    sigma_lateral: float = 0.003  # m, stereo: across the viewing ray
    range_a: float = 0.002  # m, stereo: sigma_range(r) = a + b r^2
    range_b: float = 0.004  # 1/m
    view_sigma: float = 0.002  # m, per-view systematic part that does not average down over frames


@dataclass(frozen=True)
class SolverConfig:
    method: Literal["levenberg_marquardt", "dogleg", "gauss_newton"] = "levenberg_marquardt"
    robust: Literal["none", "huber", "cauchy"] = "huber"
    # whitened units: the norm of a 3-D inlier residual follows a chi(3) law, which stays below
    # sqrt(chi2_3(0.95)) = 2.80 95% of the time; a 1-D threshold such as 2.0 would down-weight a
    # quarter of the good views (and IRLS then converges slowly: 18 LM iterations on the demo, not 11)
    robust_k: float = 2.8
    max_iterations: int = 100
    relative_tolerance: float = 1e-10
    step_tolerance: float = 1e-9  # m or rad: converged when no variable moves more than this in an iteration


@dataclass(frozen=True)
class OutputConfig:
    dir: Path


@dataclass(frozen=True)
class Config:
    robot: RobotConfig
    bags: tuple[BagConfig, ...]
    cameras: tuple[CameraConfig, ...]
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

    def bag_paths(self) -> list[tuple[Path, BagConfig]]:
        """Every bag the config names, globs expanded (sorted, so runs are deterministic)."""
        out: list[tuple[Path, BagConfig]] = []
        named: dict[Path, int] = {}
        for i, b in enumerate(self.bags):
            pattern = str(self.base_dir / b.path)
            hits = sorted(glob.glob(pattern)) if any(c in b.path for c in "*?[") else [pattern]
            hits = [h for h in hits if Path(h).exists()]
            if not hits:
                raise ConfigError(f"{self.source}: bags[{i}].path: no bag at {pattern}: "
                                  "fix the path (relative to the config file)")
            for h in hits:
                first = named.setdefault(Path(h).resolve(), i)
                if first != i:
                    raise ConfigError(f"{self.source}: bags[{i}].path: {h} is already named by bags[{first}]: "
                                      "list each bag once (its data would count twice)")
            out += [(Path(h), b) for h in hits]
        return out


# -- generic loader ----------------------------------------------------------------------------

def _fail(where: str, msg: str) -> typing.NoReturn:
    raise ConfigError(f"{where}: {msg}")


def _suggest(key: str, known: list[str]) -> str:
    close = difflib.get_close_matches(key, known, n=1)
    return f" (did you mean {close[0]!r}?)" if close else f" (known keys: {', '.join(known)})"


def _convert(value: Any, tp: Any, where: str) -> Any:
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        alternatives = [a for a in args if a is not type(None)]
        if len(alternatives) == 1:  # X | None: X's own error, with its full key path
            return _convert(value, alternatives[0], where)
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(value, a, where)
            except ConfigError as err:
                errors.append(str(err).split(": ", 1)[-1])
        _fail(where, " or ".join(errors))
    if origin is Literal:
        choices = get_args(tp)
        if value not in choices:
            _fail(where, f"{value!r} is not one of {', '.join(map(str, choices))}")
        return value
    if origin is tuple:
        (item,) = get_args(tp)[:1]
        if isinstance(value, str) or not isinstance(value, list):
            _fail(where, f"expected a list, got {type(value).__name__}")
        return tuple(_convert(v, item, f"{where}[{i}]") for i, v in enumerate(value))
    if origin is dict:
        _, item = get_args(tp)
        if not isinstance(value, dict):
            _fail(where, f"expected a mapping, got {type(value).__name__}")
        return {str(k): _convert(v, item, f"{where}.{k}") for k, v in value.items()}
    if is_dataclass(tp):
        return _dataclass(value, tp, where)
    if tp is bool:
        if not isinstance(value, bool):
            _fail(where, f"expected true or false, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            _fail(where, f"expected a number, got {value!r}")
        if not math.isfinite(value):
            _fail(where, f"expected a finite number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            _fail(where, f"expected an integer, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            _fail(where, f"expected a string, got {value!r}")
        return value
    if tp is Path:
        if not isinstance(value, str):
            _fail(where, f"expected a path, got {value!r}")
        return Path(value)
    raise TypeError(f"unsupported config type {tp}")  # a schema bug, not user input


def _dataclass(value: Any, cls: Any, where: str, skip: tuple[str, ...] = (),
               extra: dict[str, Any] | None = None) -> Any:
    """Build ``cls`` from a mapping; ``skip`` fields are not read from it (``extra`` supplies them)."""
    if not isinstance(value, dict):
        _fail(where or "config", f"expected a mapping, got {type(value).__name__}")
    hints = typing.get_type_hints(cls)
    known = [f.name for f in fields(cls) if f.name not in skip]
    for key in value:
        if key not in known:
            _fail(f"{where}.{key}" if where else str(key), "unknown key" + _suggest(str(key), known))
    kwargs = {}
    for f in fields(cls):
        if f.name in skip:
            continue
        path = f"{where}.{f.name}" if where else f.name
        if f.name in value:
            kwargs[f.name] = _convert(value[f.name], hints[f.name], path)
        elif f.default is MISSING and f.default_factory is MISSING:
            _fail(path, "required key is missing")
    return cls(**kwargs, **(extra or {}))


def _parameters(raw: Any, where: str) -> tuple[ParameterConfig, ...]:
    if not isinstance(raw, list) or not raw:
        _fail(where, "expected a non-empty list of {joint: NAME, offset: origin|angle, free: [...]}")
    out = []
    for i, entry in enumerate(raw):
        here = f"{where}[{i}]"
        if not isinstance(entry, dict):
            _fail(here, "expected a mapping")
        entry = dict(entry)
        if ("joint" in entry) == ("joints" in entry):
            _fail(here, "give exactly one of 'joint: NAME' or 'joints: [NAMES]'")
        names = [entry.pop("joint")] if "joint" in entry else entry.pop("joints")
        if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
            _fail(f"{here}.joints", "expected a list of joint names")
        if "offset" not in entry:
            _fail(f"{here}.offset", "required key is missing (origin or angle)")
        p = _dataclass(entry, ParameterConfig, here, skip=("joints",), extra={"joints": tuple(names)})
        for k, axis in enumerate(p.free):
            if axis not in AXES:
                _fail(f"{here}.free[{k}]", f"unknown axis {axis!r}" + _suggest(axis, list(AXES)))
        if p.offset == "angle" and "free" in entry:
            _fail(f"{here}.free", "an angle offset has one value; 'free' applies to origin offsets only")
        if len(set(p.free)) != len(p.free) or not p.free:
            _fail(f"{here}.free", "list each axis once, at least one")
        free = tuple(a for a in AXES if a in p.free)
        out.append(ParameterConfig(tuple(names), p.offset, free))
    return tuple(out)


def _resolve(p: Path) -> Path:
    """Absolute, normalised path (so messages and outputs name files unambiguously)."""
    return Path(p).resolve()


def parse(data: Any, source: Path | None = None) -> Config:
    """Build a Config from already-parsed YAML (paths resolved against ``source``'s folder)."""
    name = str(source) if source else "config"
    base = source.parent if source else Path(".")
    try:
        if not isinstance(data, dict):
            _fail("config", "the file must hold a mapping of sections (robot, bags, cameras, ...)")
        data = dict(data)
        params = _parameters(data.pop("parameters", None), "parameters")
        out = data.pop("output", None) or {}
        if not isinstance(out, dict) or set(out) - {"dir"}:
            _fail("output", "expected {dir: PATH}")
        if "dir" in out and not isinstance(out["dir"], str):
            _fail("output.dir", f"expected a path, got {out['dir']!r}")
        out_dir = base / out.get("dir", f"out/{source.stem if source else 'result'}")
        data["parameters"] = []
        data["output"] = {"dir": "."}
        overrides: dict[int, Any] = {}  # per-camera noise keys, applied on top of `noise:` below
        if isinstance(data.get("cameras"), list):
            data["cameras"] = [dict(c) if isinstance(c, dict) else c for c in data["cameras"]]
            for i, c in enumerate(data["cameras"]):
                if isinstance(c, dict) and "noise" in c:
                    overrides[i] = c.pop("noise")
        cfg = _dataclass(data, Config, "", skip=("source", "base_dir"))
        cameras = list(cfg.cameras)
        for i, raw in overrides.items():
            if not isinstance(raw, dict):
                _fail(f"cameras[{i}].noise", "expected a mapping of noise keys (they replace those of noise: "
                                             "for this camera)")
            cameras[i] = replace(cameras[i], noise=_dataclass({**asdict(cfg.noise), **raw}, NoiseConfig,
                                                               f"cameras[{i}].noise"))
        cfg = replace(cfg, cameras=tuple(cameras))
    except ConfigError as err:
        raise ConfigError(f"{name}: {err}") from None
    if not cfg.bags:
        raise ConfigError(f"{name}: bags: the list is empty: name at least one bag")
    if not cfg.cameras:
        raise ConfigError(f"{name}: cameras: the list is empty: name at least two cameras")
    positive = {"association.gate": cfg.association.gate, "priors.translation": cfg.priors.translation,
                "priors.rotation": cfg.priors.rotation, "kinematics.sync_tolerance": cfg.kinematics.sync_tolerance,
                "solver.robust_k": cfg.solver.robust_k, "solver.max_iterations": cfg.solver.max_iterations,
                "noise.sigma": cfg.noise.sigma, "noise.sigma_lateral": cfg.noise.sigma_lateral,
                "noise.range_a": cfg.noise.range_a, "association.min_detections": cfg.association.min_detections}
    optional = {"priors.bound_translation": cfg.priors.bound_translation,
                "priors.bound_rotation": cfg.priors.bound_rotation,
                **{f"bags[{i}].scene_gap": b.scene_gap for i, b in enumerate(cfg.bags)},
                **{f"objects.classes.{k}.sigma": c.sigma for k, c in cfg.objects.classes.items()}}
    positive.update({k: v for k, v in optional.items() if v is not None})
    for i, cam in enumerate(cfg.cameras):
        if cam.noise is not None:
            positive.update({f"cameras[{i}].noise.{k}": getattr(cam.noise, k)
                             for k in ("sigma", "sigma_lateral", "range_a")})
    for key, v in positive.items():
        if v <= 0:
            raise ConfigError(f"{name}: {key}: must be > 0, got {v}")
    nonnegative = {"noise.range_b": cfg.noise.range_b, "noise.view_sigma": cfg.noise.view_sigma,
                   "kinematics.static_tolerance": cfg.kinematics.static_tolerance,
                   "solver.relative_tolerance": cfg.solver.relative_tolerance,
                   "solver.step_tolerance": cfg.solver.step_tolerance,
                   **{f"objects.classes.{k}.radius": c.radius for k, c in cfg.objects.classes.items()
                      if c.radius is not None}}
    for i, cam in enumerate(cfg.cameras):
        if cam.noise is not None:
            nonnegative.update({f"cameras[{i}].noise.{k}": getattr(cam.noise, k) for k in ("range_b", "view_sigma")})
    if isinstance(cfg.objects.surface_offset, float):
        nonnegative["objects.surface_offset"] = cfg.objects.surface_offset
    for key, v in nonnegative.items():
        if v < 0:
            raise ConfigError(f"{name}: {key}: must be >= 0, got {v}")
    names = [c.name for c in cfg.cameras]
    if len(set(names)) != len(names):
        raise ConfigError(f"{name}: cameras: camera names must be unique, got {names}")
    seen: dict[tuple[str, str], int] = {}
    for i, p in enumerate(params):
        for j in p.joints:
            if seen.get((j, p.offset)) == i:
                raise ConfigError(f"{name}: parameters[{i}].joints: joint {j!r} is listed twice: list each joint once")
            if (j, p.offset) in seen:
                raise ConfigError(f"{name}: parameters[{i}]: joint {j!r} already has an {p.offset} offset "
                                  f"in parameters[{seen[(j, p.offset)]}]")
            seen[(j, p.offset)] = i
    return Config(
        robot=RobotConfig(_resolve(base / cfg.robot.urdf), cfg.robot.base_frame),
        bags=cfg.bags, cameras=cfg.cameras, parameters=params,
        output=OutputConfig(out_dir.resolve() if source else out_dir),
        kinematics=cfg.kinematics, association=cfg.association, objects=cfg.objects,
        priors=cfg.priors, noise=cfg.noise, solver=cfg.solver,
        source=source, base_dir=base,
    )


def read_yaml(path: Path, error: type[Exception] = ConfigError, what: str = "config file") -> Any:
    """Parse a YAML input file, raising ``error`` (the caller's layer) with the path in the message."""
    path = Path(path)
    if not path.exists():
        raise error(f"{what} {path} does not exist")
    if not path.is_file():
        raise error(f"{what} {path} is not a file (a folder or a device): give the path of a YAML file")
    try:
        return yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise error(f"{path}: not valid YAML: {err}".replace("\n", " ")) from err
    except OSError as err:
        raise error(f"{what} {path} cannot be read ({err.strerror}): check its permissions") from err


def load(path: Path) -> Config:
    return parse(read_yaml(path), Path(path))
