"""Reading bags: opening them (bag_info) and streaming their messages as records (read_bag)."""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import yaml
from rosbags.interfaces import Connection
from rosbags.interfaces import TopicInfo as RosbagsTopicInfo
from rosbags.rosbag1 import Reader as Reader1

from fg_calib.bags.decoder import Decoder, bag_typestore
from fg_calib.bags.msgtypes import (
    TF_STATIC_TOPIC,
    TF_TOPIC,
    DetectionKind,
    PoseKind,
    fields_of,
    is_camera_info_type,
    is_detection_type,
    is_pose_type,
    is_tf_type,
    shared_base_store,
)
from fg_calib.bags.plainfile import PlainLayout, layout_of, plain_info, read_plain
from fg_calib.bags.records import (
    NS_PER_S,
    BagError,
    BagInfo,
    CameraInfo,
    DetectionArray,
    JointState,
    PixelDetectionArray,
    PoseDetectionArray,
    Record,
    TfEdge,
    TopicInfo,
    describe_error,
    transform_matrix,
    unit_quaternion_problem,
)
from fg_calib.config import special_file
from fg_calib.schema import YamlLimitError, load_yaml

if TYPE_CHECKING:  # rosbags.rosbag2 (MCAP, sqlite3) is imported when a ROS 2 bag is opened: ≈ 50 ms
    from rosbags.rosbag2 import Reader as Reader2

METADATA_MAX_BYTES = 10_000_000  # a rosbag2 metadata.yaml lists its files and topics: kilobytes, not megabytes

_Handler = Literal["joint", "tf", "thesis", "vision_msgs", "vision_msgs_2d", "camera_info", "vision_poses",
                   "pose_stamped", "pose_array"]
_POSE_HANDLERS = ("vision_poses", "pose_stamped", "pose_array")
_PROGRESS_EVERY = 1000


# --------------------------------------------------------------------------------------------
# Opening bags
# --------------------------------------------------------------------------------------------

_FIX_PATH = "check the bag path in the config (paths are relative to the config file)"


def _resolve(path: Path) -> Path:
    """The path to hand to rosbags for a user-given bag path."""
    path = Path(path)
    kind = special_file(path) if os.path.lexists(path) else None
    if kind is not None:  # opening a FIFO or a device would block forever
        raise BagError(f"bag {path}: it is {kind}, not a regular file or a ROS 2 bag folder; {_FIX_PATH}",
                       file=path)
    if not path.exists():
        raise BagError(f"bag {path}: no such file or directory; {_FIX_PATH}", file=path)
    if path.is_dir():
        odd = [(p, k) for p in sorted(path.iterdir()) if (k := special_file(p)) is not None]
        if odd:
            raise BagError(f"bag {path}: its {odd[0][0].name} is {odd[0][1]}: a ROS 2 bag folder must hold regular "
                           "files; replace it by the file or remove it", file=path)
        if (path / "metadata.yaml").is_file():
            _check_metadata(path)
            return path
        storage_files = sorted(p for p in path.iterdir() if p.suffix in (".mcap", ".db3"))
        if len(storage_files) == 1:
            # A recording that was killed before rosbag2 wrote metadata.yaml: the storage
            # file alone is readable.
            return storage_files[0]
        raise BagError(
            f"bag {path}: directory is not a ROS2 bag (no metadata.yaml and "
            f"{len(storage_files)} .mcap/.db3 files); point the config at a ROS1 .bag file, "
            "a ROS2 bag directory, or a single .mcap/.db3 file", file=path
        )
    if path.suffix == ".bag":
        _check_indexed(path)
        return path
    if path.name.endswith(".bag.active"):
        raise _interrupted(path, "it is still named .bag.active")
    if path.suffix in (".mcap", ".db3"):
        # Inside a bag directory, read the directory: metadata.yaml covers split files and
        # compression. rosbags (>= 0.10) also reads a bare .mcap/.db3 file without it.
        if (path.parent / "metadata.yaml").is_file():
            return path.parent
        return path
    raise BagError(
        f"bag {path}: unknown bag format {path.suffix!r}; expected a ROS1 .bag file, a ROS2 "
        "bag directory, or a .mcap/.db3 file; " + _FIX_PATH, file=path
    )


