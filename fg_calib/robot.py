"""Kinematic tree from a URDF: forward kinematics with calibration offsets, and URDF export.

This is the only module that imports yourdfpy. FK is our own (a product of 4x4 transforms along the
path) so that offsets can be applied anywhere and Jacobians can be built around them; it is tested
against yourdfpy's ``get_transform`` to 1e-12.

Offsets (docs/model.md, "Calibration parameters"): an origin offset ``Δ_j`` replaces ``origin_j`` by ``origin_j · Δ_j``;
an angle offset ``δ_j`` replaces ``q_j`` by ``q_j + δ_j``. Lengths in metres, angles in radians.
"""

from __future__ import annotations

import codecs
import logging
import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from fg_calib import se3, urdf_text
from fg_calib.errors import RobotError
from fg_calib.urdf_text import quoteattr

if TYPE_CHECKING:
    from fg_calib.config import LandmarkConfig

MOVABLE = ("revolute", "continuous", "prismatic")
# |length| (m) or |angle| (rad) of a joint's origin, axis or mimic beyond this is a typo or a poisoned
# file, not a robot (1 km; 1000 rad is 159 turns): refused at load like NaN and infinity, because
# downstream it only shows up as "nothing associates" or a meaningless fit
URDF_LIMIT = 1e3

# the joint numbers fg_calib reads or a user relies on: (element, attribute, count, bounded by URDF_LIMIT)
_JOINT_NUMBERS = (("origin", "xyz", 3, True), ("origin", "rpy", 3, True), ("axis", "xyz", 3, True),
                  ("limit", "lower", 1, False), ("limit", "upper", 1, False), ("limit", "effort", 1, False),
                  ("limit", "velocity", 1, False), ("mimic", "multiplier", 1, True), ("mimic", "offset", 1, True))
_COMPONENTS = {"xyz": ("x", "y", "z"), "rpy": ("roll", "pitch", "yaw")}
_XML_ENCODING = re.compile(rb"""^<\?xml[^>]*?encoding\s*=\s*["']([A-Za-z0-9._-]+)["']""")


def urdf_utf8(text: bytes, path: Path) -> bytes:
    """The URDF ``text`` as UTF-8 without a byte-order mark: what every later step parses and export writes.

    UTF-8 text (with or without a BOM) is kept byte for byte apart from the BOM; UTF-16 with a BOM and
    text in the encoding its XML declaration names are decoded and re-encoded as UTF-8, the declaration
    saying so (docs/config.md, "robot"). Anything else is refused here, before any bag is read, rather
    than when the calibrated URDF is written after the whole solve.
    """
    if text.startswith((codecs.BOM_UTF32_LE, codecs.BOM_UTF32_BE)):
        raise RobotError(f"URDF {path} is UTF-32 text: save it as UTF-8", file=path)
    if text.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        encoding = "utf-16"
    else:
        text = text.removeprefix(codecs.BOM_UTF8)
        if b"\0" in text:
            raise RobotError(f"URDF {path} holds NUL bytes (UTF-16 without a byte-order mark?): save it as UTF-8",
                             file=path)
        declared = _XML_ENCODING.match(text.lstrip())
        encoding = declared.group(1).decode("ascii") if declared else "utf-8"
        try:
            encoding = codecs.lookup(encoding).name
        except LookupError:
            raise RobotError(f"URDF {path} declares the unknown encoding {encoding!r}: save it as UTF-8",
                             file=path) from None
        if encoding in ("utf-8", "ascii"):
            encoding = "utf-8"
        elif encoding.startswith(("utf-16", "utf-32")):
            raise RobotError(f"URDF {path} declares {encoding.upper()} but has no byte-order mark: save it as "
                             "UTF-8 (or as UTF-16 with a byte-order mark)", file=path)
    try:
        body = text.decode(encoding)
    except UnicodeDecodeError as err:
        raise RobotError(f"URDF {path} is not {encoding.upper()} text (byte 0x{text[err.start]:02x} at offset "
                         f"{err.start}): save it as UTF-8", file=path) from err
    if encoding == "utf-8":
        return text
    body = body.removeprefix("\ufeff")
    body = re.sub(r"""^(\s*<\?xml[^>]*?encoding\s*=\s*)(["'])[^"']*\2""", r"\1\2utf-8\2", body, count=1)
    return body.encode("utf-8")


