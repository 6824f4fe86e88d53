"""The scenario file: its schema (frozen dataclasses), :func:`parse_scenario` and :func:`load_scenario`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from fg_calib.config import (
    AXES,
    ConfigError,
    ParameterConfig,
    _convert,
    _dataclass,
    _fail,
    _parameters,
    _suggest,
    read_yaml,
)
from fg_calib.errors import SimError

# -- scenario schema ---------------------------------------------------------------------------

Pose = str | dict[str, float]  # a name from `poses:` or {joint: angle}; omitted joints are 0


@dataclass(frozen=True)
class RobotSpec:
    urdf: Path
    base_frame: str | None = None


@dataclass(frozen=True)
class MountSpec:
    """A camera the URDF lacks, added on a fixed joint: ``parent_T_frame = Pose3(xyz, rpy)`` (m, rad)."""

    parent: str  # a link of the URDF (the stand's base frame, or the wrist/flange link)
    xyz: tuple[float, ...] = (0.0, 0.0, 0.0)
    rpy: tuple[float, ...] = (0.0, 0.0, 0.0)
    joint: str | None = None  # the new fixed joint's name; default <frame>_joint


@dataclass(frozen=True)
class CameraSpec:
    name: str
    frame: str  # a URDF link (or, with ``mount``, the link to add); detections are expressed in it
    topic: str
    fov: tuple[float, ...] = (1.5, 1.0)  # rad, [horizontal, vertical] full angles
    range: tuple[float, ...] = (0.1, 2.0)  # m, [min, max] distance to the object centre
    rate: float = 15.0  # Hz
    forward: Literal["x", "z"] = "x"  # optical axis: x (ROS body, ZED camera_link) or z (optical frame)
    mount: MountSpec | None = None  # add the camera to the URDF (nominal.urdf then holds it)
    noise: CameraNoiseSpec | None = None  # this camera's own stereo / view noise (else noise:'s)

    @property
    def mount_joint(self) -> str | None:
        return None if self.mount is None else self.mount.joint or f"{self.frame}_joint"


@dataclass(frozen=True)
class OriginValue:
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0


@dataclass(frozen=True)
class RandomOrigin:
    translation: float = 0.0  # m: each translation axis uniform in ±translation
    rotation: float = 0.0  # rad: each rotation axis uniform in ±rotation
    axes: tuple[str, ...] = AXES  # which axes get a random value (the others stay 0)


@dataclass(frozen=True)
class TruthEntry:
    """True error of one or more joints; ``value`` is fixed, ``random`` a scale drawn from the seed."""

    joints: tuple[str, ...]
    offset: Literal["origin", "angle"]
    value: OriginValue | tuple[float, ...] | None = None  # angle: one value per joint
    random: RandomOrigin | float | None = None  # angle: uniform in ±random


@dataclass(frozen=True)
class GroupSpec:
    centre: Pose
    spread: float | dict[str, float] = 0.15  # rad (m for prismatic): uniform in ±spread per joint


@dataclass(frozen=True)
class SampleSpec:
    count: int
    groups: dict[str, GroupSpec]  # scenes are assigned to groups round-robin, in this order
    poses: int | tuple[int, ...] = 1  # poses per scene: n or [min, max]


@dataclass(frozen=True)
class SceneSpec:
    poses: tuple[Pose, ...]
    group: str | None = None


@dataclass(frozen=True)
class ScenesSpec:
    explicit: tuple[SceneSpec, ...] | None = None
    sample: SampleSpec | None = None
    duration: float = 2.0  # s the arm holds each pose
    move_time: float = 1.0  # s to move between poses
    settle: float = 0.2  # s around each move in which cameras on the moving chain report nothing
    min_visible: int = 1  # objects every camera must see in every pose
    max_tries: int = 2000  # arm configurations (sample) or object layouts (explicit) per pose
    clearance: float = 0.05  # m: every moving link frame stays this far above the table


@dataclass(frozen=True)
class ObjectClassSpec:
    radius: float
    count: int | tuple[int, ...] = 1  # per scene: n or [min, max]


@dataclass(frozen=True)
class RegionSpec:
    x: tuple[float, ...]  # [min, max] m in the base frame
    y: tuple[float, ...]
    table_height: float = 0.0  # m; objects sit on the table: centre z = table_height + radius


@dataclass(frozen=True)
class ObjectsSpec:
    classes: dict[str, ObjectClassSpec]
    region: RegionSpec
    min_separation: float = 0.12  # m between object centres


@dataclass(frozen=True)
class StereoSpec:
    sigma_lateral: float = 0.0  # m, per frame, across the viewing ray
    range_a: float = 0.0  # m, sigma_range(r) = a + b r^2 along the ray
    range_b: float = 0.0  # 1/m


@dataclass(frozen=True)
class CameraNoiseSpec:
    """A camera's own noise: each block given replaces that of the scenario's ``noise:``."""

    stereo: StereoSpec | None = None
    view_sigma: float | None = None


@dataclass(frozen=True)
class NoiseSpec:
    stereo: StereoSpec = StereoSpec()
    # m, a constant bias per (camera, object, view) that does not average down over frames; a view is
    # one arm pose for a camera on a moving chain, the whole scene for a still camera (chest)
    view_sigma: float = 0.0
    joint_sigma: float = 0.0  # rad (m), white encoder noise on the reported joint states

    @property
    def free(self) -> bool:
        s = self.stereo
        return not any((s.sigma_lateral, s.range_a, s.range_b, self.view_sigma, self.joint_sigma))


@dataclass(frozen=True)
class DetectorSpec:
    surface: bool = True  # report the surface point facing the camera (else the centre)
    drop: float = 0.0  # probability that a visible object is missed in a frame
    label_flip: float = 0.0  # probability that a detection carries another class's label
    false_positive: float = 0.0  # probability per frame per camera of one spurious detection
    distractors: tuple[str, ...] = ()  # extra labels for flips and false positives


@dataclass(frozen=True)
class OutputSpec:
    dir: Path = Path("sim")  # used when simulate() gets no `out`
    storage: Literal["ros1", "sqlite3", "mcap"] = "ros1"
    detection_msg: Literal["thesis", "vision_msgs"] = "thesis"
    thesis_package: str = "yolo_msgs"
    header: bool = True  # thesis message with a std_msgs/Header
    bags: Literal["per_scene", "single"] = "per_scene"
    scene_gap: float = 1.0  # s, written into config.yaml; `single` bags leave longer gaps


@dataclass(frozen=True)
class Scenario:
    robot: RobotSpec
    cameras: tuple[CameraSpec, ...]
    calibrate: tuple[ParameterConfig, ...]
    scenes: ScenesSpec
    objects: ObjectsSpec
    truth: tuple[TruthEntry, ...] = ()
    poses: dict[str, dict[str, float]] = field(default_factory=dict)
    noise: NoiseSpec = NoiseSpec()
    detector: DetectorSpec = DetectorSpec()
    joint_rate: float = 20.0  # Hz of /joint_states and /tf
    joint_topic: str = "/joint_states"
    seed: int = 0
    start_time: float = 1_700_000_000.0  # s, stamp of the first message
    output: OutputSpec = OutputSpec()
    source: Path | None = None
    base_dir: Path = Path(".")

    def camera_noise(self, camera: int) -> tuple[StereoSpec, float]:
        """Camera ``camera``'s stereo noise and view sigma: its own ``noise:`` blocks, else the scenario's."""
        own = self.cameras[camera].noise
        stereo = own.stereo if own is not None and own.stereo is not None else self.noise.stereo
        view = own.view_sigma if own is not None and own.view_sigma is not None else self.noise.view_sigma
        return stereo, view


# -- loading -----------------------------------------------------------------------------------

def _truth(raw: Any, where: str) -> tuple[TruthEntry, ...]:
    if raw is None:
        return ()
    if not isinstance(raw, list):
        _fail(where, "expected a list of {joint: NAME, offset: origin|angle, value: ...|random: ...}")
    out = []
    for i, entry in enumerate(raw):
        here = f"{where}[{i}]"
        if not isinstance(entry, dict):
            _fail(here, "expected a mapping")
        if ("joint" in entry) == ("joints" in entry):
            _fail(here, "give exactly one of 'joint: NAME' or 'joints: [NAMES]'")
        known = ["joint" if "joint" in entry else "joints", "offset", "value", "random"]
        for key in entry:
            if key not in known:
                _fail(f"{here}.{key}", "unknown key" + _suggest(str(key), known))
        names = [entry["joint"]] if "joint" in entry else entry["joints"]
        if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
            _fail(f"{here}.{known[0]}",
                  "expected a joint name" if "joint" in entry else "expected a list of joint names")
        if "offset" not in entry:
            _fail(f"{here}.offset", "required key is missing (origin or angle)")
        offset = _convert(entry["offset"], Literal["origin", "angle"], f"{here}.offset")
        if ("value" in entry) == ("random" in entry):
            _fail(here, "give exactly one of 'value' (the true error) or 'random' (a scale drawn from the seed)")
        value: Any = None
        rand: Any = None
        if offset == "origin":
            if "value" in entry:
                value = _dataclass(entry["value"], OriginValue, f"{here}.value")
            else:
                rand = _dataclass(entry["random"], RandomOrigin, f"{here}.random")
                for k, axis in enumerate(rand.axes):
                    if axis not in AXES:
                        _fail(f"{here}.random.axes[{k}]", f"unknown axis {axis!r}" + _suggest(axis, list(AXES)))
        elif "value" in entry:
            v = entry["value"]
            value = (tuple(_convert(v, tuple[float, ...], f"{here}.value")) if isinstance(v, list)
                     else (_convert(v, float, f"{here}.value"),) * len(names))
            if len(value) != len(names):
                _fail(f"{here}.value", f"give one angle per joint ({len(names)}), got {len(value)}")
        else:
            rand = _convert(entry["random"], float, f"{here}.random")
        out.append(TruthEntry(tuple(names), offset, value, rand))
    return tuple(out)


def _pair(value: tuple, where: str, positive: bool = False, integer: bool = False) -> None:
    if len(value) != 2 or value[0] > value[1] or (positive and value[0] < 0):
        what = "integers" if integer else "numbers"
        _fail(where, f"expected [min, max] with min <= max{' and min >= 0' if positive else ''} ({what}), "
                     f"got {list(value)}")


def _check_ranges(sc: Scenario) -> None:
    for i, cam in enumerate(sc.cameras):
        if len(cam.fov) != 2 or not all(0.0 < a < math.pi for a in cam.fov):
            _fail(f"cameras[{i}].fov",
                  f"expected [horizontal, vertical] full angles in (0, pi) rad, got {list(cam.fov)}")
        _pair(cam.range, f"cameras[{i}].range", positive=True)
        if cam.range[0] <= 0:
            _fail(f"cameras[{i}].range", "the minimum range must be > 0")
        if cam.rate <= 0:
            _fail(f"cameras[{i}].rate", "expected a positive rate in Hz")
        if cam.mount is not None:
            for key in ("xyz", "rpy"):
                v = getattr(cam.mount, key)
                if len(v) != 3 or not all(math.isfinite(x) for x in v):
                    _fail(f"cameras[{i}].mount.{key}", f"expected 3 finite numbers (m or rad), got {list(v)}")
    names = [c.name for c in sc.cameras]
    if len(sc.cameras) < 2:
        _fail("cameras", "name at least two cameras (the calibration signal is their disagreement)")
    if len(set(names)) != len(names):
        _fail("cameras", f"camera names must be unique, got {names}")
    if len({c.topic for c in sc.cameras}) != len(names):
        _fail("cameras", "each camera needs its own topic")
    for i, cam in enumerate(sc.cameras):
        if cam.topic in (sc.joint_topic, "/tf", "/tf_static"):
            _fail(f"cameras[{i}].topic", f"{cam.topic} is the joint state or TF topic of the bags: give the "
                                         "camera's detections their own topic")
    s = sc.scenes
    if (s.explicit is None) == (s.sample is None):
        _fail("scenes", "give exactly one of 'explicit: [scenes]' (or a plain list of scenes) "
                        "or 'sample: {count, groups, poses}'")
    for key in ("duration", "move_time"):
        if getattr(s, key) <= 0:
            _fail(f"scenes.{key}", "expected a positive time in s")
    if s.settle < 0 or 2 * s.settle >= s.duration:
        _fail("scenes.settle", f"expected 0 <= settle < duration/2 = {s.duration / 2:g} s")
    if s.min_visible < 0 or s.max_tries < 1:
        _fail("scenes.min_visible" if s.min_visible < 0 else "scenes.max_tries", "expected a positive integer")
    if s.explicit is not None:
        if not s.explicit:
            _fail("scenes.explicit", "the list is empty: give at least one scene")
        for i, scene in enumerate(s.explicit):
            if not scene.poses:
                _fail(f"scenes.explicit[{i}].poses", "give at least one pose")
    if s.sample is not None:
        if s.sample.count < 1:
            _fail("scenes.sample.count", "expected at least 1 scene")
        if not s.sample.groups:
            _fail("scenes.sample.groups", "give at least one group {NAME: {centre: POSE, spread: rad}}")
        p = s.sample.poses
        if isinstance(p, int):
            if p < 1:
                _fail("scenes.sample.poses", "expected at least 1 pose per scene")
        else:
            _pair(p, "scenes.sample.poses", positive=True, integer=True)
            if p[0] < 1:
                _fail("scenes.sample.poses", "expected at least 1 pose per scene")
    o = sc.objects
    if not o.classes:
        _fail("objects.classes", "give at least one class {NAME: {radius: m, count: n}}")
    for name, cls in o.classes.items():
        if cls.radius < 0:
            _fail(f"objects.classes.{name}.radius", "expected a radius >= 0")
        if isinstance(cls.count, int):
            if cls.count < 0:
                _fail(f"objects.classes.{name}.count", "expected a count >= 0")
        else:
            _pair(cls.count, f"objects.classes.{name}.count", positive=True, integer=True)
    _pair(o.region.x, "objects.region.x")
    _pair(o.region.y, "objects.region.y")
    if o.min_separation < 0:
        _fail("objects.min_separation", "expected a distance >= 0")
    st = sc.noise.stereo
    for key, v in (("stereo.sigma_lateral", st.sigma_lateral), ("stereo.range_a", st.range_a),
                   ("stereo.range_b", st.range_b), ("view_sigma", sc.noise.view_sigma),
                   ("joint_sigma", sc.noise.joint_sigma)):
        if v < 0:
            _fail(f"noise.{key}", "expected a sigma >= 0")
    for i in range(len(sc.cameras)):
        st, vs = sc.camera_noise(i)
        for key, v in (("stereo.sigma_lateral", st.sigma_lateral), ("stereo.range_a", st.range_a),
                       ("stereo.range_b", st.range_b), ("view_sigma", vs)):
            if v < 0:
                _fail(f"cameras[{i}].noise.{key}", "expected a sigma >= 0")
    for key in ("drop", "label_flip", "false_positive"):
        if not 0.0 <= getattr(sc.detector, key) <= 1.0:
            _fail(f"detector.{key}", "expected a probability in [0, 1]")
    if sc.joint_rate <= 0:
        _fail("joint_rate", "expected a positive rate in Hz")
    if sc.start_time < 0:
        _fail("start_time", "expected a time >= 0 s")
    if sc.seed < 0:
        _fail("seed", f"expected an integer >= 0, got {sc.seed}")
    if sc.output.scene_gap <= 0:
        _fail("output.scene_gap", "expected a positive time in s")
    for i, entry in enumerate(sc.truth):
        if entry.offset == "angle" and isinstance(entry.random, float) and entry.random < 0:
            _fail(f"truth[{i}].random", "expected a scale >= 0")


def parse_scenario(data: Any, source: Path | None = None) -> Scenario:
    """Build a Scenario from already-parsed YAML (paths resolved against ``source``'s folder)."""
    name = str(source) if source else "scenario"
    base = source.parent if source else Path(".")
    try:
        if not isinstance(data, dict):
            _fail("scenario", "the file must hold a mapping of sections (robot, cameras, truth, scenes, ...)")
        data = dict(data)
        truth = _truth(data.pop("truth", None), "truth")
        if "calibrate" not in data:
            _fail("calibrate", "required key is missing: list the parameters to calibrate, "
                               "e.g. [{joint: NAME, offset: origin, free: [x, y, z]}]")
        calibrate = _parameters(data.pop("calibrate"), "calibrate")
        if isinstance(data.get("scenes"), list):
            data["scenes"] = {"explicit": data["scenes"]}
        if data.get("noise") in ("none", None) and "noise" in data:
            data["noise"] = {}
        data["truth"] = []
        data["calibrate"] = []
        sc = _dataclass(data, Scenario, "", skip=("source", "base_dir"))
        sc = Scenario(**{**{f: getattr(sc, f) for f in sc.__dataclass_fields__},
                         "truth": truth, "calibrate": calibrate, "source": source, "base_dir": base,
                         "robot": RobotSpec(base / sc.robot.urdf, sc.robot.base_frame),
                         "output": OutputSpec(**{**sc.output.__dict__, "dir": base / sc.output.dir})})
        _check_ranges(sc)
    except ConfigError as err:
        raise SimError(f"{name}: {err}") from None
    return sc


def load_scenario(path: Path) -> Scenario:
    """Read and check a scenario file (schema only; URDF names are checked by :func:`simulate`)."""
    return parse_scenario(read_yaml(path, SimError, "scenario file"), Path(path))
