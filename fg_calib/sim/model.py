"""The robot model: nominal (what is published) and truth (what moves the cameras)."""

from __future__ import annotations

import difflib
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fg_calib import se3
from fg_calib.config import AXES
from fg_calib.errors import SchemaError
from fg_calib.robot import FixedFrame, KinematicTree, Offsets, RobotError, add_fixed_frames
from fg_calib.sim.scenario import MarkerSpec, OriginValue, RandomOrigin, Scenario, TruthEntry


def _joint_limits(urdf: Path) -> dict[str, tuple[float, float]]:
    """(lower, upper) of every revolute/prismatic joint with a <limit> (robot.py keeps no limits)."""
    out: dict[str, tuple[float, float]] = {}
    for elem in ET.parse(urdf).getroot().iter("joint"):
        lim = elem.find("limit")
        if elem.get("type") in ("revolute", "prismatic") and lim is not None:
            out[str(elem.get("name"))] = (float(lim.get("lower", "0")), float(lim.get("upper", "0")))
    return out


def did_you_mean(name: str, pool: Sequence[str]) -> str:
    """A message suffix naming the closest of ``pool`` to a misspelt ``name`` ('' when none is close)."""
    close = difflib.get_close_matches(name, list(pool), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


@dataclass
class Model:
    """The scenario's robot: the nominal tree, the drawn true offsets, and what the planner and renderer
    need of it (actuated joints, limits, camera chains)."""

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


def scenario_tree(sc: Scenario) -> KinematicTree:
    """The nominal robot: the scenario's URDF with the cameras' ``mount:`` frames added (its text,
    ``tree.source``, becomes nominal.urdf)."""
    try:
        tree = KinematicTree.load(sc.robot.urdf, sc.robot.base_frame, named_in="scenario")
    except RobotError as err:
        raise SchemaError.within("robot", err) from err
    assert tree.source is not None
    text = tree.source
    for i, cam in enumerate(sc.cameras):
        if cam.mount is None:
            continue
        m, joint = cam.mount, cam.mount_joint
        assert joint is not None
        frame = FixedFrame(joint, m.parent, cam.frame, (m.xyz[0], m.xyz[1], m.xyz[2]), (m.rpy[0], m.rpy[1], m.rpy[2]))
        try:
            text = add_fixed_frames(text, [frame], sc.robot.urdf)
        except RobotError as err:
            raise SchemaError.within(f"cameras[{i}].mount", err) from err
    if text is tree.source:
        return tree
    return KinematicTree.from_text(text, sc.robot.urdf, sc.robot.base_frame)


def build_model(sc: Scenario, rng: np.random.Generator) -> Model:
    """Check the scenario's cameras and joints against the URDF and draw the true offsets from ``rng``."""
    tree = scenario_tree(sc)
    for i, cam in enumerate(sc.cameras):
        if cam.frame not in tree.links:
            raise SchemaError(f"cameras[{i}].frame", f"the URDF {sc.robot.urdf} has no frame {cam.frame!r}"
                              f"{did_you_mean(cam.frame, sorted(tree.links))}: use a link name of the URDF",
                              frame=cam.frame)
        if not _below(tree, cam.frame):
            raise SchemaError(f"cameras[{i}].frame", f"frame {cam.frame!r} is not below robot.base_frame "
                                                     f"{tree.base_frame!r}: set robot.base_frame to a common ancestor",
                              frame=cam.frame)
    _check_marker_links(sc, tree)
    chains = [sorted({tree.position_source(j) for j in tree.chain(c.frame) if j.movable}) for c in sc.cameras]
    moving = sorted(link for link in tree.links if _below(tree, link) and any(j.movable for j in tree.chain(link)))
    order = _parent_first(tree)

    def joint_of(name: str, where: str, movable: bool) -> None:
        if name not in tree.joints:
            raise SchemaError(where, f"the URDF {sc.robot.urdf} has no joint {name!r}"
                                     f"{did_you_mean(name, sorted(tree.joints))}: use a joint name of the URDF",
                              joint=name)
        if movable and not tree.joints[name].movable:
            raise SchemaError(where, f"joint {name!r} is {tree.joints[name].type}: an angle offset needs a revolute, "
                                     "continuous or prismatic joint; use 'offset: origin' for a fixed joint",
                              joint=name)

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
                raise SchemaError(where, f"joint {j!r} has two true {entry.offset} offsets: give one entry per joint "
                                         "and kind", joint=j)
            if entry.offset == "origin":
                v = _true_origin(entry, rng)
                origin[j] = se3.xyz_rpy_to_matrix(np.array(v[:3]), np.array(v[3:]))
                values[(j, "origin")] = dict(zip(AXES, (float(x) for x in v)))
            else:
                scale = entry.random if isinstance(entry.random, float) else 0.0
                d = float(entry.value[k]) if isinstance(entry.value, tuple) else float(rng.uniform(-1.0, 1.0)) * scale
                angle[j] = d
                values[(j, "angle")] = d
    return Model(tree, Offsets(origin, angle), values, tree.actuated, _joint_limits(sc.robot.urdf), chains,
                  moving, order)


def marker_pose(m: MarkerSpec, true: bool = True) -> np.ndarray:
    """A marker's pose (link_T_target, or base_T_target when fixed): nominal, or the true one
    (nominal · Pose3(truth))."""
    t = se3.xyz_rpy_to_matrix(np.array(m.xyz, dtype=np.float64), np.array(m.rpy, dtype=np.float64))
    if true and m.truth is not None:
        v = [getattr(m.truth, a) for a in AXES]
        t = t @ se3.xyz_rpy_to_matrix(np.array(v[:3]), np.array(v[3:]))
    return t


def marker_points(m: MarkerSpec, link_poses: Mapping[str, np.ndarray]) -> np.ndarray:
    """The marker's true points in the base frame (n, 3), ``link_poses`` the true base_T_link of a pose."""
    local = np.array([pt.xyz for pt in m.labelled_points], dtype=np.float64).reshape(-1, 3)
    base_T = marker_pose(m) if m.kind == "fixed" else link_poses[str(m.link)] @ marker_pose(m)
    return se3.apply(base_T, local)


def marker_chain(model: Model, m: MarkerSpec) -> list[str]:
    """The /joint_states names that move an attached marker (none for a fixed one)."""
    if m.kind == "fixed":
        return []
    return sorted({model.tree.position_source(j) for j in model.tree.chain(str(m.link)) if j.movable})


def _check_marker_links(sc: Scenario, tree: KinematicTree) -> None:
    for i, m in enumerate(sc.markers):
        if m.link is not None and m.link not in tree.links:
            raise SchemaError(f"markers[{i}].link", f"the URDF {sc.robot.urdf} has no link {m.link!r}"
                              f"{did_you_mean(m.link, sorted(tree.links))}: use a link name of the URDF", frame=m.link)
        if m.link is not None and not _below(tree, m.link):
            raise SchemaError(f"markers[{i}].link", f"link {m.link!r} is not below robot.base_frame "
                                                    f"{tree.base_frame!r}", frame=m.link)


def _parent_first(tree: KinematicTree) -> list[Any]:
    """The joints in breadth-first order from the root, so each link's pose follows from its parent's."""
    order: list[Any] = []
    todo = [tree.root]
    children: dict[str, list[Any]] = {}
    for joint in tree.joints.values():
        children.setdefault(joint.parent, []).append(joint)
    while todo:
        for joint in children.get(todo.pop(0), []):
            order.append(joint)
            todo.append(joint.child)
    return order


def _true_origin(entry: TruthEntry, rng: np.random.Generator) -> list[float]:
    """The true origin offset (x, y, z, roll, pitch, yaw) of a truth entry: given, or drawn from ``rng``."""
    if isinstance(entry.value, OriginValue):
        return [getattr(entry.value, a) for a in AXES]
    r = entry.random
    assert isinstance(r, RandomOrigin)
    draws = rng.uniform(-1.0, 1.0, len(AXES))
    return [float(d) * (r.translation if a in AXES[:3] else r.rotation) if a in r.axes else 0.0
            for a, d in zip(AXES, draws)]
