"""Scenario -> bags + ground truth (``fgcalib simulate SCENARIO.yaml``).

A scenario names a robot (URDF), its cameras, the *true* errors of the real robot against the
nominal URDF (in the calibration's own parameterisation), the scenes (arm poses and objects on a
table), the sensor noise and the detector's failure modes. :func:`simulate` writes what a real robot
would record (``/tf_static`` from the nominal URDF, ``/joint_states`` and ``/tf`` at the *reported*
joint angles, detections of the true object points seen through the *true* kinematics) plus the
ground truth (``truth.yaml``, ``truth.urdf``) and a ready-to-run ``config.yaml`` in the pinned schema.

Truth model (the same parameterisation as the calibration, DESIGN.md "The model"):
* origin offset Δ_j: real origin_j = nominal origin_j · Δ_j, Δ from (x, y, z) and URDF rpy;
* angle offset δ_j: real angle = reported angle + δ_j, so the encoders report q_true − δ_j (+ noise).

Everything random comes from one ``np.random.default_rng(seed)`` drawn in a fixed order (truth
offsets, then the scene plans, then each scene's noise), so the same scenario and seed give
byte-identical bags and truth files. Lengths in metres, angles in radians, times in seconds.

Timeline of a scene: the arm holds each pose for ``duration`` and moves (smoothstep, ``move_time``)
to the next; a camera whose chain moves reports empty arrays while moving and for ``settle`` around
each move, a still camera (the chest) keeps detecting. Not modelled: occlusion (every object in a
camera's field of view and range is visible), lens distortion, latency between sensors.
"""

from __future__ import annotations

import difflib
import math
import os
import shutil
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from fg_calib import se3
from fg_calib.bags import BagError, BagWriter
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
from fg_calib.config import load as load_config
from fg_calib.robot import KinematicTree, Offsets, RobotError

Progress = Callable[[str, int, int], None]

# Object placement gives up after this many draws per object (region too small for min_separation).
_PLACE_TRIES = 2000
# In sampling mode the objects of a scene are re-placed this many times before giving up.
_LAYOUT_TRIES = 10


class SimError(Exception):
    """A scenario that cannot be simulated; the message names the file, the key and the fix."""


# -- scenario schema ---------------------------------------------------------------------------

Pose = str | dict[str, float]  # a name from `poses:` or {joint: angle}; omitted joints are 0


@dataclass(frozen=True)
class RobotSpec:
    urdf: Path
    base_frame: str | None = None


@dataclass(frozen=True)
class CameraSpec:
    name: str
    frame: str  # a URDF link; detections are expressed in it
    topic: str
    fov: tuple[float, ...] = (1.5, 1.0)  # rad, [horizontal, vertical] full angles
    range: tuple[float, ...] = (0.1, 2.0)  # m, [min, max] distance to the object centre
    rate: float = 15.0  # Hz
    forward: Literal["x", "z"] = "x"  # optical axis: x (ROS body, ZED camera_link) or z (optical frame)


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


@dataclass(frozen=True)
class SimResult:
    out: Path
    config: Path
    truth: Path
    bags: tuple[Path, ...]
    scenes: int
    poses: int
    objects: int  # physical objects over all scenes
    detections: dict[str, int]  # camera name -> detected objects written (false positives included)
    false_positives: dict[str, int]
    messages: int
    size: int  # bytes of the whole output folder

    @property
    def summary(self) -> str:
        dets = ", ".join(f"{k} {v}" for k, v in self.detections.items())
        return (f"{self.scenes} scenes, {self.poses} arm poses, {self.objects} objects, {len(self.bags)} bag(s); "
                f"detections {dets}; {self.messages} messages, {self.size / 1e6:.2f} MB")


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
    names = [c.name for c in sc.cameras]
    if len(sc.cameras) < 2:
        _fail("cameras", "name at least two cameras (the calibration signal is their disagreement)")
    if len(set(names)) != len(names):
        _fail("cameras", f"camera names must be unique, got {names}")
    if len({c.topic for c in sc.cameras}) != len(names):
        _fail("cameras", "each camera needs its own topic")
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
    for key in ("drop", "label_flip", "false_positive"):
        if not 0.0 <= getattr(sc.detector, key) <= 1.0:
            _fail(f"detector.{key}", "expected a probability in [0, 1]")
    if sc.joint_rate <= 0:
        _fail("joint_rate", "expected a positive rate in Hz")
    if sc.start_time < 0:
        _fail("start_time", "expected a time >= 0 s")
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


# -- the robot model: nominal (what is published) and truth (what moves the cameras) ------------