def _check_joint_numbers(root: ET.Element, path: Path) -> None:
    """Every number of every joint is finite, and lengths and angles within ±URDF_LIMIT (yourdfpy takes
    "nan" and "1e308" as they are; a NaN origin later surfaces as an association failure)."""
    for joint in root.findall("joint"):
        name = joint.get("name")
        for tag, attr, count, bounded in _JOINT_NUMBERS:
            elem = joint.find(tag)
            raw = None if elem is None else elem.get(attr)
            if raw is None:
                continue
            where = f"URDF {path}: joint {name!r} <{tag} {attr}=\"{raw}\">"
            try:
                values = [float(v) for v in raw.split()]
            except ValueError:
                values = []
            if len(values) != count:
                raise RobotError(f"{where}: expected {'one number' if count == 1 else f'{count} numbers'}: "
                                 f"fix the joint's <{tag}>", file=path, joint=name)
            for i, v in enumerate(values):
                part = f"{_COMPONENTS.get(attr, (attr,))[i]} = {raw.split()[i]}"
                if not math.isfinite(v):
                    raise RobotError(f"{where}: {part} is not a finite number: fix the joint's <{tag}>",
                                     file=path, joint=name)
                if bounded and abs(v) > URDF_LIMIT:
                    unit = "m" if (tag, attr) == ("origin", "xyz") else "rad" if attr == "rpy" else ""
                    raise RobotError(f"{where}: {part} is beyond ±{URDF_LIMIT:g}{' ' + unit if unit else ''} "
                                     f"(not a plausible robot): fix the joint's <{tag}>", file=path, joint=name)


def _check_xml(text: bytes, path: Path) -> ET.Element:
    """Fail with the parser's line and column before yourdfpy turns bad XML into an opaque TypeError."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as err:
        line, column = err.position
        raise RobotError(f"URDF {path} is not valid XML (line {line}, column {column + 1}): "
                         "check that it is a URDF file (expand xacro first)", file=path) from err
    if root.tag != "robot":
        raise RobotError(f"URDF {path}: the top element is <{root.tag}>, not <robot>: "
                         "check that it is the robot's URDF (expand xacro first)", file=path)
    return root


def _check_names(robot: ET.Element, path: Path) -> None:
    """The robot, every link and every joint has a name, and every joint a parent and a child link
    (yourdfpy fails on a missing name with a bare ``KeyError: 'name'`` and reads a missing link as None)."""
    for elem in [robot, *robot.findall("link"), *robot.findall("joint")]:
        if not elem.get("name"):
            raise RobotError(f"URDF {path}: a <{elem.tag}> has no name attribute: give every <{elem.tag}> a name",
                             file=path)
    for joint in robot.findall("joint"):
        name = joint.get("name")
        for role in ("parent", "child"):
            link = joint.find(role)
            if link is None or not link.get("link"):
                raise RobotError(f"URDF {path}: joint {name!r} has no <{role} link=\"...\"/>: name its {role} link",
                                 file=path, joint=name)


@dataclass(frozen=True)
class FixedFrame:
    """A frame to add to a URDF on a fixed joint (a camera mount the URDF lacks): ``parent_T_frame``
    is ``Pose3(xyz, rpy)`` (m, rad; URDF's fixed-axis roll-pitch-yaw)."""

    joint: str
    parent: str
    frame: str
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)


