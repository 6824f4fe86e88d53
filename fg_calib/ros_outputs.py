"""Outputs ROS consumes (docs/outputs.md, "static_tf.launch, static_tf.yaml, static_tf.txt" and
"fgcalib export-bag"): the calibrated camera mounts as static transforms, and a corrected copy of a bag.

Everything here is computed from calibrated.urdf as written (its text parsed back), so what a
static_transform_publisher or the corrected bag says is exactly what robot_state_publisher with
calibrated.urdf would publish, the kept text of locked axes included.
"""

from __future__ import annotations

import bisect
import re
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fg_calib import __version__, export, se3
from fg_calib.bags import (
    TF_STATIC_TOPIC,
    TF_TOPIC,
    BagWriter,
    DetectionArray,
    JointState,
    TfEdge,
    bag_info,
    matrix_to_quaternion,
    quaternion_to_matrix,
    read_bag,
)
from fg_calib.bags.merge import merge_bags
from fg_calib.errors import BagError
from fg_calib.robot import KinematicTree
from fg_calib.urdf_text import quoteattr

FILES = ("static_tf.launch", "static_tf.yaml", "static_tf.txt")
OBJECTS_TOPIC = "/object_positions"  # the thesis's topic of corrected object positions


@dataclass(frozen=True)
class Mount:
    """A calibrated fixed joint as a static transform: ``parent_T_child`` = translation ``xyz`` (m) and
    rotation ``quaternion`` (x, y, z, w; w >= 0)."""

    joint: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]

    @property
    def args(self) -> str:
        """static_transform_publisher's arguments: ``x y z qx qy qz qw parent child``."""
        return " ".join([*(repr(float(v)) for v in (*self.xyz, *self.quaternion)), self.parent, self.child])

    @property
    def matrix(self) -> np.ndarray:
        return se3.transform(quaternion_to_matrix(*self.quaternion), np.array(self.xyz))


def mounts(calibrated: KinematicTree, joints: Iterable[str]) -> list[Mount]:
    """The fixed joints among ``joints`` (the calibrated ones) as Mounts, in URDF order, from the
    calibrated URDF's own origins."""
    wanted = set(joints)
    out = []
    for j in calibrated.joints.values():
        if j.name in wanted and j.type == "fixed":
            x, y, z = (float(v) for v in j.origin[:3, 3])
            out.append(Mount(j.name, j.parent, j.child, (x, y, z), matrix_to_quaternion(j.origin[:3, :3])))
    return out


def _node_name(joint: str) -> str:
    """A valid ROS node name for the publisher of ``joint``'s mount."""
    return "fg_calib_" + re.sub(r"[^A-Za-z0-9_]", "_", joint)


def launch_text(ms: Sequence[Mount], note: str) -> str:
    """A ROS 1 launch file: one tf2_ros static_transform_publisher per mount."""
    lines = ['<?xml version="1.0"?>', f"<!--{note.replace('--', '- -')}-->", "<launch>"]
    for m in ms:
        lines.append(f'  <node pkg="tf2_ros" type="static_transform_publisher" name={quoteattr(_node_name(m.joint))} '
                     f"args={quoteattr(m.args)}/>")
    return "\n".join(lines + ["</launch>", ""])


def yaml_doc(ms: Sequence[Mount]) -> dict[str, Any]:
    return {"static_transforms": [{"joint": m.joint, "parent": m.parent, "child": m.child, "xyz": list(m.xyz),
                                   "quaternion": list(m.quaternion)} for m in ms]}


def write_static_tf(folder: Path, calibrated: KinematicTree, joints: Iterable[str], source: str) -> list[Mount]:
    """static_tf.launch, static_tf.yaml and static_tf.txt into ``folder``; ``source`` names the run."""
    ms = mounts(calibrated, joints)
    note = (f" written by fg_calib {__version__} from {source}: the calibrated camera mounts (fixed joints) of "
            "calibrated.urdf as static transforms; use them instead of the URDF's mounts (docs/outputs.md) ")
    (folder / "static_tf.launch").write_text(launch_text(ms, note), encoding="utf-8")
    export.write_yaml(folder / "static_tf.yaml", yaml_doc(ms),
                      f"#{note.rstrip()}\n# quaternion: x, y, z, w; xyz in m\n")
    (folder / "static_tf.txt").write_text(
        "".join(f"rosrun tf2_ros static_transform_publisher {m.args}\n" for m in ms), encoding="utf-8")
    return ms


# -- a corrected copy of a bag --------------------------------------------------------------------


@dataclass(frozen=True)
class BagExport:
    out: Path
    joint_states: int  # /joint_states messages turned into /tf
    objects: int  # /object_positions messages
    kept_tf: int  # transforms of the input's /tf and /tf_static that are not the robot's, kept
    messages: int  # messages in the output bag


