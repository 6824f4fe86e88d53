"""ROS bag input/output: the only package of fg_calib that imports rosbags.

Reading turns joint states, tf and detection messages of ROS1 ``.bag`` files and ROS2 bag
directories (sqlite3 or MCAP) into plain records (:class:`JointState`, :class:`TfEdge`,
:class:`DetectionArray`). Writing (:class:`BagWriter`) produces bags the way a real robot records
them, for the simulator and the tests.

Every failure that a user can cause (wrong path, wrong topic, corrupt bag, odd message type) is
raised as :class:`BagError` with a message that names the file and topic and says what to fix;
no rosbags exception escapes this package.

Modules: ``records`` (the records, BagError, rotations), ``ros1defs`` (ROS 1 definition texts and md5s
as a noetic system has them, from ``msg/``), ``msgtypes`` (typestores and message
recognition), ``plainfile`` (plain-file datasets: YAML/CSV samples and foreign measurement files, the
reader's second back end), ``decoder`` (deserialising with missing definitions filled in), ``reader``
(bag_info, read_bag) and ``writer`` (BagWriter).
"""

# The `X as X` imports keep names outside __all__ that fg_calib.bags had as one module.
from fg_calib.bags.msgtypes import TF_STATIC_TOPIC as TF_STATIC_TOPIC
from fg_calib.bags.msgtypes import TF_TOPIC as TF_TOPIC
from fg_calib.bags.msgtypes import DetectionKind as DetectionKind
from fg_calib.bags.msgtypes import is_detection_type
from fg_calib.bags.plainfile import PlainLayout, layout_of
from fg_calib.bags.reader import bag_info, read_bag
from fg_calib.bags.records import (
    BagError,
    BagInfo,
    DetectionArray,
    JointState,
    PoseDetectionArray,
    TfEdge,
    TopicInfo,
    matrix_to_quaternion,
    quaternion_to_matrix,
)
from fg_calib.bags.records import Record as Record
from fg_calib.bags.writer import BagWriter
from fg_calib.bags.writer import Storage as Storage

__all__ = [
    "BagError",
    "BagInfo",
    "BagWriter",
    "DetectionArray",
    "JointState",
    "PlainLayout",
    "PoseDetectionArray",
    "TfEdge",
    "TopicInfo",
    "bag_info",
    "is_detection_type",
    "layout_of",
    "matrix_to_quaternion",
    "quaternion_to_matrix",
    "read_bag",
]