def add_fixed_frames(text: bytes, frames: list[FixedFrame], path: Path) -> bytes:
    """The URDF ``text`` with a ``<link>`` and a fixed ``<joint>`` per frame appended, all else as written.

    ``path`` only names the source in errors. Raises RobotError for a parent that is not a link, or a
    frame/joint name the URDF already has.
    """
    text = urdf_utf8(text, path)
    root = _check_xml(text, path)
    links = {e.get("name") for e in root.iter("link")}
    joints = {e.get("name") for e in root.iter("joint")}
    for f in frames:
        if f.parent not in links:
            raise RobotError(f"URDF {path} has no link {f.parent!r} to mount {f.frame!r} on: use a link of the URDF",
                             file=path, frame=f.parent)
        if f.frame in links:
            raise RobotError(f"URDF {path} already has a link {f.frame!r}: drop the mount (the URDF has the "
                             "camera) or name another frame", file=path, frame=f.frame)
        if f.joint in joints:
            raise RobotError(f"URDF {path} already has a joint {f.joint!r}: name the mount's joint differently",
                             file=path, joint=f.joint)
        links.add(f.frame)
        joints.add(f.joint)
    body = text.decode("utf-8")
    end = body.rfind("</robot>")
    if end < 0:  # <robot .../>: nothing to append inside
        raise RobotError(f"URDF {path}: an empty <robot/> element: check that it is the robot's URDF", file=path)

    def block(f: FixedFrame) -> str:
        note = f"camera mount {f.frame} on {f.parent}".replace("--", "- -")  # '--' may not occur in a comment
        xyz, rpy = " ".join(_fmt(v) for v in f.xyz), " ".join(_fmt(v) for v in f.rpy)
        return (f"\n  <!-- added by fg_calib: {note} -->\n"
                f"  <link name={quoteattr(f.frame)}/>\n"
                f"  <joint name={quoteattr(f.joint)} type=\"fixed\">\n"
                f"    <parent link={quoteattr(f.parent)}/>\n    <child link={quoteattr(f.frame)}/>\n"
                f"    <origin xyz=\"{xyz}\" rpy=\"{rpy}\"/>\n"
                f"  </joint>\n")

    added = "".join(block(f) for f in frames)
    return (body[:end].rstrip() + "\n" + added + body[end:]).encode("utf-8")


@dataclass(frozen=True)
class Joint:
    name: str
    type: str  # revolute | continuous | prismatic | fixed
    parent: str
    child: str
    origin: np.ndarray  # 4x4 parent_T_(joint frame at q=0)
    axis: np.ndarray  # unit 3-vector in the joint frame
    mimic: tuple[str, float, float] | None = None  # (source joint, multiplier, offset)

    @property
    def movable(self) -> bool:
        return self.type in MOVABLE

    def motion(self, q: float) -> np.ndarray:
        """The joint's own motion at position ``q`` (rad or m)."""
        if self.type in ("revolute", "continuous"):
            return se3.transform(se3.rot_axis(self.axis, q))
        if self.type == "prismatic":
            return se3.transform(translation=self.axis * q)
        return np.eye(4)


@dataclass(frozen=True)
class Offsets:
    """Calibration corrections: ``origin[j]`` is a 4x4 Δ_j, ``angle[j]`` a scalar δ_j (rad or m)."""

    origin: Mapping[str, np.ndarray] = field(default_factory=dict)
    angle: Mapping[str, float] = field(default_factory=dict)

    def edge(self, joint: Joint, q: float) -> np.ndarray:
        """parent_T_child of ``joint`` at reported position ``q`` with these corrections."""
        t = joint.origin
        if joint.name in self.origin:
            t = t @ self.origin[joint.name]
        return t @ joint.motion(q + self.angle.get(joint.name, 0.0))


NO_OFFSETS = Offsets()


