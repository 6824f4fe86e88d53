"""``fgcalib inspect``: what the bags hold, whether the URDF explains their /tf, and what the data
can observe — without solving; or, on a result folder, the estimates, gauge and correlations.

Every section is computed independently, so one problem (say, a camera topic missing from a bag)
is reported as a finding while the other sections still run.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fg_calib import analysis, pipeline, se3
from fg_calib.bags import BagError, JointState, PlainLayout, TfEdge, bag_info, layout_of, read_bag
from fg_calib.calibration_file import jitter_block
from fg_calib.camera_model import convention
from fg_calib.config import Config
from fg_calib.errors import InspectError as InspectError  # re-exported: the inspect command's error
from fg_calib.graph import build_problem
from fg_calib.observations import DataError, JointTracks, joint_value_problem
from fg_calib.results import Prepared
from fg_calib.robot import KinematicTree, RobotError

CONSISTENT = 1e-6  # m / rad: larger deviations of a /tf edge from the URDF are reported


@dataclass
class EdgeCheck:
    parent: str
    child: str
    joint: str | None  # the URDF joint between them, None when the URDF has no such edge
    static: bool
    samples: int
    max_translation: float  # m
    max_rotation: float  # rad
    mode: str  # how the joint position was known: fixed | joint_states | from_tf | unchecked
    on_camera_chain: bool = False

    @property
    def consistent(self) -> bool:
        # False for NaN deviations too (comparisons with NaN are false)
        return self.joint is not None and self.max_translation < CONSISTENT and self.max_rotation < CONSISTENT


def _worst(a: float, b: float) -> float:
    """The larger deviation, NaN if either is (``max`` keeps its first argument over a NaN: a non-finite
    edge would read as "consistent, 0.00 mm")."""
    return float("nan") if math.isnan(a) or math.isnan(b) else max(a, b)


def _rotation_angle(r: np.ndarray) -> float:
    """Angle of a rotation matrix (atan2 form: acos loses precision near zero)."""
    s = 0.5 * np.linalg.norm([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    return math.atan2(float(s), 0.5 * (float(np.trace(r)) - 1.0))


def tf_consistency(tree: KinematicTree, bag: Path, joint_topic: str | None, sync_tolerance: float,
                   progress: Callable[[str, int, int], None] | None = None) -> list[EdgeCheck]:
    """Compare every /tf and /tf_static edge of ``bag`` with the URDF; ``progress(pass, done, total)``.

    Dynamic edges use the bag's joint states (interpolated at the edge stamp) when ``joint_topic``
    is given and present; otherwise the joint position is recovered from the edge itself, which
    still checks the joint origin and every motion off the joint axis.
    """
    by_edge = {(j.parent, j.child): j for j in tree.joints.values()}
    samples: dict[str, array] = {}
    try:
        info = bag_info(bag)
        if joint_topic not in info.topics:
            joint_topic = None
    except BagError:
        joint_topic = None
    # two passes (joint states, then /tf) so that no /tf message is held: /tf is the bulk of a long bag
    if joint_topic is not None:
        cb = None if progress is None else (lambda d, t: progress("joint states", d, t))
        for rec in read_bag(bag, joint_topic=joint_topic, tf=False, detection_topics=[], progress=cb):
            if isinstance(rec, JointState):
                for n, v in zip(rec.names, rec.positions):
                    if joint_value_problem(float(v)) is None:  # else the edge's own angle is used
                        samples.setdefault(n, array("d")).extend((rec.stamp, float(v)))
    tracks = JointTracks.build(samples)
    checks: dict[tuple[str, str, bool], EdgeCheck] = {}
    cb = None if progress is None else (lambda d, t: progress("tf", d, t))
    for e in read_bag(bag, joint_topic=None, tf=True, detection_topics=[], progress=cb):
        if not isinstance(e, TfEdge):
            continue
        joint = by_edge.get((e.parent, e.child))
        key = (e.parent, e.child, e.static)
        chk = checks.setdefault(key, EdgeCheck(e.parent, e.child, joint.name if joint else None, e.static,
                                               0, 0.0, 0.0, "unchecked"))
        chk.samples += 1
        if joint is None:
            continue
        if not joint.movable:
            expected, chk.mode = joint.origin, "fixed"
        else:
            src = tree.position_source(joint)
            q = float("nan")
            if src in tracks.stamps:
                q = float(tracks.at(src, np.array([e.stamp]), sync_tolerance)[0])
                if joint.mimic is not None and not math.isnan(q):
                    q = joint.mimic[1] * q + joint.mimic[2]
            chk.mode = "joint_states"
            if math.isnan(q):
                q, chk.mode = tree.joint_position_from_edge(joint, e.transform), "from_tf"
            expected = joint.origin @ joint.motion(q)
        diff = se3.inverse(expected) @ e.transform
        chk.max_translation = _worst(chk.max_translation, float(np.linalg.norm(diff[:3, 3])))
        chk.max_rotation = _worst(chk.max_rotation, _rotation_angle(diff[:3, :3]))
    return sorted(checks.values(), key=lambda c: (-max(c.max_translation, c.max_rotation), c.parent, c.child))


@dataclass
class Inspection:
    bags: list[dict[str, Any]] = field(default_factory=list)
    tf: list[dict[str, Any]] = field(default_factory=list)
    data: dict[str, Any] = field(default_factory=dict)
    observability: dict[str, Any] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def observability_report(prep, problem, values) -> dict[str, Any]:
    post = analysis.posterior(problem, values)
    obs = analysis.observability(problem, values, post, prep.tree)
    return {
        "axes": [a.name for a in obs.axes],
        "eigenvalues": [float(w) for w in obs.eigenvalues],
        "unobservable": [d.as_dict() for d in obs.unobservable],
        "weakly_observable": [d.as_dict() for d in obs.weak],
        "no_effect": obs.no_effect,
        "indices": obs.indices,
        "posterior_sigma": dict(zip([a.name for a in post.axes], map(float, post.sigma))),
        "prior_sigma": {a.name: a.prior_sigma for a in post.axes},
        "shrinkage": {a.name: 1.0 - float(s) / a.prior_sigma for a, s in zip(post.axes, post.sigma)},
    }


def inspect_config(cfg: Config, progress: Callable[[str, int, int], None] | None = None,
                   status: Callable[[str], None] | None = None) -> Inspection:
    """Every section of ``fgcalib inspect CONFIG``: bag contents, /tf vs the URDF, the calibration data and
    its observability; ``progress(stage, done, total)``, ``status(text)`` for the steps after the reading."""
    say = status or (lambda _text: None)
    out = Inspection()
    tree = KinematicTree.load(cfg.robot.urdf, cfg.robot.base_frame)
    chain_joints = set()
    for i, cam in enumerate(cfg.cameras):
        try:
            chain_joints |= {j.name for j in tree.chain(cam.frame)}
        except RobotError as err:
            out.problems.append(f"cameras[{i}]: {err}")
    bag_paths = cfg.bag_paths()
    for path, bag_cfg in bag_paths:
        _inspect_bag(cfg, tree, path, bag_cfg.group, chain_joints, out, progress,
                     layout_of(path, bag_cfg.format, bag_cfg.mapping))
    try:
        prep = pipeline.prepare(cfg, progress, status=status)
    except (BagError, DataError, RobotError) as err:
        out.problems.append(f"calibration data: {err}")
        return out
    out.data = _data_summary(prep)
    for c, intr in sorted(prep.data.intrinsics.items()):  # what a pixel camera's model is built on
        cam = cfg.cameras[c]
        values = ", ".join(f"{n} {x:.6g}" for n, x in zip(intr.names, intr.vector()))
        axes = convention(cam.frame, cam.intrinsics.optical if cam.intrinsics else None)
        out.notes.append(f"camera {cam.name!r} (2-D views): intrinsics from {intr.source}: {intr.model} {values}; "
                         f"frame {cam.frame}: {axes}"
                         + (f"; refined: {', '.join(cam.intrinsics.free)}" if cam.intrinsics and cam.intrinsics.free
                            else ""))
    say("building the graph")
    problem = build_problem(cfg, prep.tree, prep.data, prep.assoc, prep.specs)
    try:
        pipeline.check_redundancy(problem)
    except DataError as err:
        out.problems.append(f"calibration data: {err}")
    say("observability (at the nominal calibration)")
    out.observability = observability_report(prep, problem, problem.initial)
    for name in out.observability["no_effect"]:
        out.problems.append(f"parameter {name}: its joint is on no camera's chain, so no data can determine "
                            "it; remove it from parameters")
    return out


def _inspect_bag(cfg: Config, tree: KinematicTree, path: Path, group: str | None, chain_joints: set[str],
                 out: Inspection, progress: Callable[[str, int, int], None] | None,
                 layout: PlainLayout | None = None) -> None:
    """One bag's contents, its missing topics and its /tf edges against the URDF, into ``out``; a plain-file
    dataset (``layout``) has no joint topic and no /tf to check."""
    try:
        info = bag_info(path, layout)
    except BagError as err:
        out.problems.append(str(err))
        return
    out.bags.append({
        "path": str(path), "storage": info.storage, "group": group,
        "messages": info.message_count, "start": info.start, "end": info.end,
        "duration_s": info.end - info.start,
        "topics": {t.name: {"type": t.msgtype, "count": t.count} for t in info.topics.values()},
    })
    for cam in cfg.cameras:
        if cam.topic not in info.topics:
            out.problems.append(f"{path.name}: camera {cam.name!r} topic {cam.topic} is not in the bag")
    if layout is not None:
        return
    if cfg.kinematics.source == "joint_states" and cfg.kinematics.topic not in info.topics:
        out.problems.append(f"{path.name}: joint topic {cfg.kinematics.topic} is not in the bag")
    try:
        cb = None if progress is None else (lambda what, d, t, p=path: progress(f"{what} {p.name}", d, t))
        checks = tf_consistency(tree, path, cfg.kinematics.topic, cfg.kinematics.sync_tolerance, cb)
    except BagError as err:
        out.problems.append(str(err))
        return
    for c in checks:
        c.on_camera_chain = c.joint in chain_joints
        row = {"bag": path.name, "parent": c.parent, "child": c.child, "joint": c.joint, "static": c.static,
               "samples": c.samples, "max_translation": c.max_translation, "max_rotation": c.max_rotation,
               "mode": c.mode, "consistent": c.consistent, "on_camera_chain": c.on_camera_chain}
        out.tf.append(row)
        if c.joint is None or c.consistent:
            continue
        if not c.on_camera_chain:
            out.notes.append(
                f"{path.name}: /tf edge {c.parent} -> {c.child} (joint {c.joint}, on no camera chain) deviates "
                f"from the URDF by {c.max_translation * 1000:.3f} mm / {math.degrees(c.max_rotation):.4f} deg")
        else:
            out.problems.append(
                f"{path.name}: /tf edge {c.parent} -> {c.child} (joint {c.joint}) deviates from the URDF by "
                f"{c.max_translation * 1000:.3f} mm / {math.degrees(c.max_rotation):.4f} deg: the URDF does "
                "not describe the robot that recorded this bag")


def _data_summary(prep: Prepared) -> dict[str, Any]:
    """What the calibration would use: scenes, detections, views, landmarks and what was dropped."""
    d = prep.data
    return {
        "scenes": len(d.scenes), "detections": dict(d.detections_per_camera), "views": len(d.views),
        "landmarks": len(prep.assoc.landmarks),
        "observations": sum(len(lm.views) for lm in prep.assoc.landmarks),
        "dropped": dict(d.dropped + prep.assoc.dropped),
        "landmarks_per_scene": {str(s.index): sum(1 for lm in prep.assoc.landmarks if lm.scene == s.index)
                                for s in d.scenes},
        **jitter_block(d.joint_jitter),
        **({"landmark_kinds": landmark_kinds(prep)} if prep.cfg.landmarks else {}),
    }


def landmark_kinds(prep: Prepared) -> dict[str, dict[str, int]]:
    """Per landmark kind: the landmarks (free: associated objects; fixed/attached: the configured landmarks
    seen) and their observations (views)."""
    out = {"free": {"landmarks": len(prep.assoc.landmarks),
                    "observations": sum(len(lm.views) for lm in prep.assoc.landmarks)}}
    for kind in ("fixed", "attached"):
        mine = [t for t in prep.assoc.targets if t.kind == kind]
        out[kind] = {"landmarks": len({t.target for t in mine}), "observations": sum(len(t.views) for t in mine)}
    return out