_ROS1_MAGIC = b"#ROSBAG V2.0\n"


def _interrupted(path: Path, why: str) -> BagError:
    """`rosbag record` writes the index at a clean stop and renames X.bag.active to X.bag; a killed
    recording has neither. `rosbag reindex` rebuilds the index in place (keeping the name)."""
    final = path.name.removesuffix(".active")
    rename = f", rename it to {final}" if path.name != final else ""
    return BagError(f"bag {path}: the recording was interrupted ({why}): run "
                    f"`rosbag reindex {path}`{rename} and use the reindexed file", file=path)


def _check_indexed(path: Path) -> None:
    """A ROS1 bag whose header's index_pos is 0 was never closed by its recorder."""
    try:
        with path.open("rb") as f:
            head = f.read(4096)
    except OSError:
        return  # opening reports it, with the reason
    at = head.find(b"index_pos=")
    if (head.startswith(_ROS1_MAGIC) and at >= 0 and len(head) >= at + 18
            and int.from_bytes(head[at + 10:at + 18], "little") == 0):
        raise _interrupted(path, "it has no index")


def _check_metadata(path: Path) -> None:
    """rosbags parses metadata.yaml without bounds (an alias bomb there takes minutes and gigabytes):
    parse it bounded first; other faults are left to rosbags, which names them better."""
    try:
        load_yaml(path / "metadata.yaml", METADATA_MAX_BYTES)
    except YamlLimitError as err:
        raise BagError(f"bag {path}: metadata.yaml: {err}", file=path) from None
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        pass


def _storage_of(resolved: Path) -> str:
    if resolved.suffix == ".bag":
        return "ros1"
    if resolved.is_dir():
        try:
            meta = load_yaml(resolved / "metadata.yaml", METADATA_MAX_BYTES)
            ident = meta["rosbag2_bagfile_information"]["storage_identifier"]
            if ident in ("sqlite3", "mcap"):
                return str(ident)
        except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError):
            pass  # rosbags reports the broken metadata itself, with a better message
        return "mcap" if any(resolved.glob("*.mcap*")) else "sqlite3"
    return "mcap" if resolved.suffix == ".mcap" else "sqlite3"


class OpenBag:
    """One open bag: rosbags' reader of its storage (rosbag1, or rosbag2: sqlite3 / MCAP) and the
    typestore of its definitions. What rosbags' AnyReader does for one bag, with the typestore shared
    between bags of the same definitions (``bag_typestore``) instead of parsed again for every bag:
    AnyReader spent ≈ 35 ms opening each demo bag, the storage reader ≈ 1 ms."""

    def __init__(self, path: Path) -> None:
        self.is2 = path.suffix != ".bag"
        self.reader: Reader1 | Reader2
        if self.is2:
            from rosbags.rosbag2 import Reader

            self.reader = Reader(path)
        else:
            self.reader = Reader1(path)
        self.connections: list[Connection] = []

    def open(self) -> None:
        self.reader.open()
        try:
            self.connections = list(self.reader.connections)
            # the fallback typestore is used only when the bag stores no definitions at all
            # (rosbag2 sqlite3 bags before Iron); otherwise the bag's own are parsed
            self.typestore = bag_typestore(self.is2, self.connections, lambda: shared_base_store(not self.is2))
        except BaseException:
            with contextlib.suppress(Exception):
                self.reader.close()
            raise

    def close(self) -> None:
        self.reader.close()

    @property
    def message_count(self) -> int:
        return int(self.reader.message_count)

    @property
    def start_time(self) -> int:
        return int(self.reader.start_time)  # ns

    @property
    def end_time(self) -> int:
        return int(self.reader.end_time)  # ns, one after the last message

    @property
    def topics(self) -> dict[str, RosbagsTopicInfo]:
        return dict(self.reader.topics)

    def messages(self, connections: Sequence[Connection]) -> Iterator[tuple[Connection, int, bytes]]:
        """(connection, record time in ns, raw message) of ``connections``, in record-time order."""
        return self.reader.messages(connections=list(connections))