def robot_edges(tree: KinematicTree, js: JointState) -> list[tuple[str, str, np.ndarray]]:
    """What robot_state_publisher publishes on /tf for ``js``: every movable joint whose position (or
    mimic source's) it carries, parent_T_child at that position."""
    q = dict(zip(js.names, map(float, js.positions)))
    return [(j.parent, j.child, j.origin @ j.motion(tree.position(j, q))) for j in tree.joints.values()
            if j.movable and tree.position_source(j) in q]


def _nearest(stamps: Sequence[float], t: float) -> int:
    i = bisect.bisect_left(stamps, t)
    return min((k for k in (i - 1, i) if 0 <= k < len(stamps)), key=lambda k: abs(stamps[k] - t))


def export_bag(calibrated: KinematicTree, bag: Path, out: Path, *, joint_topic: str, cameras: Mapping[str, str],
               sync_tolerance: float) -> BagExport:
    """Write ``out``: ``bag`` with /tf and /tf_static from ``calibrated`` (robot_state_publisher-style: the
    movable joints at each ``joint_topic`` message, the fixed joints once, latched) and the detections of
    ``cameras`` (topic -> camera frame) transformed into the base frame on /object_positions; every other
    topic and every /tf transform that is not one of the robot's joints is kept. ``bag`` is only read."""
    bag, out = Path(bag), Path(out)
    if out.exists() or out.is_symlink():
        raise BagError(f"bag {out}: exists already; choose another output path or delete it (bags are never "
                       "overwritten)", file=out)
    info = bag_info(bag)
    if (info.storage == "ros1") != (out.suffix == ".bag"):
        want = "end in .bag (the input is a ROS 1 bag)" if info.storage == "ros1" else \
            "not end in .bag (the input is a ROS 2 bag folder)"
        raise BagError(f"bag {out}: the output path must {want}", file=out)
    out.parent.mkdir(parents=True, exist_ok=True)
    # /object_positions in the thesis's DetectedObjectArray of the detections' own package (yolo_msgs if none)
    types = [info.topics[t].msgtype for t in cameras if t in info.topics]
    package = next((t.split("/")[0] for t in types if t.endswith("/DetectedObjectArray")), "yolo_msgs")
    records = list(read_bag(bag, joint_topic=joint_topic, tf=True, detection_topics=list(cameras)))
    states = [r for r in records if isinstance(r, JointState)]
    if not states:
        raise BagError(f"bag {bag}: no {joint_topic} messages: export-bag republishes /tf from the joint states",
                       file=bag, topic=joint_topic)
    ours = {j.child for j in calibrated.joints.values()}
    kept = [r for r in records if isinstance(r, TfEdge) and r.child not in ours]
    start = min(info.start, states[0].stamp)
    stamps = [s.stamp for s in states]
    n_objects = 0
    with tempfile.TemporaryDirectory(prefix=f".{out.name}.gen-", dir=out.parent) as d:
        gen = Path(d) / (out.name if info.storage == "ros1" else "generated")
        with BagWriter(gen, info.storage, "thesis", package, True) as w:  # type: ignore[arg-type]
            fixed = [(j.parent, j.child, j.origin) for j in calibrated.joints.values() if not j.movable]
            if fixed:
                w.write_tf(start, fixed, static=True)
            for s in states:
                w.write_tf(s.stamp, robot_edges(calibrated, s), static=False)
            for stamp, static, group in _grouped(kept):
                w.write_tf(stamp, group, static=static)
            for r in records:
                if not isinstance(r, DetectionArray) or not r.labels:
                    continue
                s = states[_nearest(stamps, r.stamp)]
                if abs(s.stamp - r.stamp) > sync_tolerance:
                    continue
                q = dict(zip(s.names, map(float, s.positions)))
                base_T_cam = calibrated.fk(cameras[r.topic], q)  # the config's frame, as the calibration used
                positions = r.positions @ base_T_cam[:3, :3].T + base_T_cam[:3, 3]
                w.write_detections(OBJECTS_TOPIC, r.stamp, calibrated.base_frame, list(r.labels), positions, r.scores)
                n_objects += 1
        count = merge_bags(bag, {TF_TOPIC, TF_STATIC_TOPIC, OBJECTS_TOPIC}, gen, out, info.storage)
    return BagExport(out, len(states), n_objects, len(kept), count)


def _grouped(edges: Sequence[TfEdge]) -> Iterable[tuple[float, bool, list[tuple[str, str, np.ndarray]]]]:
    """Consecutive edges of one stamp and topic as one message."""
    group: list[TfEdge] = []
    for e in [*edges, None]:
        if group and (e is None or (e.stamp, e.static) != (group[0].stamp, group[0].static)):
            yield group[0].stamp, group[0].static, [(g.parent, g.child, g.transform) for g in group]
            group = []
        if e is not None:
            group.append(e)