def _joint_limits(urdf: Path) -> dict[str, tuple[float, float]]:
    """(lower, upper) of every revolute/prismatic joint with a <limit> (robot.py keeps no limits)."""
    out: dict[str, tuple[float, float]] = {}
    for elem in ET.parse(urdf).getroot().iter("joint"):
        lim = elem.find("limit")
        if elem.get("type") in ("revolute", "prismatic") and lim is not None:
            out[str(elem.get("name"))] = (float(lim.get("lower", "0")), float(lim.get("upper", "0")))
    return out


def _close(name: str, pool: Sequence[str]) -> str:
    close = difflib.get_close_matches(name, list(pool), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


@dataclass
class _Model:
    tree: KinematicTree
    truth: Offsets
    truth_values: dict[tuple[str, str], Any]  # (joint, 'origin'|'angle') -> {x..yaw} | δ, as drawn
    actuated: list[str]
    limits: dict[str, tuple[float, float]]
    chains: list[list[str]]  # per camera: the /joint_states names that move it
    moving_frames: list[str]  # links below a movable joint (kept above the table)
    order: list[Any]  # joints parent-first, for one-pass FK of every link

    def reported(self, q_true: Mapping[str, float]) -> dict[str, float]:
        """What the encoders report for true angles: q_true − δ (real = reported + δ)."""
        return {j: q_true[j] - self.truth.angle.get(j, 0.0) for j in self.actuated}

    def true_poses(self, q_true: Mapping[str, float]) -> dict[str, np.ndarray]:
        """base_T_link of every link of the real robot at true joint angles."""
        q = self.reported(q_true)
        tree = self.tree
        out = {tree.root: np.eye(4)}
        for j in self.order:
            out[j.child] = out[j.parent] @ self.truth.edge(j, tree.position(j, q))
        if tree.base_frame != tree.root:
            inv = se3.inverse(out[tree.base_frame])
            out = {k: inv @ v for k, v in out.items()}
        return out

    def true_pose(self, frame: str, q_true: Mapping[str, float]) -> np.ndarray:
        return self.tree.fk(frame, self.reported(q_true), self.truth)


def _below(tree: KinematicTree, link: str) -> bool:
    """Is ``link`` the base frame or below it?"""
    return tree.base_frame == tree.root or link == tree.base_frame or \
        tree.base_frame in [j.child for j in tree.path_from_root(link)]


def _build_model(sc: Scenario, rng: np.random.Generator) -> _Model:
    try:
        tree = KinematicTree.load(sc.robot.urdf, sc.robot.base_frame)
    except RobotError as err:
        _fail("robot", str(err).replace("in the config", "in the scenario"))
    for i, cam in enumerate(sc.cameras):
        if cam.frame not in tree.links:
            _fail(f"cameras[{i}].frame", f"the URDF {sc.robot.urdf} has no frame {cam.frame!r}"
                  f"{_close(cam.frame, sorted(tree.links))}: use a link name of the URDF")
        if not _below(tree, cam.frame):
            _fail(f"cameras[{i}].frame", f"frame {cam.frame!r} is not below robot.base_frame "
                                         f"{tree.base_frame!r}: set robot.base_frame to a common ancestor")
    chains = [sorted({tree.position_source(j) for j in tree.chain(c.frame) if j.movable}) for c in sc.cameras]
    moving = sorted(link for link in tree.links if _below(tree, link) and any(j.movable for j in tree.chain(link)))
    order: list[Any] = []
    todo = [tree.root]
    children: dict[str, list[Any]] = {}
    for joint in tree.joints.values():
        children.setdefault(joint.parent, []).append(joint)
    while todo:
        for joint in children.get(todo.pop(0), []):
            order.append(joint)
            todo.append(joint.child)

    def joint_of(name: str, where: str, movable: bool) -> None:
        if name not in tree.joints:
            _fail(where, f"the URDF {sc.robot.urdf} has no joint {name!r}{_close(name, sorted(tree.joints))}: "
                         "use a joint name of the URDF")
        if movable and not tree.joints[name].movable:
            _fail(where, f"joint {name!r} is {tree.joints[name].type}: an angle offset needs a revolute, "
                         "continuous or prismatic joint; use 'offset: origin' for a fixed joint")

    for i, p in enumerate(sc.calibrate):
        for k, j in enumerate(p.joints):
            joint_of(j, f"calibrate[{i}].joints[{k}]" if len(p.joints) > 1 else f"calibrate[{i}].joint",
                     p.offset == "angle")
    origin: dict[str, np.ndarray] = {}
    angle: dict[str, float] = {}
    values: dict[tuple[str, str], Any] = {}
    for i, entry in enumerate(sc.truth):
        for k, j in enumerate(entry.joints):
            where = f"truth[{i}].joints[{k}]" if len(entry.joints) > 1 else f"truth[{i}].joint"
            joint_of(j, where, entry.offset == "angle")
            if (j, entry.offset) in values:
                _fail(where, f"joint {j!r} has two true {entry.offset} offsets: give one entry per joint and kind")
            if entry.offset == "origin":
                if isinstance(entry.value, OriginValue):
                    v = [getattr(entry.value, a) for a in AXES]
                else:
                    r = entry.random
                    assert isinstance(r, RandomOrigin)
                    draws = rng.uniform(-1.0, 1.0, len(AXES))
                    v = [float(d) * (r.translation if a in AXES[:3] else r.rotation) if a in r.axes else 0.0
                         for a, d in zip(AXES, draws)]
                origin[j] = se3.xyz_rpy_to_matrix(np.array(v[:3]), np.array(v[3:]))
                values[(j, "origin")] = dict(zip(AXES, (float(x) for x in v)))
            else:
                scale = entry.random if isinstance(entry.random, float) else 0.0
                d = float(entry.value[k]) if isinstance(entry.value, tuple) else float(rng.uniform(-1.0, 1.0)) * scale
                angle[j] = d
                values[(j, "angle")] = d
    return _Model(tree, Offsets(origin, angle), values, tree.actuated, _joint_limits(sc.robot.urdf), chains,
                  moving, order)


# -- scene planning ----------------------------------------------------------------------------

@dataclass
class _Object:
    label: str
    radius: float
    centre: np.ndarray  # base frame


@dataclass
class _Scene:
    index: int
    group: str | None
    where: str  # key path of the scene in the scenario (for messages)
    objects: list[_Object]
    poses: list[dict[str, float]]  # true arm configurations (actuated joints)
    start: float = 0.0
    holds: list[tuple[float, float]] = field(default_factory=list)

    @property
    def end(self) -> float:
        return self.holds[-1][1]


def _resolve_pose(sc: Scenario, model: _Model, pose: Pose, where: str) -> dict[str, float]:
    if isinstance(pose, str):
        if pose not in sc.poses:
            _fail(where, f"no pose named {pose!r} in poses:{_close(pose, sorted(sc.poses))}"
                         + (f" (known: {', '.join(sorted(sc.poses))})" if sc.poses else ""))
        where, pose = f"poses.{pose}", sc.poses[pose]
    q = {j: 0.0 for j in model.actuated}
    for j, v in pose.items():
        if j not in q:
            hint = _close(j, model.actuated)
            _fail(f"{where}.{j}", f"{j!r} is not an actuated joint of the URDF{hint} "
                                  f"(actuated: {', '.join(model.actuated)})")
        q[j] = float(v)
    return q


def _limit_violation(model: _Model, q: Mapping[str, float]) -> str | None:
    for j in model.actuated:
        lo, hi = model.limits.get(j, (-math.inf, math.inf))
        if not lo <= q[j] <= hi:
            return f"{j} = {q[j]:.4f} is outside its limits [{lo:g}, {hi:g}]"
    return None


def _clearance_violation(sc: Scenario, model: _Model, poses: Mapping[str, np.ndarray]) -> str | None:
    floor = sc.objects.region.table_height + sc.scenes.clearance
    for f in model.moving_frames:
        z = float(poses[f][2, 3])
        if z < floor:
            return (f"frame {f} at z = {z:.3f} m is below objects.region.table_height + scenes.clearance "
                    f"= {floor:.3f} m")
    return None


def _in_view(cam: CameraSpec, p: np.ndarray) -> np.ndarray:
    """Which camera-frame points (n, 3) lie in the camera's field of view and range."""
    p = np.atleast_2d(p)
    if cam.forward == "x":
        depth, h, v = p[:, 0], p[:, 1], p[:, 2]
    else:
        depth, h, v = p[:, 2], p[:, 0], p[:, 1]
    r = np.linalg.norm(p, axis=1)
    ok = (depth > 0) & (np.abs(np.arctan2(h, depth)) <= cam.fov[0] / 2) \
        & (np.abs(np.arctan2(v, depth)) <= cam.fov[1] / 2)
    return ok & (r >= cam.range[0]) & (r <= cam.range[1])


def _point_in_view(cam: CameraSpec, h: float, v: float, r: float) -> np.ndarray:
    """A camera-frame point inside the field of view and range, from three numbers in [0, 1)."""
    ah, av = (h - 0.5) * cam.fov[0], (v - 0.5) * cam.fov[1]
    d = (np.array([1.0, math.tan(ah), math.tan(av)]) if cam.forward == "x"
         else np.array([math.tan(ah), math.tan(av), 1.0]))
    return d / np.linalg.norm(d) * (cam.range[0] + r * (cam.range[1] - cam.range[0]))


def _place_objects(sc: Scenario, rng: np.random.Generator) -> list[_Object]:
    o = sc.objects
    out: list[_Object] = []
    for label, cls in o.classes.items():
        lo, hi = (cls.count, cls.count) if isinstance(cls.count, int) else cls.count
        n = int(rng.integers(lo, hi + 1))
        for _ in range(n):
            for _try in range(_PLACE_TRIES):
                (x0, x1), (y0, y1) = o.region.x, o.region.y
                c = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), o.region.table_height + cls.radius])
                if all(np.linalg.norm(c[:2] - other.centre[:2]) >= o.min_separation for other in out):
                    out.append(_Object(label, cls.radius, c))
                    break
            else:
                _fail("objects", f"cannot place {len(out) + 1} objects at least min_separation = "
                                 f"{o.min_separation:g} m apart in the region x {list(o.region.x)}, "
                                 f"y {list(o.region.y)}: enlarge objects.region or lower "
                                 "objects.min_separation or the class counts")
    return out