@contextmanager
def _open(path: Path) -> Iterator[tuple[OpenBag, Path]]:
    resolved = _resolve(path)
    ros1 = resolved.suffix == ".bag"
    try:
        if not resolved.exists():
            raise FileNotFoundError(f"The following paths are missing: {[resolved]!r}")
        reader = OpenBag(resolved)
        reader.open()
    except Exception as err:  # rosbags raises many types for unreadable input
        raise BagError(
            f"bag {path}: cannot open it as a {'ROS1' if ros1 else 'ROS2'} bag "
            f"({describe_error(err)}); the file is not a bag or is corrupt: re-record it, repair it "
            "(`rosbag reindex` / `ros2 bag reindex` for an interrupted recording), or remove it "
            "from the config", file=path
        ) from err
    try:
        yield reader, resolved
    finally:
        with contextlib.suppress(Exception):  # closing a read-only bag cannot lose data
            reader.close()


def _topic_table(reader: OpenBag) -> dict[str, TopicInfo]:
    types: dict[str, set[str]] = {}
    counts: dict[str, int] = {}
    for conn in reader.connections:
        types.setdefault(conn.topic, set()).add(conn.msgtype)
    for name, info in reader.topics.items():
        counts[name] = int(info.msgcount)
    return {
        name: TopicInfo(name, " | ".join(sorted(types[name])), counts.get(name, 0))
        for name in sorted(types)
    }


def _start_end(reader: OpenBag, count: int) -> tuple[float, float]:
    if count == 0:
        return 0.0, 0.0
    # rosbags reports the end as one nanosecond after the last message (all storages).
    return int(reader.start_time) / NS_PER_S, (int(reader.end_time) - 1) / NS_PER_S


def bag_info(path: Path, plain: PlainLayout | None = None) -> BagInfo:
    """Topics, types, counts and time span of a bag, without reading messages; of a plain-file dataset
    (``plain``, or a .yaml/.yml/.csv path: bags/plainfile.py) the same from its samples."""
    plain = plain or layout_of(path)
    if plain is not None:
        return plain_info(path, plain)
    with _open(path) as (reader, resolved):
        try:
            count = int(reader.message_count)
            topics = _topic_table(reader)
            start, end = _start_end(reader, count)
        except Exception as err:
            raise BagError(f"bag {path}: cannot read its index ({describe_error(err)})", file=path) from err
    return BagInfo(Path(path), _storage_of(resolved), topics, start, end, count)


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


def header_stamp(header: Any, record_ns: int) -> float:
    """A message's time (every record's ``t``): its header stamp in seconds; the record time when there is
    no header or it is zero."""
    if header is None:
        return record_ns / NS_PER_S
    sec, nsec = int(header.stamp.sec), int(header.stamp.nanosec)
    if sec == 0 and nsec == 0:
        return record_ns / NS_PER_S
    return sec + nsec / NS_PER_S


def _frame(header: Any) -> str | None:
    if header is None:
        return None
    frame = str(header.frame_id).lstrip("/")
    return frame or None


def _joint_state(msg: Any, record_ns: int, where: str) -> JointState:
    names = tuple(str(n) for n in msg.name)
    positions = np.array(msg.position, dtype=np.float64)
    if positions.shape != (len(names),):
        raise BagError(
            f"{where}: JointState has {len(names)} names but {positions.size} positions; "
            "kinematics needs one position per joint: record the driver's full joint_states "
            "topic or use kinematics.source: tf"
        )
    return JointState(header_stamp(msg.header, record_ns), names, positions)


def _tf_edges(msg: Any, record_ns: int, static: bool, where: str) -> Iterator[TfEdge]:
    for ts in msg.transforms:
        parent = str(ts.header.frame_id).lstrip("/")
        child = str(ts.child_frame_id).lstrip("/")
        try:
            matrix = transform_matrix(ts.transform.translation, ts.transform.rotation)
        except ValueError as err:
            raise BagError(
                f"{where}: transform {parent} -> {child}: {err}; fix the publisher of this "
                "transform or drop the bag"
            ) from err
        yield TfEdge(header_stamp(ts.header, record_ns), parent, child, matrix, static)


