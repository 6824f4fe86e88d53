"""Message types: the typestores, the definitions they lack, and recognition by fields.

tf and detection topics are recognised by the shape of their message definitions, not by type
names, so a detector's own package name or an older vision_msgs still reads.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from typing import Any, Literal

from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from fg_calib.bags.ros1defs import packaged_text

# how a pose camera's topic holds 6-DOF poses (cameras[].observation: pose)
PoseKind = Literal["vision_poses", "pose_stamped", "pose_array"]
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_ARRAY = "geometry_msgs/msg/PoseArray"
DetectionKind = Literal["thesis", "vision_msgs", "vision_msgs_2d"]

TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
_ROS2_STORE = Stores.ROS2_JAZZY
_ROS1_STORE = Stores.ROS1_NOETIC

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
VISION_ARRAY = "vision_msgs/msg/Detection3DArray"
# ROS2 vision_msgs 4.x's 2-D detections (a bbox centre in pixels, vision_msgs' own Pose2D)
_VISION_MSGS_2D = {
    "vision_msgs/msg/Detection2DArray": "std_msgs/Header header\nDetection2D[] detections",
    "vision_msgs/msg/Detection2D": (
        "std_msgs/Header header\nObjectHypothesisWithPose[] results\nBoundingBox2D bbox\nstring id"
    ),
    "vision_msgs/msg/BoundingBox2D": "vision_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y",
    "vision_msgs/msg/Pose2D": "vision_msgs/Point2D position\nfloat64 theta",
    "vision_msgs/msg/Point2D": "float64 x\nfloat64 y",
}
VISION_ARRAY_2D = "vision_msgs/msg/Detection2DArray"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
# ROS1 noetic's vision_msgs (int64 id and score on the hypothesis, a source_cloud per detection): what a
# noetic subscriber expects (md5 05c51d9a...); the texts are the noetic package's, comments included.
_VISION_MSGS_NOETIC = {
    f"vision_msgs/msg/{name}": packaged_text(f"vision_msgs/{name}")
    for name in ("Detection3DArray", "Detection3D", "ObjectHypothesisWithPose", "BoundingBox3D",
                 "Detection2DArray", "Detection2D", "BoundingBox2D")
}


def thesis_msgs(package: str, header: bool) -> dict[str, str]:
    """Definitions of the thesis's detection messages in ``package`` (with or without a header)."""
    array = ("std_msgs/Header header\n" if header else "") + "DetectedObject[] objects"
    return {
        f"{package}/msg/DetectedObjectArray": array,
        f"{package}/msg/DetectedObject": "string label\nfloat64[3] pos\nfloat64[3] rot",
    }


@functools.lru_cache(maxsize=64)
def _parsed_msg(text: str, name: str) -> Any:
    """get_types_from_msg, once per definition: its parser costs ~0.2 ms a type, and every bag needs them."""
    return get_types_from_msg(text, name)


def register_msgs(store: Typestore, msgs: Mapping[str, str]) -> None:
    """Add message definitions ({type name: .msg text}) to ``store``."""
    types: dict[str, Any] = {}
    for name, text in msgs.items():
        types.update(_parsed_msg(text, name))
    store.register(types)


def base_store(ros1: bool) -> Typestore:
    """A new builtin typestore plus the types fg_calib reads or writes that it lacks (to extend)."""
    store = get_typestore(_ROS1_STORE if ros1 else _ROS2_STORE)
    if ros1:
        register_msgs(store, _TF2_MSGS)
    register_msgs(store, _VISION_MSGS_NOETIC if ros1 else {**_VISION_MSGS, **_VISION_MSGS_2D})
    return store


@functools.lru_cache(maxsize=2)
def shared_base_store(ros1: bool) -> Typestore:
    """One ``base_store`` per ROS version to read from, never to register into: registering generates
    and executes Python code (~3 ms), which every bag would otherwise pay twice."""
    return base_store(ros1)


FieldDesc = tuple[Any, Any]


def fields_of(store: Typestore, typename: str) -> dict[str, FieldDesc]:
    """A message type's fields by name ({} for a type the store does not know)."""
    fielddefs = store.fielddefs.get(typename)
    return {} if fielddefs is None else dict(fielddefs[1])


def sub_type(desc: FieldDesc | None) -> str | None:
    """Type name of a nested message field."""
    if desc is not None and desc[0] == Nodetype.NAME:
        return str(desc[1])
    return None


def _seq_of(desc: FieldDesc | None) -> str | None:
    """Element type name of a sequence-of-messages field."""
    if desc is not None and desc[0] == Nodetype.SEQUENCE:
        return sub_type(desc[1][0])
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
    sub = sub_type(desc)
    return sub is not None and {"stamp", "frame_id"} <= fields_of(store, sub).keys()


def _is_thesis(store: Typestore, msgtype: str) -> bool:
    top = fields_of(store, msgtype)
    obj = fields_of(store, _seq_of(top.get("objects")) or "")
    header_ok = "header" not in top or _has_header(store, top["header"])
    return header_ok and _is_base(obj.get("label"), "string") and _is_float_vector(obj.get("pos"))