class _Failure:
    """The best attempt so far, to explain why no pose/layout worked."""

    def __init__(self) -> None:
        self.stage = -1  # 0 limits/clearance, 1 a camera sees too few objects, 2 no object seen by all
        self.detail = ""
        self.seen = -1

    def note(self, stage: int, detail: str, seen: int = 0) -> None:
        if stage > self.stage or (stage == self.stage and seen > self.seen):
            self.stage, self.detail, self.seen = stage, detail, seen


def _check_pose(sc: Scenario, model: _Model, q: dict[str, float], objects: list[_Object],
                fail: _Failure) -> bool:
    bad = _limit_violation(model, q)
    poses = model.true_poses(q)
    bad = bad or _clearance_violation(sc, model, poses)
    if bad:
        fail.note(0, bad)
        return False
    centres = np.array([o.centre for o in objects]).reshape(-1, 3)
    seen = [set(np.flatnonzero(_in_view(c, se3.apply(se3.inverse(poses[c.frame]), centres))).tolist())
            for c in sc.cameras]
    counts = [len(x) for x in seen]
    if min(counts) < sc.scenes.min_visible:
        cams = ", ".join(f"{c.name} sees {n}" for c, n in zip(sc.cameras, counts))
        fail.note(1, f"at best {cams} of {len(objects)} objects", min(counts))
        return False
    if not set.intersection(*seen):
        cams = ", ".join(f"{c.name} sees objects {sorted(x)}" for c, x in zip(sc.cameras, seen))
        fail.note(2, f"at best {cams}")
        return False
    return True


