"""ROS bag input/output: the only module of fg_calib that imports rosbags.

Reading turns joint states, tf and detection messages of ROS1 ``.bag`` files and ROS2 bag
directories (sqlite3 or MCAP) into plain records (:class:`JointState`, :class:`TfEdge`,
:class:`DetectionArray`). Writing (:class:`BagWriter`) produces bags the way a real robot records
them, for the simulator and the tests.

Every failure that a user can cause (wrong path, wrong topic, corrupt bag, odd message type) is
raised as :class:`BagError` with a message that names the file and topic and says what to fix;
no rosbags exception escapes this module.
"""

from __future__ import annotations

import math
import shutil
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Connection, Nodetype
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

__all__ = [
    "BagError",
    "BagInfo",
    "BagWriter",
    "DetectionArray",
    "JointState",
    "TfEdge",
    "TopicInfo",
    "bag_info",
    "is_detection_type",
    "matrix_to_quaternion",
    "quaternion_to_matrix",
    "read_bag",
]

Storage = Literal["ros1", "sqlite3", "mcap"]
DetectionKind = Literal["thesis", "vision_msgs"]
_Handler = Literal["joint", "tf", "thesis", "vision_msgs"]

TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
_PROGRESS_EVERY = 1000
_NS = 1_000_000_000
# rosbag2 metadata version 8 (Iron/Jazzy) is the newest one that ROS distributions before Kilted
# read; rosbags stores message definitions with either 8 or 9, so nothing is lost.
_ROS2_VERSION: Literal[8, 9] = 8
_ROS2_STORE = Stores.ROS2_JAZZY
_ROS1_STORE = Stores.ROS1_NOETIC


class BagError(Exception):
    """A bag cannot be read or written; the message names the file/topic and the fix."""


# --------------------------------------------------------------------------------------------
# Records
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class JointState:
    stamp: float  # s, header stamp (record time if the header stamp is zero)
    names: tuple[str, ...]
    positions: np.ndarray  # float64, shape (n,)


@dataclass(frozen=True)
class TfEdge:
    stamp: float  # s
    parent: str  # frame ids with any leading '/' stripped
    child: str
    transform: np.ndarray  # 4x4 float64, parent_T_child
    static: bool  # came from /tf_static


@dataclass(frozen=True)
class DetectionArray:
    stamp: float  # s; header stamp, or the record time without a header (or with a zero stamp)
    topic: str
    frame: str | None  # header.frame_id without leading '/'; None without header or frame_id
    labels: tuple[str, ...]
    positions: np.ndarray  # (n, 3) float64, metres, in `frame`
    scores: np.ndarray  # (n,) float64; 1.0 where the message type has no score


@dataclass(frozen=True)
class TopicInfo:
    name: str
    msgtype: str  # ' | '-joined when one topic carries several types
    count: int


@dataclass(frozen=True)
class BagInfo:
    path: Path
    storage: str  # 'ros1' | 'sqlite3' | 'mcap'
    topics: dict[str, TopicInfo]
    start: float  # s, record time of the first message (0.0 for an empty bag)
    end: float  # s, record time of the last message (0.0 for an empty bag)
    message_count: int


Record = JointState | TfEdge | DetectionArray


# --------------------------------------------------------------------------------------------
# Rotation helpers (numpy only; used in both directions so a round trip is exact)
# --------------------------------------------------------------------------------------------


