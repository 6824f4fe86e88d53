"""``fgcalib node``: the thesis's live calibration node on ROS 1 (docs/ros.md).

The node records what it receives and calibrates on that recording with the offline stages: every
message on the topics ``fgcalib run`` would read (the joint state topic or /tf and /tf_static, per
``kinematics.source``, and the cameras' detection topics) is kept as the bytes its publisher sent,
with the publisher's type, md5 and definition. A calibration writes them into a ROS 1 bag (with ROS's
own ``rosbag`` library, as ``rosbag record`` would) and runs ``pipeline.prepare`` / ``calibrate`` and
``result_folder.write_result`` on it: the result is by construction the one ``fgcalib run`` gives on
that bag, and the bag stays beside the result so that anyone can rerun it.

rospy, rosbag and genpy come from the system's ROS 1 (Debian's python3-rospy, python3-rosbag,
python3-genpy) and are imported only when the node starts (:func:`ros_modules`), so that the rest of
fg_calib never needs them. Message classes the system lacks (the thesis's DetectedObjectArray) are
generated at run time from the definition their publisher sends (genpy.dynamic).

Threads: rospy delivers messages on its own threads; they only append to :class:`Recording` and queue
requests. Calibrating happens on the main thread, so Ctrl-C interrupts it like any command: the folder
being written is dropped (export.atomic_dir) and the last complete result stays on disk.
"""

from __future__ import annotations

import importlib
import os
import queue
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import ModuleType
from typing import Any

from fg_calib import pipeline, recalibrate, result_folder, ros_outputs
from fg_calib.config import BagConfig, Config
from fg_calib.errors import InputError
from fg_calib.results import RunResult
from fg_calib.robot import KinematicTree

NODE_NAME = "fg_calib"
README_ROS = "README.md, section 'ROS 1: the live node'"
INSTALL_HINT = ("install Debian's ROS 1 packages (apt install ros-core python3-rospy python3-rosbag python3-genpy "
                "python3-tf2-msgs) and run fgcalib from a venv made with `/usr/bin/python3 -m venv "
                f"--system-site-packages` (see {README_ROS})")
TF_TOPICS = ("/tf", "/tf_static")


class NodeError(InputError):
    """The node cannot start: ROS 1 is not importable, or no ROS master answers."""


def ros_modules() -> dict[str, ModuleType]:
    """rospy, rosbag, genpy.dynamic and the standard messages, or NodeError saying how to install them."""
    names = {"rospy": "rospy", "rosbag": "rosbag", "dynamic": "genpy.dynamic", "std_msgs": "std_msgs.msg",
             "tf2_msgs": "tf2_msgs.msg", "geometry_msgs": "geometry_msgs.msg", "rosgraph": "rosgraph"}
    out = {}
    for key, name in names.items():
        try:
            out[key] = importlib.import_module(name)
        except ImportError as err:
            raise NodeError(f"fgcalib node needs ROS 1's Python modules, and {name} cannot be imported ({err}): "
                            + INSTALL_HINT) from None
    return out


# --------------------------------------------------------------------------------------------
# What the node received (no ROS needed: the tests drive it with plain values)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Message:
    """One received message as its publisher serialised it."""

    topic: str
    msgtype: str  # e.g. "sensor_msgs/JointState"
    md5: str
    definition: str  # the full .msg text, nested types included (the connection header's)
    data: bytes
    record_ns: int  # receive time (ROS time: the /clock under use_sim_time), what `rosbag record` stores
    stamp: float | None  # s, header stamp of a detection message (scenes are counted on it); None otherwise


@dataclass
class Recording:
    """The messages received so far (thread-safe); ``mark`` is where the data of the next recalibration
    starts (after the last result)."""

    scene_gap: float | None
    messages: list[Message] = field(default_factory=list)
    mark: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _last_detection: float | None = None
    _scenes_since_mark: int = 0

    def add(self, msg: Message) -> None:
        with self._lock:
            self.messages.append(msg)
            if msg.stamp is None:
                return
            last = self._last_detection
            # a new scene as load_dataset splits them: more than scene_gap s without detections
            if last is None or (self.scene_gap is not None and msg.stamp - last > self.scene_gap):
                self._scenes_since_mark += 1
            self._last_detection = msg.stamp if last is None else max(last, msg.stamp)

    def snapshot(self, since_mark: bool) -> list[Message]:
        with self._lock:
            return list(self.messages[self.mark if since_mark else 0:])

    def set_mark(self, at: int) -> None:
        with self._lock:
            self.mark = at
            self._scenes_since_mark = 0

    def scenes_since_mark(self) -> int:
        """Scenes begun since the mark (the one still under way counts)."""
        with self._lock:
            return self._scenes_since_mark

    def __len__(self) -> int:
        with self._lock:
            return len(self.messages)