def _thesis_items(msg: Any) -> tuple[list[str], list[Any], list[float]]:
    objects = list(msg.objects)
    return [str(o.label) for o in objects], [o.pos for o in objects], [1.0] * len(objects)


def _best_result(results: Sequence[Any]) -> tuple[str, float]:
    best_label, best_score = "", -math.inf
    for res in results:
        hyp = getattr(res, "hypothesis", res)  # 4.x nests id/score in `hypothesis`
        label = str(getattr(hyp, "class_id", getattr(hyp, "id", "")))
        score = float(hyp.score)
        if score > best_score:
            best_label, best_score = label, score
    return best_label, (best_score if results else 1.0)


def _vision_items(msg: Any) -> tuple[list[str], list[Any], list[float]]:
    labels, positions, scores = [], [], []
    for det in msg.detections:
        label, score = _best_result(list(det.results))
        p = det.bbox.center.position
        labels.append(label)
        positions.append((p.x, p.y, p.z))
        scores.append(score)
    return labels, positions, scores


def _detection_array(
    msg: Any, kind: DetectionKind, topic: str, record_ns: int, where: str
) -> DetectionArray:
    header = getattr(msg, "header", None)
    labels, raw_positions, raw_scores = (
        _thesis_items(msg) if kind == "thesis" else _vision_items(msg)
    )
    try:  # one conversion for the whole message; the per-detection loop only to name a bad one
        positions = np.array(raw_positions, dtype=np.float64).reshape(len(labels), 3)
    except ValueError:
        positions = np.zeros((len(labels), 3), dtype=np.float64)
        for i, pos in enumerate(raw_positions):
            vec = np.asarray(pos, dtype=np.float64).reshape(-1)
            if vec.shape != (3,):
                raise BagError(f"{where}: detection {labels[i]!r} has {vec.size} coordinates, not 3",
                               topic=topic) from None
            positions[i] = vec
    stamp = header_stamp(header, record_ns)
    bad = ~np.isfinite(positions).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise BagError(
            f"{where}: detection {labels[i]!r} at t={stamp:.6f} s has a non-finite position "
            f"{positions[i].tolist()}; fix the detector output or filter such detections out "
            "before recording", topic=topic,
        )
    return DetectionArray(
        stamp, topic, _frame(header), tuple(labels), positions,
        np.asarray(raw_scores, dtype=np.float64).reshape(-1),
    )


def _result_score(result: Any) -> float:
    return float(getattr(result, "hypothesis", result).score)  # 4.x nests the score in `hypothesis`


def _pose_items(msg: Any, kind: PoseKind) -> tuple[list[str], list[Any], list[float]]:
    """(labels, geometry_msgs/Pose objects, scores) of a pose message. PoseStamped's one pose is labelled "0",
    PoseArray's poses by their index: cameras[].labels names them."""
    if kind == "pose_stamped":
        return ["0"], [msg.pose], [1.0]
    if kind == "pose_array":
        return [str(i) for i in range(len(msg.poses))], list(msg.poses), [1.0] * len(msg.poses)
    labels, poses, scores = [], [], []
    for det in msg.detections:
        results = list(det.results)
        label, score = _best_result(results)
        best = max(results, key=_result_score) if results else None
        labels.append(label)
        poses.append(best.pose.pose if best is not None else det.bbox.center)
        scores.append(score)
    return labels, poses, scores


