"""Writing bags (BagWriter) the way a robot records them, for the simulator and the tests."""

from __future__ import annotations

import contextlib
import math
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from rosbags.interfaces import (
    Connection,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag1 import Writer as Writer1

if TYPE_CHECKING:  # rosbags.rosbag2 (MCAP, sqlite3) is imported when a ROS 2 bag is written: ≈ 50 ms
    from rosbags.rosbag2 import Writer as Writer2

from fg_calib.bags.msgtypes import (
    CAMERA_INFO,
    POSE_ARRAY,
    POSE_STAMPED,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    VISION_ARRAY,
    VISION_ARRAY_2D,
    DetectionKind,
    PoseKind,
    base_store,
    register_msgs,
    thesis_msgs,
)
from fg_calib.bags.records import NS_PER_S, BagError, describe_error, matrix_to_quaternion
from fg_calib.bags.ros1defs import Ros1Definitions, ros1_name

Storage = Literal["ros1", "sqlite3", "mcap"]
# rosbag2 metadata version 8 (Iron/Jazzy) is the newest one that ROS distributions before Kilted
# read; rosbags stores message definitions with either 8 or 9, so nothing is lost.
_ROS2_VERSION: Literal[8, 9] = 8
# The node name a ROS1 recorder stores with each connection (`rosbag info --freq`, rqt_bag show it).
CALLERID = "/fg_calib"
_DEFAULT_TIME = QosTime(0, 0)  # rmw's "default" deadline/lifespan/lease: unlimited


def _qos(static: bool) -> Qos:
    """The publisher QoS `ros2 bag record` stores: /tf_static is latched (transient_local, depth 1, what
    tf2_ros's static broadcaster offers) so `ros2 bag play` re-delivers it to late subscribers; the rest
    reliable + volatile like the default publisher."""
    return Qos(QosHistory.KEEP_LAST, 1 if static else 10, QosReliability.RELIABLE,
               QosDurability.TRANSIENT_LOCAL if static else QosDurability.VOLATILE, _DEFAULT_TIME,
               _DEFAULT_TIME, QosLiveliness.AUTOMATIC, _DEFAULT_TIME, False)


def _split_ns(stamp: float) -> tuple[int, int, int]:
    """(sec, nanosec, total ns) of a stamp in seconds, rounded to the nearest nanosecond."""
    if not math.isfinite(stamp) or stamp < 0.0:
        raise ValueError(f"stamp {stamp!r} must be a finite non-negative time in seconds")
    sec = math.floor(stamp)
    nsec = round((stamp - sec) * NS_PER_S)
    if nsec >= NS_PER_S:
        sec, nsec = sec + 1, nsec - NS_PER_S
    return sec, nsec, sec * NS_PER_S + nsec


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
        class_ids: Mapping[str, int] | None = None,
    ) -> None:
        """`class_ids`: the numeric class id of each label, for ROS1 vision_msgs (noetic's hypotheses carry an
        int64 id, not a label; the reader maps it back with the config's `cameras[].labels`)."""
        self.path = Path(path)
        self.storage: Storage = storage
        self.detection_msg: DetectionKind = detection_msg
        self.thesis_header = thesis_header
        if storage not in ("ros1", "sqlite3", "mcap"):
            raise ValueError(f"storage {storage!r} must be 'ros1', 'sqlite3' or 'mcap'")
        if detection_msg not in ("thesis", "vision_msgs"):  # 2-D detections have their own write
            raise ValueError(f"detection_msg {detection_msg!r} must be 'thesis' or 'vision_msgs'")
        if (storage == "ros1") != (self.path.suffix == ".bag"):
            raise ValueError(f"{self.path}: a ROS1 bag path must end in .bag, a ROS2 bag "
                             "directory must not")
        self._ros1 = storage == "ros1"
        self.store = base_store(self._ros1)
        register_msgs(self.store, thesis_msgs(thesis_package, thesis_header))
        self._thesis_type = f"{thesis_package}/msg/DetectedObjectArray"
        self.class_ids = dict(class_ids or {})
        self._ros1_defs = Ros1Definitions({
            ros1_name(name): text for name, text in thesis_msgs(thesis_package, thesis_header).items()})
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
                           "delete it (bags are never overwritten)", file=self.path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._staging = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.",
                                                  dir=self.path.parent))
            inner = self._staging / self.path.name
            if self._ros1:
                self._writer = Writer1(inner)
            else:
                from rosbags.rosbag2 import StoragePlugin, Writer

                plugin = StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3
                self._writer = Writer(inner, version=_ROS2_VERSION, storage_plugin=plugin)
            self._writer.open()
        except Exception as err:
            self._discard()
            raise BagError(f"bag {self.path}: cannot create it ({describe_error(err)}); check that "
                           "the output directory is writable", file=self.path) from err

    def close(self) -> None:
        writer, self._writer = self._writer, None
        if writer is None or self._staging is None:
            return
        try:
            writer.close()
            (self._staging / self.path.name).rename(self.path)
        except Exception as err:
            raise BagError(f"bag {self.path}: writing it failed ({describe_error(err)})", file=self.path) from err
        finally:
            self._discard()

    def abort(self) -> None:
        writer, self._writer = self._writer, None
        if writer is not None:
            with contextlib.suppress(Exception):  # the partial bag is deleted below anyway
                writer.abort()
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
            static = topic == TF_STATIC_TOPIC
            if isinstance(writer, Writer1):
                # genmsg's full text and md5, not rosbags' comment-free one: see ros1defs
                name = ros1_name(msgtype)
                conn = writer.add_connection(topic, msgtype, msgdef=self._ros1_defs.full_text(name),
                                             md5sum=self._ros1_defs.md5(name), callerid=CALLERID,
                                             latching=1 if static else None)
            else:
                conn = writer.add_connection(topic, msgtype, typestore=self.store,
                                             offered_qos_profiles=[_qos(static)])
            self._connections[key] = conn
        return conn

    def _require_open(self) -> Writer1 | Writer2:
        if self._writer is None:
            raise BagError(f"bag {self.path}: writer is not open; use BagWriter as a "
                           "context manager", file=self.path)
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
                           f"({describe_error(err)})", file=self.path, topic=topic) from err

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
            msgtype = VISION_ARRAY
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
        return self._vision_detections(header, labels, [self._pose(p) for p in pos[:len(labels)]], scores)

    def _vision_detections(self, header: Any, labels: Sequence[str], poses: Sequence[Any], scores: np.ndarray) -> Any:
        """A vision_msgs/Detection3DArray of one detection per label: its geometry_msgs/Pose ``poses[i]`` as
        ``results[0].pose`` and ``bbox.center``, its score on the hypothesis."""
        detections = []
        for i, label in enumerate(labels):
            pose_cov = self._msg("geometry_msgs/msg/PoseWithCovariance", pose=poses[i],
                                 covariance=np.zeros(36, dtype=np.float64))
            bbox = self._msg("vision_msgs/msg/BoundingBox3D", center=poses[i],
                             size=self._msg("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=0.0))
            if self._ros1:  # noetic: the class id and score on the hypothesis, a source cloud (empty)
                result = self._msg("vision_msgs/msg/ObjectHypothesisWithPose", id=self._class_id(label),
                                   score=float(scores[i]), pose=pose_cov)
                detections.append(self._msg("vision_msgs/msg/Detection3D", header=header, results=[result],
                                            bbox=bbox, source_cloud=self._empty_cloud(header)))
                continue
            hypothesis = self._msg("vision_msgs/msg/ObjectHypothesis", class_id=str(label),
                                   score=float(scores[i]))
            result = self._msg("vision_msgs/msg/ObjectHypothesisWithPose",
                               hypothesis=hypothesis, pose=pose_cov)
            detections.append(self._msg("vision_msgs/msg/Detection3D", header=header,
                                        results=[result], bbox=bbox, id=""))
        return self._msg(VISION_ARRAY, header=header, detections=detections)

    def _full_pose(self, m: np.ndarray) -> Any:
        qx, qy, qz, qw = matrix_to_quaternion(m[:3, :3])
        return self._msg("geometry_msgs/msg/Pose", position=self._point(m[:3, 3]),
                         orientation=self._msg("geometry_msgs/msg/Quaternion", x=qx, y=qy, z=qz, w=qw))

    def write_poses(
        self, topic: str, stamp: float, frame: str, labels: Sequence[str], poses: np.ndarray,
        scores: np.ndarray | None = None, kind: PoseKind = "vision_poses",
    ) -> None:
        """6-DOF target poses (n, 4, 4) camera_T_target: as vision_msgs/Detection3DArray (each pose in
        ``results[0].pose`` and ``bbox.center``), geometry_msgs/PoseStamped (one pose; its label is "0") or
        geometry_msgs/PoseArray (labels "0", "1", ... by index: the reader's, mapped by cameras[].labels)."""
        sec, nsec, ns = _split_ns(stamp)
        mats = np.array(poses, dtype=np.float64).reshape(-1, 4, 4)
        sc = np.ones(len(labels)) if scores is None else np.array(scores, dtype=np.float64).reshape(-1)
        if mats.shape[0] != len(labels) or sc.shape[0] != len(labels):
            raise ValueError(f"{len(labels)} labels, {mats.shape[0]} poses and {sc.shape[0]} scores must have the "
                             "same length")
        header = self._header(topic, sec, nsec, frame)
        if kind == "pose_stamped":
            if len(labels) != 1:
                raise ValueError(f"a PoseStamped holds one pose, got {len(labels)}")
            self._write(topic, POSE_STAMPED, self._msg(POSE_STAMPED, header=header, pose=self._full_pose(mats[0])), ns)
            return
        if kind == "pose_array":
            msg = self._msg(POSE_ARRAY, header=header, poses=[self._full_pose(m) for m in mats])
            self._write(topic, POSE_ARRAY, msg, ns)
            return
        msg = self._vision_detections(header, labels, [self._full_pose(m) for m in mats], sc)
        self._write(topic, VISION_ARRAY, msg, ns)

    def _class_id(self, label: str) -> int:
        if label in self.class_ids:
            return self.class_ids[label]
        if label.isdecimal():  # a label that is an id already (what the reader gives without a map)
            return int(label)
        raise ValueError(f"label {label!r} has no class id: ROS1 vision_msgs carry numeric ids; give "
                         "BagWriter class_ids for every label")

    def _empty_cloud(self, header: Any) -> Any:
        return self._msg("sensor_msgs/msg/PointCloud2", header=header, height=0, width=0, fields=[],
                         is_bigendian=False, point_step=0, row_step=0, data=np.zeros(0, dtype=np.uint8),
                         is_dense=False)

    def write_pixel_detections(
        self, topic: str, stamp: float, frame: str, labels: Sequence[str], pixels: np.ndarray,
        scores: np.ndarray | None = None, size: float = 20.0,
    ) -> None:
        """vision_msgs/Detection2DArray: each detection a ``size`` px square bbox centred on its pixel (u, v),
        one hypothesis (ROS 1 noetic: the numeric class id of ``class_ids``; ROS 2 4.x: the label) with an
        identity pose."""
        sec, nsec, ns = _split_ns(stamp)
        uv = np.array(pixels, dtype=np.float64).reshape(-1, 2)
        sc = np.ones(len(labels)) if scores is None else np.array(scores, dtype=np.float64).reshape(-1)
        if uv.shape[0] != len(labels) or sc.shape[0] != len(labels):
            raise ValueError(f"{len(labels)} labels, {uv.shape[0]} pixels and {sc.shape[0]} scores must have the "
                             "same length")
        header = self._header(topic, sec, nsec, frame)
        detections = []
        for i, label in enumerate(labels):
            pose_cov = self._msg("geometry_msgs/msg/PoseWithCovariance", pose=self._pose(np.zeros(3)),
                                 covariance=np.zeros(36, dtype=np.float64))
            u, v = float(uv[i, 0]), float(uv[i, 1])
            if self._ros1:  # noetic: geometry_msgs/Pose2D centre, class id and score on the hypothesis
                center = self._msg("geometry_msgs/msg/Pose2D", x=u, y=v, theta=0.0)
                bbox = self._msg("vision_msgs/msg/BoundingBox2D", center=center, size_x=size, size_y=size)
                result = self._msg("vision_msgs/msg/ObjectHypothesisWithPose", id=self._class_id(label),
                                   score=float(sc[i]), pose=pose_cov)
                image = self._msg("sensor_msgs/msg/Image", header=header, height=0, width=0, encoding="",
                                  is_bigendian=0, step=0, data=np.zeros(0, dtype=np.uint8))
                detections.append(self._msg("vision_msgs/msg/Detection2D", header=header, results=[result],
                                            bbox=bbox, source_img=image))
                continue
            point = self._msg("vision_msgs/msg/Point2D", x=u, y=v)
            center = self._msg("vision_msgs/msg/Pose2D", position=point, theta=0.0)
            bbox = self._msg("vision_msgs/msg/BoundingBox2D", center=center, size_x=size, size_y=size)
            hypothesis = self._msg("vision_msgs/msg/ObjectHypothesis", class_id=str(label), score=float(sc[i]))
            result = self._msg("vision_msgs/msg/ObjectHypothesisWithPose", hypothesis=hypothesis, pose=pose_cov)
            detections.append(self._msg("vision_msgs/msg/Detection2D", header=header, results=[result], bbox=bbox,
                                        id=""))
        self._write(topic, VISION_ARRAY_2D, self._msg(VISION_ARRAY_2D, header=header, detections=detections), ns)

    def write_camera_info(
        self, topic: str, stamp: float, frame: str, width: int, height: int, distortion_model: str,
        d: Sequence[float], k: np.ndarray,
    ) -> None:
        """sensor_msgs/CameraInfo of a monocular camera: R the identity, P = [K | 0], no binning, no ROI."""
        sec, nsec, ns = _split_ns(stamp)
        km = np.array(k, dtype=np.float64).reshape(3, 3)
        p = np.concatenate([km, np.zeros((3, 1))], axis=1).reshape(-1)
        roi = self._msg("sensor_msgs/msg/RegionOfInterest", x_offset=0, y_offset=0, height=0, width=0,
                        do_rectify=False)
        matrices = {"d": np.array(d, dtype=np.float64), "k": km.reshape(-1), "r": np.eye(3).reshape(-1), "p": p}
        if self._ros1:
            matrices = {name.upper(): value for name, value in matrices.items()}
        msg = self._msg(CAMERA_INFO, header=self._header(topic, sec, nsec, frame), height=int(height),
                        width=int(width), distortion_model=str(distortion_model), binning_x=0, binning_y=0, roi=roi,
                        **matrices)
        self._write(topic, CAMERA_INFO, msg, ns)