class KinematicTree:
    """A URDF's joints as a tree rooted at ``base_frame``.

    ``fk(frame, q)`` gives ``base_T_frame``; ``q`` maps joint names to positions (mimic joints follow
    their source and need not be given).
    """

    def __init__(self, joints: Mapping[str, Joint], root: str, base_frame: str | None, path: Path | None,
                 name: str = "robot", source: bytes | None = None, added: Collection[str] = ()) -> None:
        self.joints = dict(joints)
        # joints that are not in the URDF text (attached landmarks' frames, with_landmarks): FK sees them,
        # calibrated_urdf leaves them out
        self.added = frozenset(added)
        self.root = root
        self.path = path  # names the URDF in messages
        self.source = source  # the URDF text, for export
        self.name = name
        self.links = {root} | {j.child for j in joints.values()} | {j.parent for j in joints.values()}
        self._parent_joint = {j.child: j for j in joints.values()}
        self.base_frame = base_frame or root
        if self.base_frame not in self.links:
            raise self._unknown("frame", self.base_frame, "robot.base_frame")

    # -- loading -------------------------------------------------------------------------------
    @classmethod
    def load(cls, path: Path, base_frame: str | None = None, named_in: str = "config") -> KinematicTree:
        """Read the URDF at ``path``; ``named_in`` is the kind of file whose ``robot.urdf`` gave it."""
        path = Path(path)
        if path.is_dir():
            raise RobotError(f"URDF {path} is a folder, not a file: fix robot.urdf in the {named_in}", file=path)
        if not path.is_file():
            raise RobotError(f"URDF {path} does not exist: fix robot.urdf in the {named_in}", file=path)
        try:
            text = path.read_bytes()
        except OSError as err:
            raise RobotError(f"URDF {path} cannot be read ({err.strerror}): check its permissions", file=path) from err
        return cls.from_text(text, path, base_frame)

    @classmethod
    def from_text(cls, text: bytes, path: Path, base_frame: str | None = None) -> KinematicTree:
        """Parse URDF ``text``; ``path`` names it in messages (and is where it came from, or will go)."""
        import io

        import yourdfpy  # the project's only yourdfpy import

        text = urdf_utf8(text, path)
        robot = _check_xml(text, path)
        _check_names(robot, path)
        _check_joint_numbers(robot, path)
        log = logging.getLogger("yourdfpy")
        level = log.level
        log.setLevel(logging.CRITICAL)  # it logs parse errors to stderr itself; ours is the one error: line
        try:
            urdf = yourdfpy.URDF.load(io.BytesIO(text), load_meshes=False, build_scene_graph=False,
                                      build_collision_scene_graph=False,
                                      filename_handler=yourdfpy.filename_handler_null)
        except Exception as err:  # yourdfpy/lxml raise many types for bad XML
            raise RobotError(f"URDF {path} cannot be parsed ({type(err).__name__}: {err}): "
                             "check that it is a valid URDF (expand xacro first)", file=path) from err
        finally:
            log.setLevel(level)
        joints: dict[str, Joint] = {}
        parent_joint: dict[str, str] = {}  # child link -> the joint it hangs from
        for j in urdf.robot.joints:
            if j.name in joints:
                raise RobotError(f"URDF {path}: two joints are named {j.name!r}: give each joint its own name",
                                 file=path, joint=j.name)
            if j.child in parent_joint:
                raise RobotError(f"URDF {path}: link {j.child!r} is the child of two joints, "
                                 f"{parent_joint[j.child]!r} and {j.name!r}: a link hangs from one joint; "
                                 "remove one of them or give it another child link", file=path, joint=j.name)
            parent_joint[j.child] = j.name
            if j.type not in MOVABLE + ("fixed",):
                raise RobotError(f"URDF {path}: joint {j.name!r} has type {j.type!r}; "
                                 "only revolute, continuous, prismatic and fixed joints are supported",
                                 file=path, joint=j.name)
            origin = np.eye(4) if j.origin is None else np.asarray(j.origin, dtype=np.float64)
            axis = np.array([1.0, 0.0, 0.0]) if j.axis is None else np.asarray(j.axis, dtype=np.float64)
            norm = float(np.linalg.norm(axis))
            if j.type in MOVABLE and norm == 0.0:
                raise RobotError(f"URDF {path}: joint {j.name!r} has a zero axis", file=path, joint=j.name)
            mimic = None
            if j.mimic is not None:
                mimic = (j.mimic.joint, float(j.mimic.multiplier or 1.0), float(j.mimic.offset or 0.0))
            joints[j.name] = Joint(j.name, j.type, j.parent, j.child, origin, axis / (norm or 1.0), mimic)
        links = {link.name for link in urdf.robot.links}
        if not links:
            raise RobotError(f"URDF {path}: it has no links: check that it is the robot's URDF (expand xacro first)",
                             file=path)
        for j in joints.values():
            for role, link in (("parent", j.parent), ("child", j.child)):
                if link not in links:
                    raise RobotError(f"URDF {path}: joint {j.name!r} names {role} link {link!r}, which is not a "
                                     "<link> of the URDF: fix the joint or add the link", file=path, joint=j.name)
        children = {j.child for j in joints.values()}
        roots = [link.name for link in urdf.robot.links if link.name not in children]
        if len(roots) != 1:
            raise RobotError(f"URDF {path}: expected one root link, found {roots or 'none (a cycle)'}", file=path)
        root = roots[0]
        return cls(joints, root, base_frame, path, urdf.robot.name, text)

    # -- structure -----------------------------------------------------------------------------
    def _unknown(self, kind: Literal["frame", "joint"], name: str, where: str) -> RobotError:
        """``where`` (the key path or option that names it) gives a frame or joint the URDF lacks."""
        import difflib

        pool = sorted(self.links if kind == "frame" else self.joints)
        close = difflib.get_close_matches(name, pool, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        src = f" {self.path}" if self.path else ""
        detail = f"the URDF{src} has no {kind} {name!r}{hint}"
        return RobotError(f"{where}: {detail}", file=self.path, key=where, detail=detail, **{kind: name})

    def check_frame(self, frame: str, where: str) -> None:
        if frame not in self.links:
            raise self._unknown("frame", frame, where)

    def joint(self, name: str, where: str = "joint") -> Joint:
        if name not in self.joints:
            raise self._unknown("joint", name, where)
        return self.joints[name]

    def parent_joint(self, link: str) -> Joint:
        return self._parent_joint[link]

    def path_from_root(self, frame: str) -> list[Joint]:
        """Joints from the URDF root down to ``frame``, in order."""
        chain: list[Joint] = []
        while frame != self.root:
            j = self._parent_joint[frame]
            chain.append(j)
            frame = j.parent
        return chain[::-1]

    def chain(self, frame: str) -> list[Joint]:
        """Joints from ``base_frame`` down to ``frame``; ``frame`` must lie below the base frame."""
        self.check_frame(frame, "frame")
        full = self.path_from_root(frame)
        if self.base_frame == self.root:
            return full
        names = [j.child for j in full]
        if self.base_frame not in names:
            raise RobotError(f"frame {frame!r} is not below the base frame {self.base_frame!r}: "
                             "set robot.base_frame to a common ancestor of all camera frames", file=self.path,
                             frame=frame)
        return full[names.index(self.base_frame) + 1:]

    @property
    def actuated(self) -> list[str]:
        """Movable, non-mimic joint names (what /joint_states must provide), in URDF order."""
        return [j.name for j in self.joints.values() if j.movable and j.mimic is None]

    def position_source(self, joint: Joint) -> str:
        """The /joint_states name that drives ``joint`` (its mimic source, or itself)."""
        return joint.mimic[0] if joint.mimic is not None else joint.name

    def position(self, joint: Joint, q: Mapping[str, float]) -> float:
        """Reported position of ``joint``; mimic joints follow their source."""
        if not joint.movable:
            return 0.0
        if joint.mimic is not None:
            src, mult, off = joint.mimic
            return mult * q[src] + off
        return q[joint.name]

    # -- kinematics ----------------------------------------------------------------------------
    def fk(self, frame: str, q: Mapping[str, float], offsets: Offsets = NO_OFFSETS) -> np.ndarray:
        """base_T_frame at joint positions ``q`` (only the joints on the path are read)."""
        self.check_frame(frame, "frame")
        t = self._root_T(frame, q, offsets)
        if self.base_frame != self.root:
            t = se3.inverse(self._root_T(self.base_frame, q, offsets)) @ t
        return t

    def _root_T(self, frame: str, q: Mapping[str, float], offsets: Offsets) -> np.ndarray:
        t = np.eye(4)
        for j in self.path_from_root(frame):
            try:
                t = t @ offsets.edge(j, self.position(j, q))
            except KeyError as err:
                raise RobotError(f"no position for joint {err.args[0]!r} (needed for frame {frame!r})",
                                 joint=str(err.args[0]), frame=frame) from err
        return t

    def joint_position_from_edge(self, joint: Joint, parent_T_child: np.ndarray) -> float:
        """Recover a joint's position from its TF edge (inverse of ``origin · motion(q)``)."""
        rel = se3.inverse(joint.origin) @ parent_T_child
        if joint.type == "prismatic":
            return float(rel[:3, 3] @ joint.axis)
        return se3.rotation_angle_about(rel[:3, :3], joint.axis)

    # -- export --------------------------------------------------------------------------------
    def corrected_origin(self, joint: Joint, offsets: Offsets) -> np.ndarray:
        """The joint origin with Δ applied and the angle offset baked in (origin · Δ · motion(δ))."""
        t = joint.origin
        if joint.name in offsets.origin:
            t = t @ offsets.origin[joint.name]
        if joint.name in offsets.angle:
            t = t @ joint.motion(offsets.angle[joint.name])
        return t

    def with_offsets(self, offsets: Offsets) -> KinematicTree:
        """A copy whose joint origins are ``corrected_origin`` (the offsets baked into the model).

        FK of the copy without offsets equals FK of this tree with ``offsets``. Use it to solve for
        further corrections on top of an earlier calibration; export URDFs from the original tree
        (``calibrated_urdf`` edits the source text, so on a copy it would drop the baked part of
        joints it is not given offsets for), and read /tf angles with the original tree.
        """
        joints = {name: Joint(j.name, j.type, j.parent, j.child, self.corrected_origin(j, offsets), j.axis, j.mimic)
                  for name, j in self.joints.items()}
        return KinematicTree(joints, self.root, self.base_frame, self.path, self.name, self.source, self.added)

    def with_landmarks(self, landmarks: Sequence[LandmarkConfig]) -> KinematicTree:
        """A copy with each attached landmark's frame ``<name>`` on a fixed joint ``<name>_joint`` under its
        ``link`` (origin link_T_target = its xyz/rpy), so that FK, chains and origin offsets reach it. The
        joints are not in the URDF text: calibrated_urdf leaves them out. Idempotent (a joint already
        added is kept). RobotError (naming ``landmarks[i].link``) for a link the URDF lacks, or a
        name the URDF already uses."""
        joints = dict(self.joints)
        added = set(self.added)
        for i, lm in enumerate(landmarks):
            if lm.kind != "attached" or lm.joint in added:
                continue
            assert lm.link is not None  # config checks it
            self.check_frame(lm.link, f"landmarks[{i}].link")
            if lm.name in self.links or lm.joint in joints:
                taken = "link" if lm.name in self.links else "joint"
                raise RobotError(f"landmarks[{i}].name: the URDF {self.path} already has a {taken} "
                                 f"{lm.name if taken == 'link' else lm.joint!r}: name the landmark differently "
                                 f"(its frame is '<name>', its joint '<name>_joint')", file=self.path,
                                 key=f"landmarks[{i}].name")
            xyz, rpy = (np.array(v, dtype=np.float64) for v in lm.pose)
            joints[lm.joint] = Joint(lm.joint, "fixed", lm.link, lm.name, se3.xyz_rpy_to_matrix(xyz, rpy),
                                     np.array([1.0, 0.0, 0.0]))
            added.add(lm.joint)
        if added == set(self.added):
            return self
        return KinematicTree(joints, self.root, self.base_frame, self.path, self.name, self.source, added)

    def calibrated_urdf(self, offsets: Offsets, comment: str | None = None,
                        free: Mapping[str, Collection[str]] | None = None) -> bytes:
        """The source URDF text with the calibrated joints' ``<origin>`` numbers replaced; every other byte
        is kept as written (docs/outputs.md, "calibrated.urdf").

        ``free``: per joint with an origin offset, its free config axes (x, y, z, roll, pitch, yaw); the
        ``xyz`` (``rpy``) of an origin is rewritten only when a translation (rotation) axis was free or an
        angle offset of a prismatic (revolute) joint is baked in, and a number that did not change keeps
        its text, so that axes held by the locked prior do not gain ~1e-12 of noise. Without ``free``
        (or for a joint it does not name) every axis whose part of Δ is not exactly the identity counts
        as free. ``comment`` goes on a new line after the ``<robot>`` tag. The text is edited
        (urdf_text.py) rather than re-serialised, so mesh URIs, comments, CDATA, ``xacro:`` prefixes,
        transmission blocks and attribute order stay.
        """
        if self.source is None:
            raise RobotError("no source URDF to export from")
        text = self.source.decode("utf-8")
        try:
            found = urdf_text.top_level_joints(text)
            root = urdf_text.root_tag(text)
        except urdf_text.ScanError as err:
            raise RobotError(f"URDF {self.path}: cannot locate its joints in the text ({err})", file=self.path) from err
        nl = urdf_text.newline(text)
        edits: list[tuple[int, int, str]] = []
        for name in sorted((set(offsets.origin) | set(offsets.angle)) - self.added):
            joint, where = self.joints[name], found.get(name)
            if where is None:
                raise RobotError(f"URDF {self.path}: joint {name!r} is not a top-level <joint> of the text",
                                 file=self.path, joint=name)
            axes = None if free is None else free.get(name)  # a joint it does not name: judged from Δ
            moved_t, moved_r = _moved_parts(joint, offsets, axes)
            corrected = self.corrected_origin(joint, _without_locked(offsets, name, axes))
            values: dict[str, str] = {}
            origin = where.origin
            for attr, moved, new in (("xyz", moved_t, corrected[:3, 3]),
                                     ("rpy", moved_r, np.array(se3.matrix_to_rpy(corrected[:3, :3])))):
                raw = None if origin is None or attr not in origin.attrs else origin.attrs[attr].value
                patched = _patched_numbers(raw, new, attr == "rpy") if moved else None
                if patched is None:
                    continue
                values[attr] = patched
                if origin is not None and raw is not None:
                    a = origin.attrs[attr]
                    edits.append((a.start, a.end, patched))
            if origin is None:
                if values:
                    xyz, rpy = values.get("xyz", "0 0 0"), values.get("rpy", "0 0 0")
                    indent = urdf_text.child_indent(text, where.tag)
                    edits.append((where.tag.end, where.tag.end, f'{nl}{indent}<origin xyz="{xyz}" rpy="{rpy}"/>'))
            else:
                added = "".join(f' {attr}="{v}"' for attr, v in values.items() if attr not in origin.attrs)
                if added:
                    edits.append((origin.attrs_end, origin.attrs_end, added))
        if comment:
            note = comment.replace("--", "- -")  # '--' may not occur in a comment
            edits.append((root.end, root.end, f"{nl}{urdf_text.child_indent(text, root)}<!--{note}-->"))
        return urdf_text.apply(text, edits).encode("utf-8")


def _moved_parts(joint: Joint, offsets: Offsets, free: Collection[str] | None) -> tuple[bool, bool]:
    """Whether the corrected origin's translation and rotation may differ from the URDF's (free axes, or
    a baked-in angle offset); ``free`` None: judged from Δ itself."""
    delta = offsets.origin.get(joint.name)
    if delta is None:
        moved_t = moved_r = False
    elif free is None:
        moved_t = bool(np.any(delta[:3, 3] != 0.0))
        moved_r = not np.array_equal(delta[:3, :3], np.eye(3))
    else:
        moved_t = any(a in free for a in ("x", "y", "z"))
        moved_r = any(a in free for a in ("roll", "pitch", "yaw"))
    if joint.name in offsets.angle and joint.movable:
        moved_t |= joint.type == "prismatic"
        moved_r |= joint.type != "prismatic"
    return moved_t, moved_r


def _without_locked(offsets: Offsets, joint: str, free: Collection[str] | None) -> Offsets:
    """``offsets`` with the locked axes of ``joint``'s Δ set to exactly zero: the locked prior leaves
    ~1e-12 there, which is not a correction (``free`` None: Δ as it is)."""
    delta = offsets.origin.get(joint)
    if delta is None or free is None or set(se3.AXES) <= set(free):
        return offsets
    values = dict(se3.xyz_rpy_dict(delta))
    clean = np.array([values[a] if a in free else 0.0 for a in se3.AXES])
    return Offsets({**offsets.origin, joint: se3.xyz_rpy_to_matrix(clean[:3], clean[3:])}, offsets.angle)


# a recomputed angle this close to the URDF's is the rpy round trip's rounding, not a correction: its text stays
_RPY_UNCHANGED = 1e-12


def _patched_numbers(raw: str | None, new: np.ndarray, angles: bool) -> str | None:
    """The attribute text for the numbers ``new``: each number that did not change keeps its text (angles
    are first moved by whole turns next to the URDF's); None when none changed."""
    tokens = raw.split() if raw is not None else ["0", "0", "0"]
    old = [float(t) for t in tokens]
    out, changed = [], False
    for token, was, value in zip(tokens, old, map(float, new)):
        if angles:
            value += 2 * math.pi * round((was - value) / (2 * math.pi))
            same = abs(value - was) <= _RPY_UNCHANGED
        else:
            same = value == was
        out.append(token if same else _fmt(value))
        changed |= not same
    return " ".join(out) if changed else None


def _fmt(v: float) -> str:
    """Shortest text that round-trips the double exactly (1e-9 reproduction needs full precision)."""
    v = float(v)
    return "0" if v == 0.0 or math.isclose(v, 0.0, abs_tol=1e-300) else repr(v)