def _pose_array(msg: Any, kind: PoseKind, topic: str, record_ns: int, where: str) -> PoseDetectionArray:
    header = getattr(msg, "header", None)
    labels, raw, scores = _pose_items(msg, kind)
    stamp = header_stamp(header, record_ns)
    poses = np.zeros((len(raw), 4, 4), dtype=np.float64)
    for i, (label, pose) in enumerate(zip(labels, raw)):
        p, o = pose.position, pose.orientation
        position = np.array([p.x, p.y, p.z], dtype=np.float64)
        problem = ("its position (x, y, z) = " f"{tuple(position.tolist())} is not finite"
                   if not np.isfinite(position).all() else unit_quaternion_problem(o.w, o.x, o.y, o.z))
        if problem is not None:
            raise BagError(f"{where}: pose {label!r} at t={stamp:.6f} s: {problem}; fix the publisher (a pose needs "
                           "a finite position and a unit quaternion) or filter such poses out before recording",
                           topic=topic)
        poses[i] = transform_matrix(p, o)
    return PoseDetectionArray(stamp, topic, _frame(header), tuple(labels), poses,
                              np.asarray(scores, dtype=np.float64).reshape(-1))
def _pixel_items(msg: Any) -> tuple[list[str], list[tuple[float, float]], list[tuple[float, float]], list[float]]:
    """Labels, bbox centres, the best result's pose position (NaN without one) and scores of a Detection2DArray
    (ROS 1: the centre a geometry_msgs/Pose2D x, y; ROS 2 4.x: vision_msgs/Pose2D's position x, y)."""
    labels, centres, points, scores = [], [], [], []
    for det in msg.detections:
        results = list(det.results)
        label, score = _best_result(results)
        c = det.bbox.center
        c = getattr(c, "position", c)
        labels.append(label)
        centres.append((float(c.x), float(c.y)))
        if results:
            p = max(results, key=_result_score).pose.pose.position
            points.append((float(p.x), float(p.y)))
        else:
            points.append((math.nan, math.nan))
        scores.append(score)
    return labels, centres, points, scores


def _pixel_detection_array(msg: Any, topic: str, record_ns: int, where: str) -> PixelDetectionArray:
    header = getattr(msg, "header", None)
    labels, centres, points, scores = _pixel_items(msg)
    pixels = np.array(centres, dtype=np.float64).reshape(len(labels), 2)
    stamp = header_stamp(header, record_ns)
    bad = ~np.isfinite(pixels).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise BagError(f"{where}: 2-D detection {labels[i]!r} at t={stamp:.6f} s has a non-finite bbox centre "
                       f"{pixels[i].tolist()} px; fix the detector output or filter such detections out before "
                       "recording", topic=topic)
    return PixelDetectionArray(stamp, topic, _frame(header), tuple(labels), pixels,
                               np.array(points, dtype=np.float64).reshape(len(labels), 2),
                               np.asarray(scores, dtype=np.float64).reshape(-1))


def _camera_info(msg: Any, topic: str, record_ns: int) -> CameraInfo:
    d = getattr(msg, "D", None)
    k = getattr(msg, "K", None)
    p = getattr(msg, "P", None)
    return CameraInfo(header_stamp(msg.header, record_ns), topic, _frame(msg.header), int(msg.width),
                      int(msg.height), str(msg.distortion_model),
                      np.array(msg.d if d is None else d, dtype=np.float64).reshape(-1),
                      np.array(msg.k if k is None else k, dtype=np.float64).reshape(3, 3),
                      np.array(msg.p if p is None else p, dtype=np.float64).reshape(3, 4))


@dataclass(frozen=True)
class _Plan:
    """What to do with each selected connection."""

    connections: tuple[Connection, ...]
    handler: Mapping[str, _Handler]  # what each selected topic holds
    total: int


def _missing_topic(path: Path, topic: str, what: str, topics: Mapping[str, TopicInfo]) -> BagError:
    listing = ", ".join(f"{t.name} [{t.msgtype}]" for t in topics.values()) or "none"
    return BagError(
        f"bag {path}: {what} topic {topic!r} is not in the bag; fix the topic in the config. "
        f"The bag has: {listing}", file=path, topic=topic
    )


def _check_type(
    path: Path, topic: str, msgtypes: set[str], ok: Callable[[str], bool], expected: str
) -> None:
    bad = sorted(t for t in msgtypes if not ok(t))
    if bad:
        raise BagError(
            f"bag {path}: topic {topic!r} has type {', '.join(bad)}, expected {expected}; "
            "fix the topic in the config", file=path, topic=topic
        )