def _visibility_error(sc: Scenario, fail: _Failure, where: str, tried: str, fix: str) -> ConfigError:
    names = " and ".join(c.name for c in sc.cameras)
    both = "both" if len(sc.cameras) == 2 else "all"
    if fail.stage == 2:
        return ConfigError(f"{where}: no object is seen by {both} cameras ({names}) in any of {tried} "
                           f"({fail.detail}): their fields of view do not overlap on the objects; {fix}")
    if fail.stage == 1:
        return ConfigError(f"{where}: impossible visibility: in none of {tried} does every camera see at "
                           f"least scenes.min_visible = {sc.scenes.min_visible} objects ({fail.detail}); {fix}")
    return ConfigError(f"{where}: impossible visibility: all of {tried} violate the robot's limits "
                       f"(e.g. {fail.detail}); {fix}")


def _plan_scenes(sc: Scenario, model: _Model, rng: np.random.Generator,
                 progress: Progress | None) -> list[_Scene]:
    s = sc.scenes
    scenes: list[_Scene] = []
    if s.explicit is not None:
        for i, spec in enumerate(s.explicit):
            where = f"scenes.explicit[{i}]"
            poses = [_resolve_pose(sc, model, p, f"{where}.poses[{k}]") for k, p in enumerate(spec.poses)]
            for k, q in enumerate(poses):
                bad = _limit_violation(model, q) or _clearance_violation(sc, model, model.true_poses(q))
                if bad:
                    _fail(f"{where}.poses[{k}]", f"{bad}: change the pose")
            fail = _Failure()
            for _try in range(s.max_tries):
                objects = _place_objects(sc, rng)
                failing = [k for k, q in enumerate(poses) if not _check_pose(sc, model, q, objects, fail)]
                if not failing:
                    break
            else:
                raise _visibility_error(
                    sc, fail, f"scene {i} ({where}.poses[{failing[0]}])",
                    f"scenes.max_tries = {s.max_tries} random object layouts",
                    "change the pose so that every camera looks at objects.region, or move the region")
            scenes.append(_Scene(i, spec.group, where, objects, poses))
            if progress is not None:
                progress("plan", i + 1, len(s.explicit))
        return scenes
    sample = s.sample
    assert sample is not None
    groups = list(sample.groups.items())
    centres = {}
    for name, g in groups:
        centres[name] = _resolve_pose(sc, model, g.centre, f"scenes.sample.groups.{name}.centre")
        if isinstance(g.spread, dict):
            for j in g.spread:
                if j not in model.actuated:
                    _fail(f"scenes.sample.groups.{name}.spread.{j}",
                          f"{j!r} is not an actuated joint{_close(j, model.actuated)}")
    for i in range(sample.count):
        name, g = groups[i % len(groups)]
        where = f"scenes.sample.groups.{name}"
        lo, hi = (sample.poses, sample.poses) if isinstance(sample.poses, int) else sample.poses
        n_poses = int(rng.integers(lo, hi + 1))
        spread = np.array([g.spread.get(j, 0.0) if isinstance(g.spread, dict) else g.spread
                           for j in model.actuated])
        centre = np.array([centres[name][j] for j in model.actuated])
        fail = _Failure()
        for _layout in range(_LAYOUT_TRIES):
            objects = _place_objects(sc, rng)
            found: list[dict[str, float]] = []
            for _k in range(n_poses):
                for _try in range(s.max_tries):
                    q = dict(zip(model.actuated, (centre + rng.uniform(-1.0, 1.0, len(centre)) * spread).tolist()))
                    if _check_pose(sc, model, q, objects, fail):
                        found.append(q)
                        break
                else:
                    break
            if len(found) == n_poses:
                break
        else:
            raise _visibility_error(
                sc, fail, f"scene {i} ({where})",
                f"scenes.max_tries = {s.max_tries} arm configurations sampled for each of {_LAYOUT_TRIES} "
                "object layouts",
                f"move {where}.centre so that every camera looks at objects.region, change its spread, "
                "lower scenes.min_visible, or move objects.region")
        scenes.append(_Scene(i, name, where, objects, found))
        if progress is not None:
            progress("plan", i + 1, sample.count)
    return scenes


