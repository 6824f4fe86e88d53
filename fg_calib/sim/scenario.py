"""The scenario file: its schema (frozen dataclasses), :func:`parse_scenario` and :func:`load_scenario`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from fg_calib.config import (
    AXES,
    ParameterConfig,
    RobotConfig,
    TargetPointConfig,
    joint_names,
    parse_parameters,
    read_yaml,
)
from fg_calib.errors import SchemaError, SimError
from fg_calib.schema import build, check, convert, fail, suggest

# -- scenario schema ---------------------------------------------------------------------------
# (range checks as field metadata, see fg_calib.schema; the checks across fields are in _check)

_SIGMA = check(">= 0", message="expected a sigma >= 0")
_PROBABILITY = check(">= 0", "<= 1", message="expected a probability in [0, 1]")
_SHARE = check(">= 0", "<= 1", message="expected a share in [0, 1]")
_POSITIVE_TIME = "expected a positive time in s"
_AT_LEAST_ONE_POSE = "expected at least 1 pose per scene"

# What one scenario may ask for (docs/config.md "Limits"): far beyond any calibration dataset (the
# demo is 11 scenes, 15 Hz, ~8,000 detections, 1.9 MB), and small enough that a typo (a rate of 1e6,
# 100000 scenes) is refused at once instead of running for hours and filling the disk.
MAX_SCENES = 2_000
MAX_POSES_PER_SCENE = 100
MAX_OBJECTS_PER_SCENE = 1_000
MAX_RATE = 1_000.0  # Hz, a camera's or the joint states'
MAX_TRIES = 100_000
MAX_DETECTIONS = 10_000_000  # ~1 GB of bags and ~20 min of rendering
MAX_MESSAGES = 10_000_000  # joint states, /tf and camera frames
_RATE = check("> 0", f"<= {MAX_RATE:g}", message=f"expected a rate in Hz > 0 and <= {MAX_RATE:g}, got {{value}}")

Pose = str | dict[str, float]  # a name from `poses:` or {joint: angle}; omitted joints are 0


# a scenario names its robot exactly as a config does (its URDF path relative to the file, the base frame)
RobotSpec = RobotConfig


@dataclass(frozen=True)
class MountSpec:
    """A camera the URDF lacks, added on a fixed joint: ``parent_T_frame = Pose3(xyz, rpy)`` (m, rad)."""

    parent: str  # a link of the URDF (the stand's base frame, or the wrist/flange link)
    xyz: tuple[float, ...] = (0.0, 0.0, 0.0)
    rpy: tuple[float, ...] = (0.0, 0.0, 0.0)
    joint: str | None = None  # the new fixed joint's name; default <frame>_joint


@dataclass(frozen=True)
class MonocularSpec:
    """A 2-D camera: it publishes sensor_msgs/CameraInfo (once per scene) and vision_msgs/Detection2DArray
    (each visible object's projected centre, with pixel noise) instead of 3-D points. Its frame's axes follow
    the camera's ``forward``: z an optical frame, x a REP 103 body frame (the config says which)."""

    width: int = field(default=640, metadata=check("> 0"))  # px
    height: int = field(default=480, metadata=check("> 0"))  # px
    fx: float | None = field(default=None, metadata=check("> 0"))  # px; default: the fov fills the width
    fy: float | None = field(default=None, metadata=check("> 0"))  # px; default fx
    cx: float | None = None  # px; default (width − 1)/2
    cy: float | None = None  # px; default (height − 1)/2
    distortion_model: Literal["plumb_bob", "rational_polynomial"] = "plumb_bob"
    distortion: tuple[float, ...] = ()  # CameraInfo's D order; empty: none
    pixel_sigma: float = field(default=0.0, metadata=_SIGMA)  # px, per frame, on u and v
    pixel_view_sigma: float = field(default=0.0, metadata=_SIGMA)  # px, a bias per (object, view)
    camera_info: str | None = None  # topic; default <topic>/camera_info


@dataclass(frozen=True)
class CameraSpec:
    name: str
    frame: str  # a URDF link (or, with ``mount``, the link to add); detections are expressed in it
    topic: str
    fov: tuple[float, ...] = (1.5, 1.0)  # rad, [horizontal, vertical] full angles
    range: tuple[float, ...] = (0.1, 2.0)  # m, [min, max] distance to the object centre
    rate: float = field(default=15.0, metadata=_RATE)
    forward: Literal["x", "z"] = "x"  # optical axis: x (ROS body, ZED camera_link) or z (optical frame)
    mount: MountSpec | None = None  # add the camera to the URDF (nominal.urdf then holds it)
    noise: CameraNoiseSpec | None = None  # this camera's own stereo / view noise (else noise:'s)
    monocular: MonocularSpec | None = None  # a 2-D camera (pixels) instead of a 3-D (stereo) one

    @property
    def mount_joint(self) -> str | None:
        return None if self.mount is None else self.mount.joint or f"{self.frame}_joint"

    @property
    def camera_info_topic(self) -> str | None:
        """A monocular camera's CameraInfo topic; None for a 3-D camera."""
        if self.monocular is None:
            return None
        return self.monocular.camera_info or f"{self.topic.rstrip('/')}/camera_info"

    @property
    def pinhole(self) -> tuple[float, float, float, float]:
        """A monocular camera's (fx, fy, cx, cy), px, its defaults filled in."""
        m = self.monocular
        assert m is not None
        fx = m.fx if m.fx is not None else (m.width / 2.0) / math.tan(self.fov[0] / 2.0)
        return (fx, m.fy if m.fy is not None else fx, m.cx if m.cx is not None else (m.width - 1) / 2.0,
                m.cy if m.cy is not None else (m.height - 1) / 2.0)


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
    count: int = field(metadata=check(">= 1", f"<= {MAX_SCENES}",
                                      message=f"expected 1 to {MAX_SCENES:,} scenes, got {{value}}"))
    # scenes are assigned to groups round-robin, in this order
    groups: dict[str, GroupSpec] = field(metadata=check(
        "non-empty", message="give at least one group {{NAME: {{centre: POSE, spread: rad}}}}"))
    # poses per scene: n or [min, max]
    poses: int | tuple[int, ...] = field(default=1, metadata=check(
        ">= 1", f"<= {MAX_POSES_PER_SCENE}",
        message=f"expected 1 to {MAX_POSES_PER_SCENE} poses per scene, got {{value}}"))


@dataclass(frozen=True)
class SceneSpec:
    poses: tuple[Pose, ...] = field(metadata=check("non-empty", message="give at least one pose"))
    group: str | None = None


@dataclass(frozen=True)
class ScenesSpec:
    explicit: tuple[SceneSpec, ...] | None = field(
        default=None, metadata=check("non-empty", message="the list is empty: give at least one scene"))
    sample: SampleSpec | None = None
    duration: float = field(default=2.0, metadata=check("> 0", message=_POSITIVE_TIME))  # s the arm holds each pose
    move_time: float = field(default=1.0, metadata=check("> 0", message=_POSITIVE_TIME))  # s to move between poses
    settle: float = 0.2  # s around each move in which cameras on the moving chain report nothing
    # objects every camera must see in every pose
    min_visible: int = field(default=1, metadata=check(">= 0", message="expected a positive integer"))
    # arm configurations (sample) or object layouts (explicit) per pose
    max_tries: int = field(default=2000, metadata=check(
        ">= 1", f"<= {MAX_TRIES}", message=f"expected an integer from 1 to {MAX_TRIES:,}, got {{value}}"))
    clearance: float = 0.05  # m: every moving link frame stays this far above the table


@dataclass(frozen=True)
class ObjectClassSpec:
    radius: float = field(metadata=check(">= 0", message="expected a radius >= 0"))
    # per scene: n or [min, max]
    count: int | tuple[int, ...] = field(default=1, metadata=check(">= 0", message="expected a count >= 0"))


@dataclass(frozen=True)
class RegionSpec:
    x: tuple[float, ...]  # [min, max] m in the base frame
    y: tuple[float, ...]
    table_height: float = 0.0  # m; objects sit on the table: centre z = table_height + radius


@dataclass(frozen=True)
class ObjectsSpec:
    classes: dict[str, ObjectClassSpec] = field(metadata=check(
        "non-empty", message="give at least one class {{NAME: {{radius: m, count: n}}}}"))
    region: RegionSpec
    # m between object centres
    min_separation: float = field(default=0.12, metadata=check(">= 0", message="expected a distance >= 0"))


@dataclass(frozen=True)
class StereoSpec:
    sigma_lateral: float = field(default=0.0, metadata=_SIGMA)  # m, per frame, across the viewing ray
    range_a: float = field(default=0.0, metadata=_SIGMA)  # m, sigma_range(r) = a + b r^2 along, r to the detected point
    range_b: float = field(default=0.0, metadata=_SIGMA)  # 1/m


@dataclass(frozen=True)
class CameraNoiseSpec:
    """A camera's own noise: each block given replaces that of the scenario's ``noise:``."""

    stereo: StereoSpec | None = None
    view_sigma: float | None = field(default=None, metadata=_SIGMA)
    static_share: float | None = field(default=None, metadata=_SHARE)


@dataclass(frozen=True)
class NoiseSpec:
    stereo: StereoSpec = StereoSpec()
    # m, a constant bias per (camera, object, view) that does not average down over frames; a view is
    # one arm pose for a camera on a moving chain, the whole scene for a still camera (chest)
    view_sigma: float = field(default=0.0, metadata=_SIGMA)
    # share of the per-frame stereo variance drawn once per view (fixed over its frames), in the stereo
    # shape (sigma_lateral across the ray, sigma_range(r) along it); the rest is drawn per frame
    static_share: float = field(default=0.0, metadata=_SHARE)
    # rad (m), white encoder noise on the reported joint states
    joint_sigma: float = field(default=0.0, metadata=_SIGMA)
    # rad (m), encoder quantisation: reported positions rounded to multiples of it (after joint_sigma)
    joint_step: float = field(default=0.0, metadata=check(">= 0", message="expected a step >= 0 (rad or m)"))

    @property
    def free(self) -> bool:
        s = self.stereo
        return not any((s.sigma_lateral, s.range_a, s.range_b, self.view_sigma, self.joint_sigma, self.joint_step))


_SCENE = check(">= 0", message="expected a scene index >= 0")
_DISTANCE = check(">= 0", message="expected a distance >= 0 (m)")


@dataclass(frozen=True)
class PhantomSpec:
    """Something only a detector sees, detected in every frame of one scene (a reflection, a picture):
    one camera sees it (no partner), or two see it at places ``separation`` apart (a wrong match)."""

    scene: int = field(metadata=_SCENE)
    cameras: tuple[str, ...] = field(metadata=check("non-empty", message="name the cameras that see it"))
    label: str | None = None  # default: the first class
    separation: float = field(default=0.04, metadata=_DISTANCE)  # m, base frame, between the cameras' places


@dataclass(frozen=True)
class TwinSpec:
    """A second object of the class of the scene's first object, ``distance`` from it (a real object)."""

    scene: int = field(metadata=_SCENE)
    distance: float = field(default=0.04, metadata=_DISTANCE)  # m, centre to centre, on the table


@dataclass(frozen=True)
class BumpSpec:
    """The scene's object ``object`` pushed ``distance`` along the table halfway through hold ``pose``,
    while the arm is still (truth.yaml keeps its first place)."""

    scene: int = field(metadata=_SCENE)
    distance: float = field(default=0.05, metadata=_DISTANCE)
    object: int = field(default=0, metadata=check(">= 0", message="expected an object index >= 0"))
    pose: int = field(default=0, metadata=check(">= 0", message="expected a pose index >= 0"))


@dataclass(frozen=True)
class CameraBiasSpec:
    """Every detection of one camera in one scene shifted by ``bias`` in the camera frame (a dirty
    lens, a stale extrinsic), in a direction drawn from the seed."""

    scene: int = field(metadata=_SCENE)
    camera: str
    bias: float = field(default=0.02, metadata=_DISTANCE)  # m


@dataclass(frozen=True)
class DetectorSpec:
    surface: bool = True  # report the surface point facing the camera (else the centre)
    # probability that a visible object is missed in a frame
    drop: float = field(default=0.0, metadata=_PROBABILITY)
    # probability that a detection carries another class's label
    label_flip: float = field(default=0.0, metadata=_PROBABILITY)
    # probability per frame per camera of one spurious detection
    false_positive: float = field(default=0.0, metadata=_PROBABILITY)
    distractors: tuple[str, ...] = ()  # extra labels for flips and false positives
    # persistent failures (all off by default; drawn from their own random stream per scene, so the
    # other detections of the scene are those of the clean run of the same seed)
    phantoms: tuple[PhantomSpec, ...] = ()
    twins: tuple[TwinSpec, ...] = ()
    bumps: tuple[BumpSpec, ...] = ()
    camera_bias: tuple[CameraBiasSpec, ...] = ()
    # s: /joint_states and /tf stamped t report the arm at t - joint_lag (a late joint state publisher)
    joint_lag: float = field(default=0.0, metadata=check(">= 0", message="expected a time >= 0 s"))

    @property
    def persistent(self) -> bool:
        return bool(self.phantoms or self.twins or self.bumps or self.camera_bias)


@dataclass(frozen=True)
class OutputSpec:
    dir: Path = Path("sim")  # used when simulate() gets no `out`
    storage: Literal["ros1", "sqlite3", "mcap"] = "ros1"
    detection_msg: Literal["thesis", "vision_msgs"] = "thesis"
    thesis_package: str = "yolo_msgs"
    header: bool = True  # thesis message with a std_msgs/Header
    bags: Literal["per_scene", "single"] = "per_scene"
    # s, written into config.yaml; `single` bags leave longer gaps
    scene_gap: float = field(default=1.0, metadata=check("> 0", message=_POSITIVE_TIME))


# One point of a marker target (a marker corner, an LED): its detection label and its position in the
# target's frame (m); the config's landmark point, which the generated config writes back
MarkerPointSpec = TargetPointConfig


@dataclass(frozen=True)
class MarkerSpec:
    """A marker target (docs/config.md, the scenario's ``markers``): ``attached`` to a URDF ``link`` (it moves
    with the arm; a stand camera watching a gripper marker) or ``fixed`` on the table (a board the wrist
    camera sees). ``xyz``/``rpy`` is its nominal pose (link_T_target, or base_T_target), ``truth`` the
    true one's error (true = nominal · Pose3(truth)); the generated config gets a ``landmarks:`` entry
    estimating ``free`` (a fixed marker with ``known: false`` is placed by the data: every axis free, no
    pose given)."""

    name: str
    kind: Literal["attached", "fixed"]
    link: str | None = None
    xyz: tuple[float, ...] = (0.0, 0.0, 0.0)
    rpy: tuple[float, ...] = (0.0, 0.0, 0.0)
    points: tuple[MarkerPointSpec, ...] = ()  # default: one point at the origin, labelled with the name
    truth: OriginValue | None = None
    cameras: tuple[str, ...] = ()  # cameras that must see every point in every pose (default: all)
    free: tuple[str, ...] = ()
    known: bool = True

    @property
    def labelled_points(self) -> tuple[MarkerPointSpec, ...]:
        return self.points or (MarkerPointSpec(self.name),)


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
    # Hz of /joint_states and /tf
    joint_rate: float = field(default=20.0, metadata=_RATE)
    joint_topic: str = "/joint_states"
    seed: int = field(default=0, metadata=check(">= 0", message="expected an integer >= 0, got {value}"))
    # s, stamp of the first message
    start_time: float = field(default=1_700_000_000.0, metadata=check(">= 0", message="expected a time >= 0 s"))
    output: OutputSpec = OutputSpec()
    source: Path | None = None
    base_dir: Path = Path(".")
    markers: tuple[MarkerSpec, ...] = ()

    def camera_noise(self, camera: int) -> tuple[StereoSpec, float]:
        """Camera ``camera``'s stereo noise and view sigma: its own ``noise:`` blocks, else the scenario's."""
        own = self.cameras[camera].noise
        stereo = own.stereo if own is not None and own.stereo is not None else self.noise.stereo
        view = own.view_sigma if own is not None and own.view_sigma is not None else self.noise.view_sigma
        return stereo, view

    def camera_static_share(self, camera: int) -> float:
        """Camera ``camera``'s static share of the stereo variance: its own ``noise.static_share``, else the
        scenario's."""
        own = self.cameras[camera].noise
        return own.static_share if own is not None and own.static_share is not None else self.noise.static_share


# -- loading -----------------------------------------------------------------------------------

def _truth(raw: Any, where: str) -> tuple[TruthEntry, ...]:
    if raw is None:
        return ()
    if not isinstance(raw, list):
        fail(where, "expected a list of {joint: NAME, offset: origin|angle, value: ...|random: ...}")
    out = []
    for i, entry in enumerate(raw):
        here = f"{where}[{i}]"
        names = joint_names(entry, here)
        known = ["joint" if "joint" in entry else "joints", "offset", "value", "random"]
        for key in entry:
            if key not in known:
                fail(f"{here}.{key}", "unknown key" + suggest(str(key), known))
        offset = convert(entry["offset"], Literal["origin", "angle"], f"{here}.offset")
        if ("value" in entry) == ("random" in entry):
            fail(here, "give exactly one of 'value' (the true error) or 'random' (a scale drawn from the seed)")
        value: Any = None
        rand: Any = None
        if offset == "origin":
            if "value" in entry:
                value = build(entry["value"], OriginValue, f"{here}.value")
            else:
                rand = build(entry["random"], RandomOrigin, f"{here}.random")
                for k, axis in enumerate(rand.axes):
                    if axis not in AXES:
                        fail(f"{here}.random.axes[{k}]", f"unknown axis {axis!r}" + suggest(axis, list(AXES)))
        elif "value" in entry:
            v = entry["value"]
            value = (tuple(convert(v, tuple[float, ...], f"{here}.value")) if isinstance(v, list)
                     else (convert(v, float, f"{here}.value"),) * len(names))
            if len(value) != len(names):
                fail(f"{here}.value", f"give one angle per joint ({len(names)}), got {len(value)}")
        else:
            rand = convert(entry["random"], float, f"{here}.random")
        out.append(TruthEntry(tuple(names), offset, value, rand))
    return tuple(out)


def _pair(value: tuple, where: str, positive: bool = False, integer: bool = False) -> None:
    if len(value) != 2 or value[0] > value[1] or (positive and value[0] < 0):
        what = "integers" if integer else "numbers"
        fail(where, f"expected [min, max] with min <= max{' and min >= 0' if positive else ''} ({what}), "
                    f"got {list(value)}")


def _check(sc: Scenario) -> None:
    """The checks a field's metadata cannot say: pairs, camera sets, and fields that depend on others."""
    for i, cam in enumerate(sc.cameras):
        if len(cam.fov) != 2 or not all(0.0 < a < math.pi for a in cam.fov):
            fail(f"cameras[{i}].fov",
                 f"expected [horizontal, vertical] full angles in (0, pi) rad, got {list(cam.fov)}")
        _pair(cam.range, f"cameras[{i}].range", positive=True)
        if cam.range[0] <= 0:
            fail(f"cameras[{i}].range", "the minimum range must be > 0")
        if cam.mount is not None:
            for key in ("xyz", "rpy"):
                v = getattr(cam.mount, key)
                if len(v) != 3 or not all(math.isfinite(x) for x in v):
                    fail(f"cameras[{i}].mount.{key}", f"expected 3 finite numbers (m or rad), got {list(v)}")
        if cam.monocular is not None:
            n = len(cam.monocular.distortion)
            want = {"plumb_bob": (0, 4, 5), "rational_polynomial": (0, 8)}[cam.monocular.distortion_model]
            if n not in want:
                fail(f"cameras[{i}].monocular.distortion", f"{cam.monocular.distortion_model} takes "
                                                           f"{' or '.join(map(str, want[1:]))} coefficients, got {n}")
    names = [c.name for c in sc.cameras]
    if len(sc.cameras) < 2 and not sc.markers:
        fail("cameras", "name at least two cameras (the calibration signal is their disagreement), or one "
                        "camera and markers: (targets of known shape)")
    if len(set(names)) != len(names):
        fail("cameras", f"camera names must be unique, got {names}")
    if len({c.topic for c in sc.cameras}) != len(names):
        fail("cameras", "each camera needs its own topic")
    for i, cam in enumerate(sc.cameras):
        if cam.topic in (sc.joint_topic, "/tf", "/tf_static"):
            raise SchemaError(f"cameras[{i}].topic", f"{cam.topic} is the joint state or TF topic of the bags: give "
                                                     "the camera's detections their own topic", topic=cam.topic)
    s = sc.scenes
    if (s.explicit is None) == (s.sample is None):
        fail("scenes", "give exactly one of 'explicit: [scenes]' (or a plain list of scenes) "
                       "or 'sample: {count, groups, poses}'")
    if s.settle < 0 or 2 * s.settle >= s.duration:
        fail("scenes.settle", f"expected 0 <= settle < duration/2 = {s.duration / 2:g} s")
    if s.sample is not None and not isinstance(s.sample.poses, int):
        _pair(s.sample.poses, "scenes.sample.poses", positive=True, integer=True)
        if s.sample.poses[0] < 1:
            fail("scenes.sample.poses", _AT_LEAST_ONE_POSE)
    o = sc.objects
    for name, cls in o.classes.items():
        if not isinstance(cls.count, int):
            _pair(cls.count, f"objects.classes.{name}.count", positive=True, integer=True)
    _pair(o.region.x, "objects.region.x")
    _pair(o.region.y, "objects.region.y")
    for i, entry in enumerate(sc.truth):
        if entry.offset == "angle" and isinstance(entry.random, float) and entry.random < 0:
            fail(f"truth[{i}].random", "expected a scale >= 0")
    _check_demand(sc)
    _check_detector(sc)
    _check_markers(sc)


def _check_markers(sc: Scenario) -> None:
    """Marker names and point labels unique (and apart from the object classes), keys that fit the kind."""
    names = [c.name for c in sc.cameras]
    seen: set[str] = set(sc.objects.classes)
    for i, m in enumerate(sc.markers):
        here = f"markers[{i}]"
        if (m.kind == "attached") != (m.link is not None):
            fail(f"{here}.link", "an attached marker needs its link; a fixed one has none")
        for key in ("xyz", "rpy"):
            if len(getattr(m, key)) != 3:
                fail(f"{here}.{key}", "expected 3 numbers (m or rad)")
        for k, pt in enumerate(m.labelled_points):
            if len(pt.xyz) != 3:
                fail(f"{here}.points[{k}].xyz", "expected 3 numbers (m)")
            if pt.label in seen:
                fail(f"{here}.points[{k}].label" if m.points else f"{here}.name",
                     f"label {pt.label!r} is already used (an object class or another marker's point)")
            seen.add(pt.label)
        for k, cam in enumerate(m.cameras):
            if cam not in names:
                fail(f"{here}.cameras[{k}]", f"no camera {cam!r}{suggest(cam, names)}")
        for k, axis in enumerate(m.free):
            if axis not in AXES:
                fail(f"{here}.free[{k}]", f"unknown axis {axis!r}" + suggest(axis, list(AXES)))
        if m.name in {x.name for x in sc.markers[:i]}:
            fail(f"{here}.name", f"marker {m.name!r} is named twice")


@dataclass(frozen=True)
class Demand:
    """What a scenario asks the simulator for, estimated before anything is planned or rendered
    (pose and object counts [min, max] at their mean; every object seen in every frame)."""

    scenes: int
    poses: float  # arm poses in all
    max_poses: int  # in the longest scene
    max_objects: int  # in the most crowded scene
    objects: float  # per scene, on average
    frame_time: float  # s of camera frames in all (scene time x cameras)
    frames: float  # camera frames in all cameras
    detections: float
    messages: float  # joint states, /tf and camera frames
    bag_bytes: float

    def __str__(self) -> str:
        return (f"{self.scenes:,} scenes, {self.poses:,.0f} poses, {self.frames:.3g} camera frames, "
                f"{self.detections:.3g} detections, {self.messages:.3g} messages, ~{_size(self.bag_bytes)} of bags")


def _size(n: float) -> str:
    return next(f"{n / f:.3g} {u}" for f, u in ((1e12, "TB"), (1e9, "GB"), (1e6, "MB"), (1.0, "B")) if n >= f or f == 1)


def _mean(n: int | tuple[int, ...]) -> float:
    return float(n) if isinstance(n, int) else (n[0] + n[-1]) / 2.0


def _most(n: int | tuple[int, ...]) -> int:
    return n if isinstance(n, int) else max(n)


def demand(sc: Scenario) -> Demand:
    """The estimate of what ``sc`` asks for (see :class:`Demand`); the bag size from the demo's bags."""
    s = sc.scenes
    if s.explicit is not None:
        per_scene = [float(len(x.poses)) for x in s.explicit]
        max_poses = max(len(x.poses) for x in s.explicit)
    else:
        assert s.sample is not None
        per_scene = [_mean(s.sample.poses)] * s.sample.count
        max_poses = _most(s.sample.poses)
    scene_time = sum(n * s.duration + (n - 1) * s.move_time for n in per_scene)
    gaps = (len(per_scene) - 1) * (2.0 * sc.output.scene_gap + s.move_time)
    objects = sum(_mean(c.count) for c in sc.objects.classes.values())
    frames = scene_time * sum(c.rate for c in sc.cameras)
    detections = frames * objects
    joint_samples = (scene_time + gaps) * sc.joint_rate
    return Demand(len(per_scene), sum(per_scene), max_poses, sum(_most(c.count) for c in sc.objects.classes.values()),
                  objects, scene_time * len(sc.cameras), frames, detections, frames + 2.0 * joint_samples,
                  100.0 * detections + 400.0 * joint_samples)


def _check_demand(sc: Scenario) -> None:
    """Refuse a scenario past the limits (MAX_*): a typo must not run for hours or fill the disk."""
    d = demand(sc)
    explicit = sc.scenes.explicit is not None
    if d.scenes > MAX_SCENES:  # a sampled count is the field's own check
        fail("scenes.explicit", f"{d.scenes:,} scenes, more than the {MAX_SCENES:,} fg_calib simulates: "
                                "split the scenario")
    if d.max_poses > MAX_POSES_PER_SCENE:
        fail("scenes.explicit" if explicit else "scenes.sample.poses",
             f"a scene of {d.max_poses} poses, more than the {MAX_POSES_PER_SCENE} fg_calib simulates")
    if d.max_objects > MAX_OBJECTS_PER_SCENE:
        fail("objects.classes", f"up to {d.max_objects:,} objects per scene, more than the "
                                f"{MAX_OBJECTS_PER_SCENE:,} fg_calib simulates: reduce objects.classes.*.count")
    count = "the scenes.explicit list" if explicit else "scenes.sample.count"
    if d.detections > MAX_DETECTIONS:
        fail("scenes", f"the scenario asks for about {d.detections:.3g} detections, more than the "
                       f"{MAX_DETECTIONS:,} fg_calib simulates ({d}; {d.frame_time:.3g} s of camera time x "
                       f"{d.objects:.3g} objects per scene): reduce {count}, scenes.duration, "
                       "cameras[].rate or objects.classes.*.count")
    if d.messages > MAX_MESSAGES:
        fail("scenes", f"the scenario asks for about {d.messages:.3g} bag messages, more than the "
                       f"{MAX_MESSAGES:,} fg_calib simulates ({d}): reduce {count}, scenes.duration, "
                       "scenes.move_time, output.scene_gap, joint_rate or cameras[].rate")


def _check_detector(sc: Scenario) -> None:
    """The persistent failures name scenes and cameras that exist."""
    s, det = sc.scenes, sc.detector
    count = len(s.explicit) if s.explicit is not None else s.sample.count if s.sample is not None else 0
    names = [c.name for c in sc.cameras]
    for key in ("phantoms", "twins", "bumps", "camera_bias"):
        for i, entry in enumerate(getattr(det, key)):
            if entry.scene >= count:
                fail(f"detector.{key}[{i}].scene", f"scene {entry.scene} does not exist (scenes 0-{count - 1})")
            for k, cam in enumerate(getattr(entry, "cameras", ())):
                if cam not in names:
                    fail(f"detector.{key}[{i}].cameras[{k}]", f"no camera {cam!r}{suggest(cam, names)}")
            cam = getattr(entry, "camera", None)
            if cam is not None and cam not in names:
                fail(f"detector.{key}[{i}].camera", f"no camera {cam!r}{suggest(cam, names)}")
    for i, ph in enumerate(det.phantoms):
        if len(set(ph.cameras)) != len(ph.cameras) or len(ph.cameras) > 2:
            fail(f"detector.phantoms[{i}].cameras", "name one camera, or two different ones")


def parse_scenario(data: Any, source: Path | None = None) -> Scenario:
    """Build a Scenario from already-parsed YAML (paths resolved against ``source``'s folder)."""
    name = str(source) if source else "scenario"
    base = source.parent if source else Path(".")
    try:
        if not isinstance(data, dict):
            fail("scenario", "the file must hold a mapping of sections (robot, cameras, truth, scenes, ...)")
        data = dict(data)
        truth = _truth(data.pop("truth", None), "truth")
        if "calibrate" not in data:
            fail("calibrate", "required key is missing: list the parameters to calibrate, "
                              "e.g. [{joint: NAME, offset: origin, free: [x, y, z]}]")
        calibrate = parse_parameters(data.pop("calibrate"), "calibrate")
        if isinstance(data.get("scenes"), list):
            data["scenes"] = {"explicit": data["scenes"]}
        if data.get("noise") in ("none", None) and "noise" in data:
            data["noise"] = {}
        data["truth"] = []
        data["calibrate"] = []
        sc = build(data, Scenario, "", skip=("source", "base_dir"))
        sc = Scenario(**{**{f: getattr(sc, f) for f in sc.__dataclass_fields__},
                         "truth": truth, "calibrate": calibrate, "source": source, "base_dir": base,
                         "robot": RobotSpec(base / sc.robot.urdf, sc.robot.base_frame),
                         "output": OutputSpec(**{**sc.output.__dict__, "dir": base / sc.output.dir})})
        _check(sc)
    except SchemaError as err:
        raise SimError.in_file(source, err, name=name) from None
    return sc


def load_scenario(path: Path) -> Scenario:
    """Read and check a scenario file (schema only; URDF names are checked by :func:`simulate`)."""
    return parse_scenario(read_yaml(path, SimError, "scenario file"), Path(path))