def _plan(
    path: Path,
    reader: OpenBag,
    decoder: Decoder,
    joint_topic: str | None,
    tf: bool,
    detection_topics: Sequence[str],
    on_absent: Callable[[BagError], None] | None = None,
    pose_topics: Sequence[str] = (),
    camera_info_topics: Sequence[str] = (),
) -> _Plan:
    topics = _topic_table(reader)
    by_topic: dict[str, set[str]] = {}
    for conn in reader.connections:
        by_topic.setdefault(conn.topic, set()).add(conn.msgtype)
    store = decoder.store
    handler: dict[str, _Handler] = {}

    if joint_topic is not None:
        if joint_topic not in by_topic:
            raise _missing_topic(path, joint_topic, "joint state", topics)
        _check_type(
            path, joint_topic, by_topic[joint_topic],
            lambda t: t == "sensor_msgs/msg/JointState", "sensor_msgs/JointState",
        )
        handler[joint_topic] = "joint"

    if tf:
        handler.update(_tf_handlers(path, store, by_topic, topics))
    points = [t for t in detection_topics if t not in set(pose_topics)]
    found = _detection_handlers(path, store, by_topic, topics, points, on_absent)
    found.update(_pose_handlers(path, store, by_topic, topics, pose_topics, on_absent))
    for topic, kind in found.items():
        if topic in handler:
            raise BagError(f"bag {path}: topic {topic!r} is configured twice; fix the config", file=path, topic=topic)
        handler[topic] = kind
    for topic in dict.fromkeys(camera_info_topics):
        # a bag without the topic is fine (the intrinsics are read once, from any bag): the caller
        # names a topic that no bag has
        if topic not in by_topic:
            continue
        _check_type(path, topic, by_topic[topic], lambda t: is_camera_info_type(store, t), "sensor_msgs/CameraInfo")
        if topic in handler:
            raise BagError(f"bag {path}: topic {topic!r} is configured twice; fix the config", file=path, topic=topic)
        handler[topic] = "camera_info"

    conns = tuple(c for c in reader.connections if c.topic in handler)
    total = sum(topics[t].count for t in handler)
    return _Plan(conns, handler, total)


def _tf_handlers(path: Path, store: Any, by_topic: dict[str, set[str]], topics: dict[str, TopicInfo]
                 ) -> dict[str, _Handler]:
    """/tf and /tf_static, whichever the bag has (at least one, of the TFMessage shape)."""
    present = [t for t in (TF_TOPIC, TF_STATIC_TOPIC) if t in by_topic]
    if not present:
        listing = ", ".join(topics) or "none"
        raise BagError(
            f"bag {path}: has neither {TF_TOPIC} nor {TF_STATIC_TOPIC}, which reading "
            "transforms needs; record /tf and /tf_static, or use kinematics.source: "
            f"joint_states in the config. The bag has: {listing}", file=path
        )
    for topic in present:
        _check_type(path, topic, by_topic[topic], lambda t: is_tf_type(store, t), "tf2_msgs/TFMessage")
    return {topic: "tf" for topic in present}


def _present(path: Path, by_topic: Mapping[str, set[str]], topics: Mapping[str, TopicInfo], wanted: Sequence[str],
             what: str, on_absent: Callable[[BagError], None] | None) -> list[str]:
    """The ``wanted`` topics the bag has (each once, in order); a missing one raises its BagError, or goes to
    ``on_absent`` when given."""
    out = []
    for topic in dict.fromkeys(wanted):
        if topic in by_topic:
            out.append(topic)
            continue
        error = _missing_topic(path, topic, what, topics)
        if on_absent is None:
            raise error
        on_absent(error)
    return out


def _detection_handlers(path: Path, store: Any, by_topic: dict[str, set[str]], topics: dict[str, TopicInfo],
                        detection_topics: Sequence[str], on_absent: Callable[[BagError], None] | None = None,
                        ) -> dict[str, _Handler]:
    """Each configured detection topic and the one detection kind its message type has."""
    out: dict[str, _Handler] = {}
    for topic in _present(path, by_topic, topics, detection_topics, "detection", on_absent):
        kinds = {is_detection_type(store, t) for t in by_topic[topic]}
        if None in kinds or len(kinds) != 1:
            raise _unrecognised_detections(path, store, topic, sorted(by_topic[topic]))
        kind = kinds.pop()
        assert kind is not None
        out[topic] = kind
    return out