def _schedule(sc: Scenario, scenes: list[_Scene]) -> None:
    """Lay the scenes out in time: holds of `duration`, moves of `move_time`, and between scenes a gap
    (no detections) of 2·scene_gap + move_time, in which the arm moves to the next scene's first pose."""
    s = sc.scenes
    t = sc.start_time
    for scene in scenes:
        scene.start = t
        scene.holds = []
        for _q in scene.poses:
            scene.holds.append((t, t + s.duration))
            t += s.duration + s.move_time
        t = scene.end + 2.0 * sc.output.scene_gap + s.move_time


# -- rendering one bag -------------------------------------------------------------------------

def _blend(a: Mapping[str, float], b: Mapping[str, float], u: float) -> dict[str, float]:
    u = min(max(u, 0.0), 1.0)
    w = u * u * (3.0 - 2.0 * u)  # smoothstep: starts and stops at rest
    return {j: a[j] + w * (b[j] - a[j]) for j in a}


def _true_q(scenes: list[_Scene], t: float, move_time: float) -> dict[str, float]:
    """True joint angles at time t: holds, moves between poses, and moves across gaps between scenes."""
    for k, scene in enumerate(scenes):
        if t > scene.end:
            continue
        if t < scene.start and k > 0:
            prev = scenes[k - 1]
            mid = 0.5 * (prev.end + scene.start)
            return _blend(prev.poses[-1], scene.poses[0], (t - mid) / move_time + 0.5)
        for i, (a, b) in enumerate(scene.holds):
            if t <= b:
                if t >= a or i == 0:
                    return scene.poses[i]
                return _blend(scene.poses[i - 1], scene.poses[i], (t - scene.holds[i - 1][1]) / move_time)
    return scenes[-1].poses[-1]


def _camera_view(scene: _Scene, t: float, chain: list[str], settle: float) -> int | None:
    """Pose index whose view the camera has at time t, or None while its chain moves (motion blur)."""
    def changes(k: int) -> bool:
        return any(scene.poses[k][j] != scene.poses[k + 1][j] for j in chain)

    last = len(scene.poses) - 1
    for k, (a, b) in enumerate(scene.holds):
        if a <= t <= b:
            if (k > 0 and changes(k - 1) and t < a + settle) or (k < last and changes(k) and t > b - settle):
                return None
            return k
        if k < last and b < t < scene.holds[k + 1][0]:
            return None if changes(k) else k
    return None