def write_recording(messages: Sequence[Message], path: Path, rosbag: ModuleType, dynamic: ModuleType,
                    rospy: ModuleType) -> None:
    """A ROS 1 bag of ``messages`` (their original bytes and connection headers), in receive order,
    written next to ``path`` and renamed into place."""
    classes: dict[tuple[str, str], Any] = {}
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    bag = rosbag.Bag(str(tmp), "w")
    try:
        for m in messages:
            key = (m.msgtype, m.md5)
            if key not in classes:
                classes[key] = dynamic.generate_dynamic(m.msgtype, m.definition)[m.msgtype]
            t = rospy.Time(m.record_ns // 1_000_000_000, m.record_ns % 1_000_000_000)
            bag.write(m.topic, (m.msgtype, m.data, m.md5, None, classes[key]), t, raw=True)
    except BaseException:
        bag.close()
        tmp.unlink(missing_ok=True)
        raise
    bag.close()
    os.replace(tmp, path)


# --------------------------------------------------------------------------------------------
# Calibrating a recording (no ROS needed)
# --------------------------------------------------------------------------------------------


def recording_config(cfg: Config, bag: Path) -> Config:
    """The config with its bags replaced by the recording (the first bags entry's group and scene_gap)."""
    first = cfg.bags[0]
    return replace(cfg, bags=(BagConfig(str(bag.resolve()), first.group, first.scene_gap),))


def calibrate_recording(cfg: Config, bag: Path, out_dir: Path, report: bool,
                        parent: Path | None = None, free: Sequence[str] = ()) -> RunResult:
    """``fgcalib run`` on the recording (or, with ``parent``, ``fgcalib recalibrate --from parent --free``),
    result folder written to ``out_dir``."""
    live = recording_config(cfg, bag)
    if parent is None:
        run = pipeline.calibrate(pipeline.prepare(live))
        result_folder.write_result(run, out_dir, report=report)
        return run
    recalibrate.check_options(list(free), False, out_dir, parent)
    session, freed = recalibrate.open_session(live, parent, list(free), None)
    run = recalibrate.recalibrate_held(session, freed)
    recalibrate.write(run, session, out_dir, report=report)
    return run


@dataclass(frozen=True)
class ObjectPosition:
    label: str
    position: tuple[float, float, float]  # m, base frame


def object_positions(run: RunResult) -> list[ObjectPosition]:
    """Every landmark of the result, in objects.csv's order."""
    return [ObjectPosition(str(row[2]), (float(row[3]), float(row[4]), float(row[5])))
            for row in result_folder.object_rows(run)]


def mounts(run: RunResult, folder: Path) -> list[ros_outputs.Mount]:
    """The calibrated fixed joints (camera mounts) for /tf_static, read back from the result's calibrated.urdf
    as static_tf.yaml is (ros_outputs.mounts): what robot_state_publisher on that URDF would publish. Moving
    joints' corrections reach tf through calibrated.urdf and robot_state_publisher only."""
    calibrated = KinematicTree.load(folder / "calibrated.urdf", run.prepared.tree.base_frame, named_in="result folder")
    return ros_outputs.mounts(calibrated, run.offsets.origin)


def next_index(session: Path) -> int:
    """The number of the next result folder in ``session`` (001, 002, ...)."""
    taken = [int(p.name) for p in session.iterdir() if p.name.isdigit()] if session.is_dir() else []
    return max(taken, default=0) + 1


# --------------------------------------------------------------------------------------------
# The ROS side
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class NodeOptions:
    out: Path  # the session folder: NNN/ results, NNN.bag recordings, latest -> NNN
    report: bool = True
    auto_scenes: int = 0  # calibrate by itself once this many scenes have begun since the last result; 0: off
    robot_description: bool = False  # the URDF from the robot_description parameter instead of robot.urdf
    argv: tuple[str, ...] = ()  # ROS remappings and _private:=params


class Node:
    """Subscriptions, triggers and publications around a Recording."""

    def __init__(self, cfg: Config, opts: NodeOptions, ros: dict[str, ModuleType]) -> None:
        self.cfg, self.opts, self.ros = cfg, opts, ros
        self.rospy = ros["rospy"]
        self.recording = Recording(cfg.bags[0].scene_gap)
        self.requests: queue.Queue[tuple[str, tuple[str, ...]]] = queue.Queue()
        self.detection_topics = {c.topic for c in cfg.cameras}
        # (type, md5) of the first detection message: /object_positions is published in that type
        self.detection_class: tuple[str, str] | None = None
        self.last_result: Path | None = None
        self.classes: dict[tuple[str, str], dict[str, Any]] = {}  # (type, md5) -> genpy's classes, nested too

    # -- setup ---------------------------------------------------------------------------------
    def start(self) -> None:
        rospy = self.rospy
        # our own handler (interrupts.py) turns Ctrl-C into KeyboardInterrupt on the main thread
        rospy.init_node(NODE_NAME, argv=["fgcalib", *self.opts.argv], anonymous=False, disable_signals=True)
        auto = int(rospy.get_param("~auto_scenes", self.opts.auto_scenes))
        self.opts = replace(self.opts, auto_scenes=auto)
        if self.opts.robot_description:
            self.cfg = replace(self.cfg, robot=replace(self.cfg.robot, urdf=self.robot_description()))
        topics = list(self.detection_topics)
        if self.cfg.kinematics.source == "joint_states":
            topics.append(self.cfg.kinematics.topic)
        else:
            topics += TF_TOPICS
        for topic in dict.fromkeys(topics):
            rospy.Subscriber(topic, rospy.AnyMsg, self.on_message, callback_args=topic, queue_size=None,
                             tcp_nodelay=True)
        std = self.ros["std_msgs"]
        rospy.Subscriber("~calibrate", std.Empty, lambda _m: self.requests.put(("calibrate", ())))
        rospy.Subscriber("~recalibrate", std.String, self.on_recalibrate)
        self.pub_result = rospy.Publisher("~result", std.String, queue_size=1, latch=True)
        self.pub_status = rospy.Publisher("~status", std.String, queue_size=10, latch=True)
        self.pub_tf = rospy.Publisher("/tf_static", self.ros["tf2_msgs"].TFMessage, queue_size=1, latch=True)
        self.pub_objects: Any = None
        self.status(f"ready: recording {', '.join(dict.fromkeys(topics))}; calibrate with "
                    f"`rostopic pub -1 {rospy.resolve_name('~calibrate')} std_msgs/Empty`")

    def robot_description(self) -> Path:
        """The robot_description parameter (what robot_state_publisher uses) saved in the session folder,
        where the results' manifests can hash it like any input."""
        name = self.rospy.resolve_name("robot_description")
        if not self.rospy.has_param(name):
            raise NodeError(f"--robot-description: the parameter {name} is not set: load the URDF "
                            f"(`rosparam set -t robot.urdf {name}`) or leave the option out to use robot.urdf "
                            "of the config", key="robot_description")
        path = self.opts.out / "robot_description.urdf"
        self.opts.out.mkdir(parents=True, exist_ok=True)
        path.write_text(str(self.rospy.get_param(name)), encoding="utf-8")
        return path

    def status(self, text: str) -> None:
        self.rospy.loginfo(text)
        self.pub_status.publish(self.ros["std_msgs"].String(data=text))

    # -- callbacks (rospy's threads) ---------------------------------------------------------
    def on_message(self, msg: Any, topic: str) -> None:
        header = msg._connection_header
        if header.get("callerid") == self.rospy.get_name():
            return  # our own /tf_static
        msgtype, md5 = header["type"], header["md5sum"]
        stamp = None
        if topic in self.detection_topics:
            cls = self.message_classes(msgtype, md5, header["message_definition"])[msgtype]
            decoded = cls().deserialize(msg._buff)
            if self.detection_class is None:
                self.detection_class = (msgtype, md5)
            head = getattr(decoded, "header", None)
            stamp = None if head is None or head.stamp.is_zero() else head.stamp.to_sec()
        now = self.rospy.get_rostime()
        if stamp is None and topic in self.detection_topics:
            stamp = now.to_sec()
        self.recording.add(Message(topic, msgtype, md5, header["message_definition"], bytes(msg._buff),
                                   int(now.to_nsec()), stamp))
        auto = self.opts.auto_scenes
        if auto and self.recording.scenes_since_mark() > auto:  # the (auto+1)-th begun: auto scenes complete
            self.requests.put(("calibrate", ()))
            self.recording.set_mark(len(self.recording))

    def on_recalibrate(self, msg: Any) -> None:
        joints = tuple(j.strip() for j in str(msg.data).split(",") if j.strip())
        self.requests.put(("recalibrate", joints))

    def message_classes(self, msgtype: str, md5: str, definition: str) -> dict[str, Any]:
        key = (msgtype, md5)
        if key not in self.classes:
            self.classes[key] = self.ros["dynamic"].generate_dynamic(msgtype, definition)
        return self.classes[key]

    # -- the main thread -----------------------------------------------------------------------
    def spin(self) -> None:
        while not self.rospy.is_shutdown():
            try:
                kind, joints = self.requests.get(timeout=0.1)
            except queue.Empty:
                continue
            try:
                self.calibrate(joints if kind == "recalibrate" else None)
            except InputError as err:  # bad data or a bad request: say so and keep recording
                self.status(f"error: {' '.join(str(err).split())}")

    def calibrate(self, free: Sequence[str] | None) -> None:
        ros = self.ros
        messages = self.recording.snapshot(since_mark=free is not None)
        end = len(self.recording)
        if free is not None and self.last_result is None:
            self.status("error: recalibrate needs an earlier result: calibrate first")
            return
        self.opts.out.mkdir(parents=True, exist_ok=True)
        index = next_index(self.opts.out)
        bag = self.opts.out / f"{index:03d}.bag"
        folder = self.opts.out / f"{index:03d}"
        what = "calibrating" if free is None else f"recalibrating {', '.join(free)}"
        self.status(f"{what} on {len(messages)} messages ({bag})")
        write_recording(messages, bag, ros["rosbag"], ros["dynamic"], self.rospy)
        run = calibrate_recording(self.cfg, bag, folder, self.opts.report,
                                  None if free is None else self.last_result, free or ())
        self.last_result = folder
        self.recording.set_mark(end)
        latest = self.opts.out / "latest"
        tmp = self.opts.out / f".latest.{os.getpid()}"
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(folder.name)
        os.replace(tmp, latest)
        self.publish(run, folder)
        self.status(f"wrote {folder}")

    def publish(self, run: RunResult, folder: Path) -> None:
        rospy, geo = self.rospy, self.ros["geometry_msgs"]
        now = rospy.Time.now()
        transforms = []
        for m in mounts(run, folder):
            ts = geo.TransformStamped()
            ts.header.stamp, ts.header.frame_id, ts.child_frame_id = now, m.parent, m.child
            ts.transform.translation = geo.Vector3(*m.xyz)
            ts.transform.rotation = geo.Quaternion(*m.quaternion)
            transforms.append(ts)
        self.pub_tf.publish(self.ros["tf2_msgs"].TFMessage(transforms=transforms))
        if self.detection_class is not None:
            self.publish_objects(run, now)
        self.pub_result.publish(self.ros["std_msgs"].String(
            data=(folder / "calibration.yaml").read_text(encoding="utf-8")))

    def publish_objects(self, run: RunResult, now: Any) -> None:
        """The landmarks as the thesis's DetectedObjectArray (the cameras' type), positions in the base frame;
        vision_msgs detections get none (no type of theirs holds a labelled point in a frame of our choice)."""
        assert self.detection_class is not None
        classes = self.classes[self.detection_class]
        cls = classes[self.detection_class[0]]
        slots = dict(zip(cls.__slots__, cls._slot_types))
        if "objects" not in slots:
            return
        if self.pub_objects is None:
            self.pub_objects = self.rospy.Publisher(ros_outputs.OBJECTS_TOPIC, cls, queue_size=1, latch=True)
        msg = cls()
        if "header" in slots:
            msg.header.stamp, msg.header.frame_id = now, run.prepared.tree.base_frame
        element = classes[slots["objects"].removesuffix("[]")]
        for obj in object_positions(run):
            item = element()
            item.label, item.pos, item.rot = obj.label, list(obj.position), [0.0, 0.0, 0.0]
            msg.objects.append(item)
        self.pub_objects.publish(msg)  # topic ros_outputs.OBJECTS_TOPIC


def run_node(cfg: Config, opts: NodeOptions) -> None:
    """Start the node and serve until shut down (Ctrl-C raises KeyboardInterrupt here)."""
    ros = ros_modules()
    if not ros["rosgraph"].is_master_online():  # rospy.init_node would wait for one forever
        uri = os.environ.get("ROS_MASTER_URI", "http://localhost:11311 (ROS_MASTER_URI unset)")
        raise NodeError(f"no ROS master answers at {uri}: start `roscore` or set ROS_MASTER_URI")
    node = Node(cfg, opts, ros)
    node.start()
    try:
        node.spin()
    finally:
        ros["rospy"].signal_shutdown("fgcalib node leaves")