def _pose_handlers(path: Path, store: Any, by_topic: dict[str, set[str]], topics: dict[str, TopicInfo],
                   pose_topics: Sequence[str], on_absent: Callable[[BagError], None] | None = None,
                   ) -> dict[str, _Handler]:
    """Each configured pose topic and the one pose shape its message type has."""
    out: dict[str, _Handler] = {}
    for topic in _present(path, by_topic, topics, pose_topics, "pose", on_absent):
        kinds = {is_pose_type(store, t) for t in by_topic[topic]}
        if None in kinds or len(kinds) != 1:
            types = sorted(by_topic[topic])
            raise BagError(
                f"bag {path}: pose topic {topic!r} has type {', '.join(types)} (fields: "
                f"{', '.join(fields_of(store, types[0])) or 'none the bag defines'}), expected one of "
                "vision_msgs/Detection3DArray (results[].pose with orientation), geometry_msgs/PoseStamped, "
                "geometry_msgs/PoseArray; fix the camera's topic or observation in the config", file=path,
                topic=topic)
        kind = kinds.pop()
        assert kind is not None
        out[topic] = kind
    return out


_SHAPES = ("the thesis's DetectedObjectArray {[Header header] DetectedObject[] objects {string label, "
           "float64[3] pos, ...}} or vision_msgs/Detection3DArray (ROS 2 4.x: results[].hypothesis.class_id/score; "
           "ROS 1 noetic / ROS 2 foxy: results[].id/score; the position in detections[].bbox.center) or "
           "vision_msgs/Detection2DArray (the pixel in detections[].bbox.center)")


def _unrecognised_detections(path: Path, store: Any, topic: str, msgtypes: list[str]) -> BagError:
    """Which shape the topic's type lacks: the type's name alone can be right while its layout is not."""
    if len(msgtypes) > 1:
        detail = (f"the topic was recorded with {len(msgtypes)} different types ({', '.join(msgtypes)}); "
                  "record one detection type per topic")
    else:
        fields = ", ".join(f"{name}" for name in fields_of(store, msgtypes[0])) or "none the bag defines"
        detail = (f"its type {msgtypes[0]} (fields: {fields}) does not have the layout fg_calib reads: "
                  f"expected {_SHAPES}; fix the camera's topic in the config, or convert the messages")
    return BagError(f"bag {path}: detection topic {topic!r}: {detail}", file=path, topic=topic)


def _record(msg: Any, kind: _Handler, topic: str, record_ns: int, where: str) -> Iterator[Record]:
    if kind == "joint":
        yield _joint_state(msg, record_ns, where)
    elif kind == "tf":
        yield from _tf_edges(msg, record_ns, topic == TF_STATIC_TOPIC, where)
    elif kind == "vision_poses" or kind == "pose_stamped" or kind == "pose_array":
        yield _pose_array(msg, kind, topic, record_ns, where)
    elif kind == "camera_info":
        yield _camera_info(msg, topic, record_ns)
    elif kind == "vision_msgs_2d":
        yield _pixel_detection_array(msg, topic, record_ns, where)
    else:
        yield _detection_array(msg, kind, topic, record_ns, where)


def _raw_messages(path: Path, reader: OpenBag, plan: _Plan) -> Iterator[tuple[Connection, int, bytes]]:
    """The bag's messages with rosbags' exceptions turned into BagError."""
    stream = reader.messages(connections=list(plan.connections))
    while True:
        try:
            item = next(stream)
        except StopIteration:
            return
        except Exception as err:
            raise BagError(
                f"bag {path}: reading messages failed ({describe_error(err)}); the bag is truncated "
                "or corrupt: re-record it, or try `rosbag reindex` (ROS1) / `ros2 bag reindex` "
                "(ROS2)", file=path
            ) from err
        yield item