def _ray_basis(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(u, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(u, e1)


@dataclass
class _Counts:
    detections: dict[str, int]
    false_positives: dict[str, int]
    messages: int = 0


def _scene_rng(sc: Scenario, scene: _Scene, part: int) -> np.random.Generator:
    """The random stream of one scene (part 0: inside it, 1: the gap after it).

    Streams are per scene, not per bag, so the same scenes give the same noise whether they are
    written as one bag per scene or all in one bag.
    """
    return np.random.default_rng([sc.seed, 1 + part, scene.index])


def _render(sc: Scenario, model: _Model, scenes: list[_Scene], writer: BagWriter,
            counts: _Counts) -> None:
    """Write consecutive scenes (one, or all of them for a single bag) into ``writer``.

    Each scene is rendered on its own time grid (anchored at its start) from its own random stream:
    encoder noise of every joint sample; per camera the view biases; per camera and frame the
    detector's draws (per visible object: drop, flip, label, score, 3 noise normals; then one
    false-positive draw). Between scenes of one bag the joint states go on (no detections).
    """
    tree = model.tree
    s, st, det = sc.scenes, sc.noise.stereo, sc.detector
    fixed = [(j.parent, j.child, j.origin) for j in tree.joints.values() if not j.movable]
    movable = [j for j in tree.joints.values() if j.movable]
    labels_all = list(sc.objects.classes) + [d for d in det.distractors if d not in sc.objects.classes]
    # (stamp, order, index, payload): sorted into record-time order before writing
    events: list[tuple[float, int, int, Any]] = [(scenes[0].start, 0, 0, fixed)]  # /tf_static, latched, once

    def joint_samples(start: float, stop: float, rng: np.random.Generator, inclusive: bool) -> None:
        """/joint_states (reported = true − δ + encoder noise) and /tf from the NOMINAL model."""
        n = int(math.floor((stop - start) * sc.joint_rate + 1e-9)) + (1 if inclusive else 0)
        if not inclusive and start + (n - 1) / sc.joint_rate >= stop - 1e-9:
            n -= 1
        noise = rng.standard_normal((max(n, 0), len(model.actuated))) * sc.noise.joint_sigma
        for i in range(max(n, 0)):
            t = start + i / sc.joint_rate
            rep = model.reported(_true_q(scenes, t, s.move_time))
            q_rep = {j: rep[j] + float(noise[i, c]) for c, j in enumerate(model.actuated)}
            values = np.array([q_rep[j] for j in model.actuated], dtype=np.float64)
            events.append((t, 1, len(events), values))
            if movable:
                events.append((t, 2, len(events), [(j.parent, j.child, j.origin @ j.motion(tree.position(j, q_rep)))
                                                   for j in movable]))

    for k, scene in enumerate(scenes):
        rng = _scene_rng(sc, scene, 0)
        joint_samples(scene.start, scene.end, rng, inclusive=True)
        # what each camera sees in each view (true kinematics), and the per-view detector bias
        centres = np.array([o.centre for o in scene.objects]).reshape(-1, 3)
        link_poses = [model.true_poses(q) for q in scene.poses]
        views: dict[int, tuple[list[np.ndarray], list[np.ndarray], np.ndarray]] = {}
        for c, cam in enumerate(sc.cameras):
            n_views = len(scene.poses) if model.chains[c] else 1  # a still camera has one view per scene
            local = [se3.apply(se3.inverse(link_poses[v][cam.frame]), centres) for v in range(n_views)]
            visible = [np.flatnonzero(_in_view(cam, p)) for p in local]
            bias = rng.standard_normal((n_views, len(scene.objects), 3)) * sc.noise.view_sigma
            views[c] = (local, visible, bias)

        for c, cam in enumerate(sc.cameras):
            phase = (c + 1) / (cam.rate * (len(sc.cameras) + 1))  # cameras are not synchronised
            frames = int(math.floor((scene.end - scene.start - phase) * cam.rate + 1e-9)) + 1
            for f in range(frames):
                t = scene.start + phase + f / cam.rate
                view = _camera_view(scene, t, model.chains[c], s.settle) if model.chains[c] else 0
                lab: list[str] = []
                pos: list[np.ndarray] = []
                score: list[float] = []
                if view is not None:
                    local, visible, bias = views[c]
                    for o in visible[view]:
                        obj = scene.objects[o]
                        u_drop, u_flip, u_pick, u_score = rng.random(4)
                        g = rng.standard_normal(3)
                        if u_drop < det.drop:
                            continue
                        p = local[view][o]
                        r = float(np.linalg.norm(p))
                        u = p / r
                        e1, e2 = _ray_basis(u)
                        z = (p - obj.radius * u if det.surface else p) + bias[view, o] \
                            + st.sigma_lateral * (g[0] * e1 + g[1] * e2) + (st.range_a + st.range_b * r * r) * g[2] * u
                        label = obj.label
                        others = [x for x in labels_all if x != label]
                        if u_flip < det.label_flip and others:
                            label = others[min(int(u_pick * len(others)), len(others) - 1)]
                        lab.append(label)
                        pos.append(z)
                        score.append(0.6 + 0.39 * float(u_score))
                    u_fp, h, v, rr, pick, s_fp = rng.random(6)
                    if u_fp < det.false_positive:
                        pos.append(_point_in_view(cam, h, v, rr))
                        lab.append(labels_all[min(int(pick * len(labels_all)), len(labels_all) - 1)])
                        score.append(0.3 + 0.3 * float(s_fp))
                        counts.false_positives[cam.name] += 1
                counts.detections[cam.name] += len(lab)
                arr = np.array(pos, dtype=np.float64).reshape(-1, 3)
                sarr = np.array(score, dtype=np.float64)
                # the detector publishes every frame, an empty array when it sees nothing
                events.append((t, 3 + c, f, (lab, arr, sarr)))
        if k + 1 < len(scenes):  # the gap to the next scene of this bag: joint states only
            joint_samples(scene.end + 1.0 / sc.joint_rate, scenes[k + 1].start, _scene_rng(sc, scene, 1),
                          inclusive=False)
    events.sort(key=lambda e: (e[0], e[1], e[2]))
    for t, kind, _i, payload in events:
        if kind == 0:
            writer.write_tf(t, payload, static=True)
        elif kind == 1:
            writer.write_joint_state(t, model.actuated, payload, topic=sc.joint_topic)
        elif kind == 2:
            writer.write_tf(t, payload, static=False)
        else:
            cam = sc.cameras[kind - 3]
            writer.write_detections(cam.topic, t, cam.frame, *payload)
    counts.messages += len(events)


# -- outputs -----------------------------------------------------------------------------------

def _bag_name(sc: Scenario, scene: _Scene | None) -> str:
    stem = "all" if scene is None else f"scene_{scene.index:03d}"
    return f"scenes/{stem}.bag" if sc.output.storage == "ros1" else f"scenes/{stem}"


def _truth_yaml(sc: Scenario, model: _Model, scenes: list[_Scene], bag_of: list[str]) -> dict[str, Any]:
    pairs: list[tuple[str, str]] = [(j, p.offset) for p in sc.calibrate for j in p.joints]
    calibrated = set(pairs)
    pairs += [key for key in model.truth_values if key not in calibrated]
    kinds: dict[str, set[str]] = {}
    for j, kind in pairs:
        kinds.setdefault(j, set()).add(kind)
    params: dict[str, dict[str, Any]] = {}
    for j, kind in pairs:
        key = f"{j}.angle" if kind == "angle" and len(kinds[j]) == 2 else j
        default: Any = dict.fromkeys(AXES, 0.0) if kind == "origin" else 0.0
        params[key] = {"kind": kind, "estimate": model.truth_values.get((j, kind), default)}
    uncalibrated = [f"{j}.angle" if k == "angle" and len(kinds[j]) == 2 else j
                    for j, k in pairs if (j, k) not in calibrated]
    st = sc.noise.stereo
    return {
        "scenario": sc.source.name if sc.source else None,
        "seed": sc.seed,
        "base_frame": model.tree.base_frame,
        "noise": {"stereo": {"sigma_lateral": st.sigma_lateral, "range_a": st.range_a, "range_b": st.range_b},
                  "view_sigma": sc.noise.view_sigma, "joint_sigma": sc.noise.joint_sigma},
        "detector": {"surface": sc.detector.surface, "drop": sc.detector.drop,
                     "label_flip": sc.detector.label_flip, "false_positive": sc.detector.false_positive},
        "parameters": params,
        "uncalibrated": uncalibrated,  # true errors the calibration's parameters cannot represent
        "scenes": [
            {
                "index": s.index,
                "bag": bag_of[i],
                "group": s.group,
                "start": s.start,
                "end": s.end,
                "objects": [{"id": k, "label": o.label, "radius": o.radius,
                             "centre": [float(x) for x in o.centre]} for k, o in enumerate(s.objects)],
                "poses": [{"start": a, "end": b, "joints": {j: float(v) for j, v in q.items()}}
                          for (a, b), q in zip(s.holds, s.poses)],
            }
            for i, s in enumerate(scenes)
        ],
    }


def _config_yaml(sc: Scenario, model: _Model, scenes: list[_Scene]) -> dict[str, Any]:
    gap = sc.output.scene_gap
    if sc.output.bags == "single":
        bags = [{"path": _bag_name(sc, None), "scene_gap": gap}]
    elif any(s.group is not None for s in scenes):
        bags = [{"path": _bag_name(sc, s), **({"group": s.group} if s.group is not None else {}),
                 "scene_gap": gap} for s in scenes]
    else:
        bags = [{"path": "scenes/scene_*" + (".bag" if sc.output.storage == "ros1" else ""), "scene_gap": gap}]
    classes = sc.objects.classes
    surface: float | str
    if not sc.detector.surface:
        surface = 0.0
    elif len(classes) == 1:
        surface = next(iter(classes.values())).radius
    else:
        surface = "estimate"
    params = []
    for p in sc.calibrate:
        entry: dict[str, Any] = {"joint": p.joints[0]} if len(p.joints) == 1 else {"joints": list(p.joints)}
        entry["offset"] = p.offset
        if p.offset == "origin":
            entry["free"] = list(p.free)
        params.append(entry)
    st = sc.noise.stereo
    floor = 1e-4  # noise-free data: a tiny sigma keeps the solver's weights finite
    return {
        "robot": {"urdf": "nominal.urdf", "base_frame": model.tree.base_frame},
        "bags": bags,
        "kinematics": {"source": "joint_states", "topic": sc.joint_topic},
        "cameras": [{"name": c.name, "frame": c.frame, "topic": c.topic} for c in sc.cameras],
        "association": {"labels": "strict"},
        "objects": {"surface_offset": surface, "classes": {k: {"radius": v.radius} for k, v in classes.items()}},
        "parameters": params,
        "noise": {"model": "stereo", "sigma_lateral": st.sigma_lateral or floor, "range_a": st.range_a or floor,
                  "range_b": st.range_b, "view_sigma": sc.noise.view_sigma},
        "solver": {"method": "levenberg_marquardt", "robust": "huber", "max_iterations": 100},
        "output": {"dir": "out"},
    }


def _dump(path: Path, data: Any, comment: str) -> None:
    text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=110, allow_unicode=True)
    path.write_text("".join(f"# {line}\n" for line in comment.splitlines()) + text, encoding="utf-8")


def _check_out(out: Path, source: Path) -> None:
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise SimError(f"{source}: output folder {out} already exists and is not empty: choose another "
                       "--out (or output.dir in the scenario) or delete it; outputs are never overwritten")


def simulate(scenario_path: Path, out: Path | None = None, progress: Progress | None = None) -> SimResult:
    """Write bags, ground truth and a calibration config for a scenario into a new folder (atomically).

    ``out`` defaults to the scenario's ``output.dir``. ``progress(stage, done, total)`` is called with
    stage 'plan' and then 'write', once per scene. Raises SimError for a bad scenario or an existing
    non-empty output folder; on any failure nothing is left behind.
    """
    scenario_path = Path(scenario_path)
    sc = load_scenario(scenario_path)
    out = Path(out) if out is not None else sc.output.dir
    _check_out(out, scenario_path)
    rng = np.random.default_rng(sc.seed)
    try:
        model = _build_model(sc, rng)
        scenes = _plan_scenes(sc, model, rng, progress)
    except ConfigError as err:
        raise SimError(f"{scenario_path}: {err}") from None
    _schedule(sc, scenes)

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    try:
        os.chmod(tmp, 0o755)
        counts = _Counts({c.name: 0 for c in sc.cameras}, {c.name: 0 for c in sc.cameras})
        batches = [[x] for x in scenes] if sc.output.bags == "per_scene" else [scenes]
        bags: list[str] = []
        bag_of: list[str] = []
        done = 0
        for batch in batches:
            name = _bag_name(sc, batch[0] if sc.output.bags == "per_scene" else None)
            bags.append(name)
            bag_of += [name] * len(batch)
            with BagWriter(tmp / name, sc.output.storage, sc.output.detection_msg,
                           sc.output.thesis_package, sc.output.header) as writer:
                _render(sc, model, batch, writer, counts)
            done += len(batch)
            if progress is not None:
                progress("write", done, len(scenes))
        shutil.copyfile(sc.robot.urdf, tmp / "nominal.urdf")
        (tmp / "truth.urdf").write_bytes(model.tree.calibrated_urdf(
            model.truth, comment=" fg_calib simulate: the REAL robot of this dataset = the nominal URDF with the "
                                 "true offsets of truth.yaml (angle offsets baked into the origins); drive it "
                                 "with the reported /joint_states "))
        src = scenario_path.name
        _dump(tmp / "truth.yaml", _truth_yaml(sc, model, scenes, bag_of),
              f"Ground truth written by `fgcalib simulate {src}` (seed {sc.seed}).\n"
              "parameters: the real robot's errors vs nominal.urdf, in the calibration's parameterisation\n"
              "(origin: origin <- origin * Pose3(x, y, z, rpy); angle: real angle = reported + estimate).\n"
              "scenes: object centres in the base frame (m); poses: the TRUE arm configuration of each hold.")
        _dump(tmp / "config.yaml", _config_yaml(sc, model, scenes),
              f"Calibration config written by `fgcalib simulate {src}` (seed {sc.seed}); truth in truth.yaml.\n"
              "Run: fgcalib run config.yaml")
        try:
            load_config(tmp / "config.yaml")
        except ConfigError as err:  # cannot happen for a checked scenario; keep the message clear anyway
            raise SimError(f"{scenario_path}: calibrate: the generated config.yaml is invalid: {err}") from None
        _check_out(out, scenario_path)
        if out.exists():
            out.rmdir()
        os.rename(tmp, out)
    except BagError as err:
        shutil.rmtree(tmp, ignore_errors=True)
        raise SimError(f"{scenario_path}: writing the bags failed: {err}") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    return SimResult(out, out / "config.yaml", out / "truth.yaml", tuple(out / b for b in bags), len(scenes),
                     sum(len(x.poses) for x in scenes), sum(len(x.objects) for x in scenes),
                     counts.detections, counts.false_positives, counts.messages, size)