def quaternion_to_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    """3x3 rotation of the quaternion (x, y, z, w), normalised first."""
    q = np.array([x, y, z, w], dtype=np.float64)
    norm = float(np.linalg.norm(q))
    if not math.isfinite(norm) or norm < 1e-12:
        raise ValueError(f"quaternion {tuple(q)} has no direction (zero or non-finite)")
    x, y, z, w = q / norm
    return np.array(
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
            [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
            [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
        ],
        dtype=np.float64,
    )


def matrix_to_quaternion(rot: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w), w >= 0, of a 3x3 rotation matrix."""
    m = np.asarray(rot, dtype=np.float64)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    # Shepperd's method: divide by the largest of the four candidates, so no precision is lost
    # near 180-degree rotations.
    if trace > max(m[0, 0], m[1, 1], m[2, 2]):
        s = 2.0 * math.sqrt(max(1.0 + trace, 0.0))
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4.0]
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        s = 2.0 * math.sqrt(max(1.0 + m[0, 0] - m[1, 1] - m[2, 2], 0.0))
        q = [s / 4.0, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] >= m[2, 2]:
        s = 2.0 * math.sqrt(max(1.0 - m[0, 0] + m[1, 1] - m[2, 2], 0.0))
        q = [(m[0, 1] + m[1, 0]) / s, s / 4.0, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(max(1.0 - m[0, 0] - m[1, 1] + m[2, 2], 0.0))
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4.0, (m[1, 0] - m[0, 1]) / s]
    qa = np.asarray(q, dtype=np.float64)
    qa /= np.linalg.norm(qa)
    if qa[3] < 0.0:
        qa = -qa  # one canonical sign, so equal inputs give equal bytes
    return float(qa[0]), float(qa[1]), float(qa[2]), float(qa[3])


def _transform_matrix(translation: Any, rotation: Any) -> np.ndarray:
    out = np.eye(4, dtype=np.float64)
    out[:3, :3] = quaternion_to_matrix(rotation.x, rotation.y, rotation.z, rotation.w)
    out[:3, 3] = (translation.x, translation.y, translation.z)
    return out


# --------------------------------------------------------------------------------------------
# Message types: known shapes and recognition by fields
# --------------------------------------------------------------------------------------------

_TF2_MSGS = {"tf2_msgs/msg/TFMessage": "geometry_msgs/TransformStamped[] transforms"}

# ROS2 vision_msgs 4.x (Humble and later); no builtin typestore has it.
_VISION_MSGS = {
    "vision_msgs/msg/Detection3DArray": "std_msgs/Header header\nDetection3D[] detections",
    "vision_msgs/msg/Detection3D": (
        "std_msgs/Header header\nObjectHypothesisWithPose[] results\nBoundingBox3D bbox\nstring id"
    ),
    "vision_msgs/msg/ObjectHypothesisWithPose": (
        "ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose"
    ),
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score",
    "vision_msgs/msg/BoundingBox3D": "geometry_msgs/Pose center\ngeometry_msgs/Vector3 size",
}
_VISION_ARRAY = "vision_msgs/msg/Detection3DArray"


def _thesis_msgs(package: str, header: bool) -> dict[str, str]:
    array = ("std_msgs/Header header\n" if header else "") + "DetectedObject[] objects"
    return {
        f"{package}/msg/DetectedObjectArray": array,
        f"{package}/msg/DetectedObject": "string label\nfloat64[3] pos\nfloat64[3] rot",
    }


def _register_msgs(store: Typestore, msgs: Mapping[str, str]) -> None:
    types: dict[str, Any] = {}
    for name, text in msgs.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)


def _base_store(ros1: bool) -> Typestore:
    """A builtin typestore plus the types fg_calib reads or writes that it lacks."""
    store = get_typestore(_ROS1_STORE if ros1 else _ROS2_STORE)
    if ros1:
        _register_msgs(store, _TF2_MSGS)
    _register_msgs(store, _VISION_MSGS)
    return store


FieldDesc = tuple[Any, Any]


def _fields(store: Typestore, typename: str) -> dict[str, FieldDesc]:
    fielddefs = store.fielddefs.get(typename)
    return {} if fielddefs is None else dict(fielddefs[1])


def _sub(desc: FieldDesc | None) -> str | None:
    """Type name of a nested message field."""
    if desc is not None and desc[0] == Nodetype.NAME:
        return str(desc[1])
    return None


def _seq_of(desc: FieldDesc | None) -> str | None:
    """Element type name of a sequence-of-messages field."""
    if desc is not None and desc[0] == Nodetype.SEQUENCE:
        return _sub(desc[1][0])
    return None


def _is_base(desc: FieldDesc | None, *names: str) -> bool:
    return desc is not None and desc[0] == Nodetype.BASE and desc[1][0] in names


def _is_float_vector(desc: FieldDesc | None) -> bool:
    return (
        desc is not None
        and desc[0] in (Nodetype.ARRAY, Nodetype.SEQUENCE)
        and _is_base(desc[1][0], "float64", "float32")
    )


def _has_header(store: Typestore, desc: FieldDesc | None) -> bool:
    sub = _sub(desc)
    return sub is not None and {"stamp", "frame_id"} <= _fields(store, sub).keys()


def _is_thesis(store: Typestore, msgtype: str) -> bool:
    top = _fields(store, msgtype)
    obj = _fields(store, _seq_of(top.get("objects")) or "")
    header_ok = "header" not in top or _has_header(store, top["header"])
    return header_ok and _is_base(obj.get("label"), "string") and _is_float_vector(obj.get("pos"))


def _hypothesis_style(store: Typestore, result_type: str) -> Literal["4.x", "old"] | None:
    result = _fields(store, result_type)
    hyp = _fields(store, _sub(result.get("hypothesis")) or "")
    if _is_base(hyp.get("class_id"), "string") and _is_base(hyp.get("score"), "float64"):
        return "4.x"
    # vision_msgs before 4.0 (ROS1 noetic, ROS2 foxy) kept id/score on the result itself.
    if _is_base(result.get("id"), "string") and _is_base(result.get("score"), "float64"):
        return "old"
    return None


def _is_vision(store: Typestore, msgtype: str) -> bool:
    top = _fields(store, msgtype)
    det = _fields(store, _seq_of(top.get("detections")) or "")
    bbox = _fields(store, _sub(det.get("bbox")) or "")
    center = _fields(store, _sub(bbox.get("center")) or "")
    result_type = _seq_of(det.get("results"))
    return (
        _has_header(store, top.get("header"))
        and "position" in center
        and result_type is not None
        and _hypothesis_style(store, result_type) is not None
    )


def is_detection_type(store: Typestore, msgtype: str) -> DetectionKind | None:
    """Which detection shape `msgtype` has in `store` ('thesis', 'vision_msgs'), or None."""
    if _is_thesis(store, msgtype):
        return "thesis"
    if _is_vision(store, msgtype):
        return "vision_msgs"
    return None


def _is_tf_type(store: Typestore, msgtype: str) -> bool:
    stamped = _fields(store, _seq_of(_fields(store, msgtype).get("transforms")) or "")
    return {"header", "child_frame_id", "transform"} <= stamped.keys()


# --------------------------------------------------------------------------------------------
# Opening bags
# --------------------------------------------------------------------------------------------

_FIX_PATH = "check the bag path in the config (paths are relative to the config file)"


def _resolve(path: Path) -> Path:
    """The path to hand to rosbags for a user-given bag path."""
    path = Path(path)
    if not path.exists():
        raise BagError(f"bag {path}: no such file or directory; {_FIX_PATH}")
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return path
        storage_files = sorted(p for p in path.iterdir() if p.suffix in (".mcap", ".db3"))
        if len(storage_files) == 1:
            # A recording that was killed before rosbag2 wrote metadata.yaml: the storage
            # file alone is readable.
            return storage_files[0]
        raise BagError(
            f"bag {path}: directory is not a ROS2 bag (no metadata.yaml and "
            f"{len(storage_files)} .mcap/.db3 files); point the config at a ROS1 .bag file, "
            "a ROS2 bag directory, or a single .mcap/.db3 file"
        )
    if path.suffix == ".bag":
        return path
    if path.suffix in (".mcap", ".db3"):
        # Inside a bag directory, read the directory: metadata.yaml covers split files and
        # compression. rosbags (>= 0.10) also reads a bare .mcap/.db3 file without it.
        if (path.parent / "metadata.yaml").is_file():
            return path.parent
        return path
    raise BagError(
        f"bag {path}: unknown bag format {path.suffix!r}; expected a ROS1 .bag file, a ROS2 "
        "bag directory, or a .mcap/.db3 file; " + _FIX_PATH
    )


def _storage_of(resolved: Path) -> str:
    if resolved.suffix == ".bag":
        return "ros1"
    if resolved.is_dir():
        try:
            meta = yaml.safe_load((resolved / "metadata.yaml").read_text("utf8"))
            ident = meta["rosbag2_bagfile_information"]["storage_identifier"]
            if ident in ("sqlite3", "mcap"):
                return str(ident)
        except (OSError, yaml.YAMLError, KeyError, TypeError):
            pass  # rosbags reports the broken metadata itself, with a better message
        return "mcap" if any(resolved.glob("*.mcap*")) else "sqlite3"
    return "mcap" if resolved.suffix == ".mcap" else "sqlite3"


def _describe(err: BaseException) -> str:
    text = str(err).strip()
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


@contextmanager
def _open(path: Path) -> Iterator[tuple[AnyReader, Path]]:
    resolved = _resolve(path)
    ros1 = resolved.suffix == ".bag"
    try:
        # The fallback typestore is used only when the bag stores no definitions at all
        # (rosbag2 sqlite3 bags before Iron); otherwise AnyReader parses the bag's own.
        reader = AnyReader([resolved], default_typestore=_base_store(ros1))
        reader.open()
    except Exception as err:  # rosbags raises many types for unreadable input
        raise BagError(
            f"bag {path}: cannot open it as a {'ROS1' if ros1 else 'ROS2'} bag "
            f"({_describe(err)}); the file is not a bag or is corrupt: re-record it, repair it "
            "(`rosbag reindex` / `ros2 bag reindex` for an interrupted recording), or remove it "
            "from the config"
        ) from err
    try:
        yield reader, resolved
    finally:
        try:
            reader.close()
        except Exception:  # noqa: S110 - closing a read-only bag cannot lose data
            pass


def _topic_table(reader: AnyReader) -> dict[str, TopicInfo]:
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


def _start_end(reader: AnyReader, count: int) -> tuple[float, float]:
    if count == 0:
        return 0.0, 0.0
    # rosbags reports the end as one nanosecond after the last message (all storages).
    return int(reader.start_time) / _NS, (int(reader.end_time) - 1) / _NS


def bag_info(path: Path) -> BagInfo:
    """Topics, types, counts and time span of a bag, without reading messages."""
    with _open(path) as (reader, resolved):
        try:
            count = int(reader.message_count)
            topics = _topic_table(reader)
            start, end = _start_end(reader, count)
        except Exception as err:
            raise BagError(f"bag {path}: cannot read its index ({_describe(err)})") from err
    return BagInfo(Path(path), _storage_of(resolved), topics, start, end, count)


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


def _dependencies(store: Typestore, typename: str) -> set[str]:
    """`typename` and every message type it contains, transitively, as far as `store` knows."""
    seen: set[str] = set()
    todo = [typename]
    while todo:
        name = todo.pop()
        if name in seen or name not in store.fielddefs:
            continue
        seen.add(name)
        for desc in _fields(store, name).values():
            inner = desc[1][0] if desc[0] in (Nodetype.ARRAY, Nodetype.SEQUENCE) else desc
            if (sub := _sub(inner)) is not None:
                todo.append(sub)
    return seen


def _adopt(target: Typestore, source: Typestore, typename: str) -> None:
    """Register `typename` from `source` in `target`, keeping types `target` already has."""
    missing = _dependencies(source, typename) - target.fielddefs.keys()
    target.register({name: source.fielddefs[name] for name in missing})


class _Decoder:
    """Deserialises raw messages, filling in types the bag does not define.

    A bag that stores definitions for some types only (or none: rosbag2 sqlite3 before Iron)
    gets the builtin/vision_msgs definitions, and the thesis shape under the bag's own package
    name. Without a definition we cannot know whether a thesis array has a header, so both
    variants are kept and the one that parses the bytes exactly wins.
    """

    def __init__(self, reader: AnyReader, msgtypes: set[str]) -> None:
        self.is2 = bool(reader.is2)
        self.store: Typestore = reader.typestore
        self.alternates: dict[str, list[Typestore]] = {}
        base = _base_store(not self.is2)
        for msgtype in sorted(msgtypes - self.store.fielddefs.keys()):
            if msgtype in base.fielddefs:
                _adopt(self.store, base, msgtype)
            elif msgtype.endswith("/msg/DetectedObjectArray"):
                self._guess_thesis(msgtype)

    def _guess_thesis(self, msgtype: str) -> None:
        package = msgtype.split("/")[0]
        variants = []
        for header in (True, False):
            store = _base_store(not self.is2)
            _register_msgs(store, _thesis_msgs(package, header))
            variants.append(store)
        _adopt(self.store, variants[0], msgtype)
        self.alternates[msgtype] = variants

    def _decode(self, store: Typestore, raw: bytes, msgtype: str) -> object:
        if self.is2:
            return store.deserialize_cdr(raw, msgtype)
        return store.deserialize_ros1(raw, msgtype)

    def __call__(self, raw: bytes, msgtype: str) -> object:
        candidates = self.alternates.get(msgtype)
        if not candidates:
            return self._decode(self.store, raw, msgtype)
        for i, store in enumerate(candidates):
            try:
                msg = self._decode(store, raw, msgtype)
            except Exception:
                if i == len(candidates) - 1:
                    raise
                continue
            if i:  # the next message most likely has the same layout
                candidates.insert(0, candidates.pop(i))
            return msg
        raise AssertionError("unreachable")


def _stamp(header: Any, record_ns: int) -> float:
    """Header stamp in seconds; the record time when there is no header or it is zero."""
    if header is None:
        return record_ns / _NS
    sec, nsec = int(header.stamp.sec), int(header.stamp.nanosec)
    if sec == 0 and nsec == 0:
        return record_ns / _NS
    return sec + nsec / _NS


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
    return JointState(_stamp(msg.header, record_ns), names, positions)


def _tf_edges(msg: Any, record_ns: int, static: bool, where: str) -> Iterator[TfEdge]:
    for ts in msg.transforms:
        parent = str(ts.header.frame_id).lstrip("/")
        child = str(ts.child_frame_id).lstrip("/")
        try:
            matrix = _transform_matrix(ts.transform.translation, ts.transform.rotation)
        except ValueError as err:
            raise BagError(
                f"{where}: transform {parent} -> {child}: {err}; fix the publisher of this "
                "transform or drop the bag"
            ) from err
        yield TfEdge(_stamp(ts.header, record_ns), parent, child, matrix, static)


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
    positions = np.zeros((len(labels), 3), dtype=np.float64)
    for i, pos in enumerate(raw_positions):
        vec = np.asarray(pos, dtype=np.float64).reshape(-1)
        if vec.shape != (3,):
            raise BagError(f"{where}: detection {labels[i]!r} has {vec.size} coordinates, not 3")
        positions[i] = vec
    stamp = _stamp(header, record_ns)
    bad = ~np.isfinite(positions).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise BagError(
            f"{where}: detection {labels[i]!r} at t={stamp:.6f} s has a non-finite position "
            f"{positions[i].tolist()}; fix the detector output or filter such detections out "
            "before recording"
        )
    return DetectionArray(
        stamp, topic, _frame(header), tuple(labels), positions,
        np.asarray(raw_scores, dtype=np.float64).reshape(-1),
    )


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
        f"The bag has: {listing}"
    )


def _check_type(
    path: Path, topic: str, msgtypes: set[str], ok: Callable[[str], bool], expected: str
) -> None:
    bad = sorted(t for t in msgtypes if not ok(t))
    if bad:
        raise BagError(
            f"bag {path}: topic {topic!r} has type {', '.join(bad)}, expected {expected}; "
            "fix the topic in the config"
        )


def _plan(
    path: Path,
    reader: AnyReader,
    decoder: _Decoder,
    joint_topic: str | None,
    tf: bool,
    detection_topics: Sequence[str],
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
        present = [t for t in (TF_TOPIC, TF_STATIC_TOPIC) if t in by_topic]
        if not present:
            listing = ", ".join(topics) or "none"
            raise BagError(
                f"bag {path}: has neither {TF_TOPIC} nor {TF_STATIC_TOPIC}, which reading "
                "transforms needs; record /tf and /tf_static, or use kinematics.source: "
                f"joint_states in the config. The bag has: {listing}"
            )
        for topic in present:
            _check_type(
                path, topic, by_topic[topic], lambda t: _is_tf_type(store, t),
                "tf2_msgs/TFMessage",
            )
            handler[topic] = "tf"

    for topic in dict.fromkeys(detection_topics):
        if topic not in by_topic:
            raise _missing_topic(path, topic, "detection", topics)
        kinds = {is_detection_type(store, t) for t in by_topic[topic]}
        if None in kinds or len(kinds) != 1:
            raise BagError(
                f"bag {path}: detection topic {topic!r} has type "
                f"{', '.join(sorted(by_topic[topic]))}, which is neither the thesis's "
                "DetectedObjectArray {[Header header] DetectedObject[] objects {string label, "
                "float64[3] pos, ...}} nor vision_msgs/Detection3DArray; fix the camera's topic "
                "in the config"
            )
        kind = kinds.pop()
        assert kind is not None
        if topic in handler:
            raise BagError(f"bag {path}: topic {topic!r} is configured twice; fix the config")
        handler[topic] = kind

    conns = tuple(c for c in reader.connections if c.topic in handler)
    total = sum(topics[t].count for t in handler)
    return _Plan(conns, handler, total)


def _record(msg: Any, kind: _Handler, topic: str, record_ns: int, where: str) -> Iterator[Record]:
    if kind == "joint":
        yield _joint_state(msg, record_ns, where)
    elif kind == "tf":
        yield from _tf_edges(msg, record_ns, topic == TF_STATIC_TOPIC, where)
    else:
        yield _detection_array(msg, kind, topic, record_ns, where)


def _raw_messages(path: Path, reader: AnyReader, plan: _Plan) -> Iterator[tuple[Connection, int, bytes]]:
    """AnyReader.messages with rosbags' exceptions turned into BagError."""
    stream = reader.messages(connections=list(plan.connections))
    while True:
        try:
            item = next(stream)
        except StopIteration:
            return
        except Exception as err:
            raise BagError(
                f"bag {path}: reading messages failed ({_describe(err)}); the bag is truncated "
                "or corrupt: re-record it, or try `rosbag reindex` (ROS1) / `ros2 bag reindex` "
                "(ROS2)"
            ) from err
        yield item


def read_bag(
    path: Path,
    *,
    joint_topic: str | None,
    tf: bool,
    detection_topics: Sequence[str],
    progress: Callable[[int, int], None] | None = None,
) -> Iterator[Record]:
    """Stream joint states, tf edges and detections of a bag in record-time order.

    One TfEdge per transform of every TFMessage on /tf and /tf_static. `progress(done, total)`
    is called every ~1000 messages of the selected topics and once at the end.
    Raises BagError for unreadable bags, empty bags, absent topics and unusable messages; being
    a generator, it raises them when iteration starts, not at the call.
    """
    path = Path(path)
    with _open(path) as (reader, _resolved):
        if int(reader.message_count) == 0:
            raise BagError(f"bag {path}: contains no messages; re-record it or remove it from "
                           "the config")
        wanted = {joint_topic, *detection_topics, *((TF_TOPIC, TF_STATIC_TOPIC) if tf else ())}
        msgtypes = {c.msgtype for c in reader.connections if c.topic in wanted}
        try:
            decoder = _Decoder(reader, msgtypes)
        except Exception as err:
            raise BagError(f"bag {path}: its message definitions are unusable "
                           f"({_describe(err)})") from err
        plan = _plan(path, reader, decoder, joint_topic, tf, detection_topics)
        done = 0
        for conn, record_ns, raw in _raw_messages(path, reader, plan):
            where = f"bag {path}, topic {conn.topic!r}, t={record_ns / _NS:.6f} s"
            try:
                msg = decoder(raw, conn.msgtype)
            except Exception as err:
                raise BagError(
                    f"{where}: cannot decode {conn.msgtype} ({_describe(err)}); the message "
                    "definition does not match the data: record the bag with its message "
                    "definitions (ROS2 Iron or later, or MCAP) or fix the message package"
                ) from err
            yield from _record(msg, plan.handler[conn.topic], conn.topic, record_ns, where)
            done += 1
            if progress is not None and done % _PROGRESS_EVERY == 0:
                progress(done, plan.total)
        if progress is not None:
            progress(done, plan.total)


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


def _split_ns(stamp: float) -> tuple[int, int, int]:
    """(sec, nanosec, total ns) of a stamp in seconds, rounded to the nearest nanosecond."""
    if not math.isfinite(stamp) or stamp < 0.0:
        raise ValueError(f"stamp {stamp!r} must be a finite non-negative time in seconds")
    sec = math.floor(stamp)
    nsec = round((stamp - sec) * _NS)
    if nsec >= _NS:
        sec, nsec = sec + 1, nsec - _NS
    return sec, nsec, sec * _NS + nsec


class BagWriter:
    """Writes a bag as a robot records it; use as a context manager.

    The bag is assembled in a hidden temporary sibling directory and moved into place on a
    clean close, so a crash never leaves a half-written bag under the final name.
    Output is deterministic: the same writes give byte-identical files. rosbags writes no
    wall-clock time, host name or random id into ROS1 bags, MCAP files, the sqlite3 database
    or metadata.yaml; the only version-dependent bytes are the rosbags (MCAP header) and
    SQLite library versions.
    """

    def __init__(
        self,
        path: Path,
        storage: Storage,
        detection_msg: DetectionKind = "thesis",
        thesis_package: str = "yolo_msgs",
        thesis_header: bool = True,
    ) -> None:
        self.path = Path(path)
        self.storage: Storage = storage
        self.detection_msg: DetectionKind = detection_msg
        self.thesis_header = thesis_header
        if storage not in ("ros1", "sqlite3", "mcap"):
            raise ValueError(f"storage {storage!r} must be 'ros1', 'sqlite3' or 'mcap'")
        if detection_msg not in ("thesis", "vision_msgs"):
            raise ValueError(f"detection_msg {detection_msg!r} must be 'thesis' or 'vision_msgs'")
        if (storage == "ros1") != (self.path.suffix == ".bag"):
            raise ValueError(f"{self.path}: a ROS1 bag path must end in .bag, a ROS2 bag "
                             "directory must not")
        self._ros1 = storage == "ros1"
        self.store = _base_store(self._ros1)
        _register_msgs(self.store, _thesis_msgs(thesis_package, thesis_header))
        self._thesis_type = f"{thesis_package}/msg/DetectedObjectArray"
        self._writer: Writer1 | Writer2 | None = None
        self._staging: Path | None = None
        self._connections: dict[tuple[str, str], Connection] = {}
        self._seq: dict[str, int] = {}

    # -- lifecycle ------------------------------------------------------------------------

    def __enter__(self) -> BagWriter:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *_: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def open(self) -> None:
        if self.path.exists():
            raise BagError(f"bag {self.path}: exists already; choose another output path or "
                           "delete it (bags are never overwritten)")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._staging = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.",
                                                  dir=self.path.parent))
            inner = self._staging / self.path.name
            if self._ros1:
                self._writer = Writer1(inner)
            else:
                plugin = StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3
                self._writer = Writer2(inner, version=_ROS2_VERSION, storage_plugin=plugin)
            self._writer.open()
        except Exception as err:
            self._discard()
            raise BagError(f"bag {self.path}: cannot create it ({_describe(err)}); check that "
                           "the output directory is writable") from err

    def close(self) -> None:
        writer, self._writer = self._writer, None
        if writer is None or self._staging is None:
            return
        try:
            writer.close()
            (self._staging / self.path.name).rename(self.path)
        except Exception as err:
            raise BagError(f"bag {self.path}: writing it failed ({_describe(err)})") from err
        finally:
            self._discard()

    def abort(self) -> None:
        writer, self._writer = self._writer, None
        if writer is not None:
            try:
                writer.abort()
            except Exception:  # noqa: S110 - the partial bag is deleted below anyway
                pass
        self._discard()

    def _discard(self) -> None:
        staging, self._staging = self._staging, None
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)

    # -- low level ------------------------------------------------------------------------

    def _connection(self, topic: str, msgtype: str) -> Connection:
        key = (topic, msgtype)
        if (conn := self._connections.get(key)) is None:
            writer = self._require_open()
            if isinstance(writer, Writer1):
                latching = 1 if topic == TF_STATIC_TOPIC else None
                conn = writer.add_connection(topic, msgtype, typestore=self.store,
                                             latching=latching)
            else:
                conn = writer.add_connection(topic, msgtype, typestore=self.store)
            self._connections[key] = conn
        return conn

    def _require_open(self) -> Writer1 | Writer2:
        if self._writer is None:
            raise BagError(f"bag {self.path}: writer is not open; use BagWriter as a "
                           "context manager")
        return self._writer

    def _write(self, topic: str, msgtype: str, msg: object, record_ns: int) -> None:
        try:
            conn = self._connection(topic, msgtype)
            data = (self.store.serialize_ros1(msg, msgtype) if self._ros1
                    else self.store.serialize_cdr(msg, msgtype, little_endian=True))
            self._require_open().write(conn, record_ns, data)
        except BagError:
            raise
        except Exception as err:
            raise BagError(f"bag {self.path}, topic {topic!r}: cannot write {msgtype} "
                           f"({_describe(err)})") from err

    def _msg(self, typename: str, **fields: Any) -> Any:
        return self.store.types[typename](**fields)

    def _header(self, topic: str, sec: int, nsec: int, frame: str) -> Any:
        stamp = self._msg("builtin_interfaces/msg/Time", sec=sec, nanosec=nsec)
        if self._ros1:  # ROS1 Header has a per-publisher sequence number
            seq = self._seq.get(topic, 0)
            self._seq[topic] = seq + 1
            return self._msg("std_msgs/msg/Header", seq=seq, stamp=stamp, frame_id=frame)
        return self._msg("std_msgs/msg/Header", stamp=stamp, frame_id=frame)

    def _point(self, p: np.ndarray) -> Any:
        return self._msg("geometry_msgs/msg/Point", x=float(p[0]), y=float(p[1]), z=float(p[2]))

    def _pose(self, p: np.ndarray) -> Any:
        identity = self._msg("geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=0.0, w=1.0)
        return self._msg("geometry_msgs/msg/Pose", position=self._point(p), orientation=identity)

    # -- public writes --------------------------------------------------------------------

    def write_joint_state(
        self, stamp: float, names: Sequence[str], positions: np.ndarray,
        topic: str = "/joint_states",
    ) -> None:
        sec, nsec, ns = _split_ns(stamp)
        pos = np.array(positions, dtype=np.float64).reshape(-1)  # copy: never alias the caller
        if pos.shape != (len(names),):
            raise ValueError(f"{len(names)} joint names but {pos.size} positions")
        empty = np.zeros(0, dtype=np.float64)
        msg = self._msg(
            "sensor_msgs/msg/JointState", header=self._header(topic, sec, nsec, ""),
            name=[str(n) for n in names], position=pos, velocity=empty, effort=empty,
        )
        self._write(topic, "sensor_msgs/msg/JointState", msg, ns)

    def write_tf(
        self, stamp: float, edges: Sequence[tuple[str, str, np.ndarray]], static: bool
    ) -> None:
        sec, nsec, ns = _split_ns(stamp)
        topic = TF_STATIC_TOPIC if static else TF_TOPIC
        transforms = [self._transform_stamped(topic, sec, nsec, *edge) for edge in edges]
        msg = self._msg("tf2_msgs/msg/TFMessage", transforms=transforms)
        self._write(topic, "tf2_msgs/msg/TFMessage", msg, ns)

    def _transform_stamped(
        self, topic: str, sec: int, nsec: int, parent: str, child: str, matrix: np.ndarray
    ) -> Any:
        m = np.asarray(matrix, dtype=np.float64)
        if m.shape != (4, 4) or not np.isfinite(m).all():
            raise ValueError(f"transform {parent} -> {child} must be a finite 4x4 matrix")
        qx, qy, qz, qw = matrix_to_quaternion(m[:3, :3])
        transform = self._msg(
            "geometry_msgs/msg/Transform",
            translation=self._msg("geometry_msgs/msg/Vector3",
                                  x=float(m[0, 3]), y=float(m[1, 3]), z=float(m[2, 3])),
            rotation=self._msg("geometry_msgs/msg/Quaternion", x=qx, y=qy, z=qz, w=qw),
        )
        return self._msg(
            "geometry_msgs/msg/TransformStamped",
            header=self._header(topic, sec, nsec, parent), child_frame_id=child,
            transform=transform,
        )

    def write_detections(
        self, topic: str, stamp: float, frame: str, labels: Sequence[str],
        positions: np.ndarray, scores: np.ndarray | None = None,
    ) -> None:
        sec, nsec, ns = _split_ns(stamp)
        pos = np.array(positions, dtype=np.float64).reshape(-1, 3)
        sc = (np.ones(len(labels)) if scores is None
              else np.array(scores, dtype=np.float64).reshape(-1))
        if pos.shape[0] != len(labels) or sc.shape[0] != len(labels):
            raise ValueError(f"{len(labels)} labels, {pos.shape[0]} positions and "
                             f"{sc.shape[0]} scores must have the same length")
        if self.detection_msg == "thesis":
            msgtype = self._thesis_type
            msg = self._thesis_array(topic, sec, nsec, frame, labels, pos)
        else:
            msgtype = _VISION_ARRAY
            msg = self._vision_array(topic, sec, nsec, frame, labels, pos, sc)
        self._write(topic, msgtype, msg, ns)

    def _thesis_array(
        self, topic: str, sec: int, nsec: int, frame: str, labels: Sequence[str],
        pos: np.ndarray,
    ) -> Any:
        obj_type = self._thesis_type.removesuffix("Array")
        objects = [
            self._msg(obj_type, label=str(label), pos=pos[i].copy(),
                      rot=np.zeros(3, dtype=np.float64))
            for i, label in enumerate(labels)
        ]
        fields: dict[str, Any] = {"objects": objects}
        if self.thesis_header:
            fields["header"] = self._header(topic, sec, nsec, frame)
        return self._msg(self._thesis_type, **fields)

    def _vision_array(
        self, topic: str, sec: int, nsec: int, frame: str, labels: Sequence[str],
        pos: np.ndarray, scores: np.ndarray,
    ) -> Any:
        header = self._header(topic, sec, nsec, frame)
        detections = []
        for i, label in enumerate(labels):
            hypothesis = self._msg("vision_msgs/msg/ObjectHypothesis", class_id=str(label),
                                   score=float(scores[i]))
            pose_cov = self._msg("geometry_msgs/msg/PoseWithCovariance", pose=self._pose(pos[i]),
                                 covariance=np.zeros(36, dtype=np.float64))
            result = self._msg("vision_msgs/msg/ObjectHypothesisWithPose",
                               hypothesis=hypothesis, pose=pose_cov)
            bbox = self._msg("vision_msgs/msg/BoundingBox3D", center=self._pose(pos[i]),
                             size=self._msg("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=0.0))
            detections.append(self._msg("vision_msgs/msg/Detection3D", header=header,
                                        results=[result], bbox=bbox, id=""))
        return self._msg(_VISION_ARRAY, header=header, detections=detections)