def read_bag(
    path: Path,
    *,
    joint_topic: str | None,
    tf: bool,
    detection_topics: Sequence[str],
    progress: Callable[[int, int], None] | None = None,
    on_absent_detections: Callable[[BagError], None] | None = None,
    plain: PlainLayout | None = None,
    known_joints: Collection[str] | None = None,
    pose_topics: Sequence[str] = (),
    camera_info_topics: Sequence[str] = (),
    pixel_topics: Sequence[str] = (),
) -> Iterator[Record]:
    """Stream joint states, tf edges and detections of a bag in record-time order.

    One TfEdge per transform of every TFMessage on /tf and /tf_static. `progress(done, total)`
    is called every ~1000 messages of the selected topics and once at the end.
    Raises BagError for unreadable bags, empty bags, absent topics and unusable messages; being
    a generator, it raises them when iteration starts, not at the call. With `on_absent_detections`, a
    detection topic the bag lacks is handed to it (as the BagError it would raise) and skipped instead:
    `rosbag record --split` writes a topic's connection only into the splits its messages fall in (an empty
    bag goes the same way).

    A plain-file dataset (``plain``, or a .yaml/.yml/.csv path) is read by bags/plainfile.py into the same
    records; ``pose_topics`` (the topics of detection_topics that cameras[].observation: pose reads) give
    PoseDetectionArray records (bags: vision_msgs/Detection3DArray results[].pose, geometry_msgs/PoseStamped or
    PoseArray). ``known_joints`` (the robot's joints) then makes a joint name it lacks an error, as a plain file
    names its joints by hand (a bag's joint_states may carry other devices' joints). ``camera_info_topics``:
    sensor_msgs/CameraInfo topics to read where the bag has
    them (a bag without one is not an error: the caller checks that some bag had it). ``pixel_topics``: the
    2-D cameras' topics, which a plain file's observations must give as pixels (a bag's messages say their kind).
    """
    path = Path(path)
    plain = plain or layout_of(path)
    if plain is not None:
        yield from read_plain(path, plain, tf=tf, detection_topics=detection_topics, progress=progress,
                              on_absent_detections=on_absent_detections, known_joints=known_joints,
                              pose_topics=pose_topics, pixel_topics=pixel_topics)
        return
    with _open(path) as (reader, _resolved):
        if int(reader.message_count) == 0:
            empty = BagError(f"bag {path}: contains no messages; re-record it or remove it from "
                             "the config", file=path)
            if on_absent_detections is None:
                raise empty
            on_absent_detections(empty)  # an empty split of a split recording: nothing to read
            return
        detection_topics = list(dict.fromkeys([*detection_topics, *pose_topics]))
        wanted = {joint_topic, *detection_topics, *camera_info_topics, *((TF_TOPIC, TF_STATIC_TOPIC) if tf else ())}
        msgtypes = {c.msgtype for c in reader.connections if c.topic in wanted}
        try:
            decoder = Decoder(reader, msgtypes)
        except Exception as err:
            raise BagError(f"bag {path}: its message definitions are unusable "
                           f"({describe_error(err)})", file=path) from err
        plan = _plan(path, reader, decoder, joint_topic, tf, detection_topics, on_absent_detections, pose_topics,
                     camera_info_topics)
        done = 0
        for conn, record_ns, raw in _raw_messages(path, reader, plan):
            where = f"bag {path}, topic {conn.topic!r}, t={record_ns / NS_PER_S:.6f} s"
            try:
                msg = decoder(raw, conn.msgtype)
            except Exception as err:
                raise BagError(
                    f"{where}: cannot decode {conn.msgtype} ({describe_error(err)}); the message "
                    "definition does not match the data: record the bag with its message "
                    "definitions (ROS2 Iron or later, or MCAP) or fix the message package",
                    file=path, topic=conn.topic,
                ) from err
            yield from _record(msg, plan.handler[conn.topic], conn.topic, record_ns, where)
            done += 1
            if progress is not None and done % _PROGRESS_EVERY == 0:
                progress(done, plan.total)
        if progress is not None:
            progress(done, plan.total)