def _hypothesis_style(store: Typestore, result_type: str) -> Literal["4.x", "old"] | None:
    result = fields_of(store, result_type)
    hyp = fields_of(store, sub_type(result.get("hypothesis")) or "")
    if _is_base(hyp.get("class_id"), "string") and _is_base(hyp.get("score"), "float64"):
        return "4.x"
    # vision_msgs before 4.0 kept id/score on the result itself: ROS1 noetic an int64 class id, ROS2 foxy a string.
    if _is_base(result.get("id"), "string", "int64") and _is_base(result.get("score"), "float64"):
        return "old"
    return None


def _vision_parts(store: Typestore, msgtype: str) -> tuple[dict[str, FieldDesc], dict[str, FieldDesc],
                                                         dict[str, FieldDesc], str | None]:
    """A vision_msgs detection array's fields down the detection: (the array's, the bbox's, the bbox
    centre's, the results' element type or None); empty where a level is missing."""
    top = fields_of(store, msgtype)
    det = fields_of(store, _seq_of(top.get("detections")) or "")
    bbox = fields_of(store, sub_type(det.get("bbox")) or "")
    center = fields_of(store, sub_type(bbox.get("center")) or "")
    return top, bbox, center, _seq_of(det.get("results"))


def _is_vision(store: Typestore, msgtype: str) -> bool:
    top, _bbox, center, result_type = _vision_parts(store, msgtype)
    return (
        _has_header(store, top.get("header"))
        and "position" in center
        and result_type is not None
        and _hypothesis_style(store, result_type) is not None
    )


def _is_vision_2d(store: Typestore, msgtype: str) -> bool:
    """vision_msgs/Detection2DArray: the bbox centre a Pose2D with x/y (ROS 1, geometry_msgs) or with a
    position of x/y (ROS 2 4.x, vision_msgs' own)."""
    top, bbox, center, result_type = _vision_parts(store, msgtype)
    position = fields_of(store, sub_type(center.get("position")) or "")
    return (
        _has_header(store, top.get("header"))
        and "size_x" in bbox
        and ({"x", "y"} <= center.keys() or {"x", "y"} <= position.keys())
        and result_type is not None
        and _hypothesis_style(store, result_type) is not None
    )


def is_detection_type(store: Typestore, msgtype: str) -> DetectionKind | None:
    """Which detection shape `msgtype` has in `store` ('thesis', 'vision_msgs', 'vision_msgs_2d'), or None."""
    if _is_thesis(store, msgtype):
        return "thesis"
    if _is_vision_2d(store, msgtype):  # first: ROS 2's 2-D centre has a `position` too (a Point2D)
        return "vision_msgs_2d"
    if _is_vision(store, msgtype):
        return "vision_msgs"
    return None


def _is_pose(store: Typestore, desc: FieldDesc | None) -> bool:
    """A geometry_msgs/Pose shape: position {x, y, z} and orientation {x, y, z, w}."""
    pose = fields_of(store, sub_type(desc) or "")
    position = fields_of(store, sub_type(pose.get("position")) or "")
    orientation = fields_of(store, sub_type(pose.get("orientation")) or "")
    return {"x", "y", "z"} <= position.keys() and {"x", "y", "z", "w"} <= orientation.keys()


def is_pose_type(store: Typestore, msgtype: str) -> PoseKind | None:
    """Which 6-DOF pose shape ``msgtype`` has in ``store``: vision_msgs/Detection3DArray (each detection's best
    ``results[].pose.pose``, position and orientation), geometry_msgs/PoseStamped, geometry_msgs/PoseArray;
    or None."""
    top = fields_of(store, msgtype)
    if not _has_header(store, top.get("header")):
        return None
    if _is_vision(store, msgtype):
        det = fields_of(store, _seq_of(top.get("detections")) or "")
        result = fields_of(store, _seq_of(det.get("results")) or "")
        with_cov = fields_of(store, sub_type(result.get("pose")) or "")
        return "vision_poses" if _is_pose(store, with_cov.get("pose")) else None
    if _is_pose(store, top.get("pose")):
        return "pose_stamped"
    poses = top.get("poses")
    if poses is not None and poses[0] == Nodetype.SEQUENCE and _is_pose(store, poses[1][0]):
        return "pose_array"
    return None
def is_camera_info_type(store: Typestore, msgtype: str) -> bool:
    """Whether ``msgtype`` is shaped like sensor_msgs/CameraInfo (ROS 1's D/K/P or ROS 2's d/k/p)."""
    fields = fields_of(store, msgtype)
    return "distortion_model" in fields and ({"D", "K", "P"} <= fields.keys() or {"d", "k", "p"} <= fields.keys())


def is_tf_type(store: Typestore, msgtype: str) -> bool:
    """Whether ``msgtype`` is shaped like tf2_msgs/TFMessage (transforms[] of stamped transforms)."""
    stamped = fields_of(store, _seq_of(fields_of(store, msgtype).get("transforms")) or "")
    return {"header", "child_frame_id", "transform"} <= stamped.keys()

