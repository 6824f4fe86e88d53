"""Structural gauges of rigs that see only landmarks on the robot (analysis.absorbed_constants): which
calibration axes a free 6-DoF mount absorbs at every joint position, checked against forward kinematics
(the absorbed change leaves camera_T_target unchanged at random joint positions; a change it does not
absorb moves it)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from fg_calib import config, se3
from fg_calib.analysis import absorbed_constants
from fg_calib.graph.params import parameter_specs
from fg_calib.robot import KinematicTree, Offsets

# a stand camera on the world; a two-joint arm (j1 about z, j2 about y) with a flange; a target on the tool
URDF = """<robot name="rig">
  <link name="world"/><link name="camera"/><link name="l1"/><link name="l2"/><link name="tool"/>
  <joint name="camera_joint" type="fixed"><parent link="world"/><child link="camera"/>
    <origin xyz="1.0 0.2 0.8" rpy="0.1 0.9 -2.8"/></joint>
  <joint name="j1" type="revolute"><parent link="world"/><child link="l1"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.05 0 0.2" rpy="0.2 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="flange" type="fixed"><parent link="l2"/><child link="tool"/>
    <origin xyz="0.3 0 0.05" rpy="0 0.3 0"/></joint>
</robot>
"""
ALL = ["x", "y", "z", "roll", "pitch", "yaw"]


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    d = tmp_path_factory.mktemp("rig")
    (d / "rig.urdf").write_text(URDF)
    cfg = config.parse({
        "robot": {"urdf": "rig.urdf"}, "bags": [{"path": "x.yaml"}],
        "cameras": [{"name": "stand", "frame": "camera", "topic": "/poses", "observation": "pose"}],
        "landmarks": [{"name": "target", "kind": "attached", "link": "tool", "labels": ["t"],
                       "xyz": [0.1, 0.0, 0.02], "rpy": [0.0, 0.4, 0.0], "free": ALL}],
        "parameters": [{"joint": "camera_joint", "offset": "origin", "free": ALL},
                       {"joint": "j1", "offset": "origin", "free": ["z", "yaw", "x"]},
                       {"joint": "j2", "offset": "origin", "free": ["y", "pitch", "x", "roll"]},
                       {"joint": "flange", "offset": "origin", "free": ["x", "roll"]}],
        "output": {"dir": "out"}}, d / "cfg.yaml")
    tree = KinematicTree.load(d / "rig.urdf").with_landmarks(cfg.landmarks)
    specs = parameter_specs(cfg, tree)
    problem = SimpleNamespace(specs=specs, observers={"camera": {"target"}},
                              landmark_configs={"target": cfg.landmarks[0]})
    return tree, absorbed_constants(problem, tree)  # type: ignore[arg-type]


def test_each_mount_absorbs_its_run_and_the_commuting_parts(rig):
    _, absorbed = rig
    assert set(absorbed) == {"camera_joint", "target_joint"}
    # before j1's motion: the stand and j1's origin share one run of the product camera⁻¹·target
    assert {"j1.z", "j1.yaw", "j1.x"} <= absorbed["camera_joint"]
    assert not {"j2.y", "flange.x"} & absorbed["camera_joint"]
    # after j2's motion: flange and target; j2's y and pitch commute with its motion about y and cross it
    assert absorbed["target_joint"] >= {"flange.x", "flange.roll", "j2.y", "j2.pitch"}
    assert not {"j2.x", "j2.roll", "j1.z", "j1.x"} & absorbed["target_joint"]


def _moved(tree: KinematicTree, offsets: Offsets, q: dict[str, float]) -> np.ndarray:
    return se3.inverse(tree.fk("camera", q, offsets)) @ tree.fk("target", q, offsets)


def _tangent(joint: str, axis: str, value: float) -> Offsets:
    v = np.zeros(6)
    v[ALL.index(axis)] = value
    return Offsets({joint: se3.xyz_rpy_to_matrix(v[:3], v[3:])})


@pytest.mark.parametrize(("joint", "axis", "absorbed"), [
    ("j2", "y", True), ("j2", "pitch", True), ("flange", "roll", True), ("j2", "x", False), ("j2", "roll", False),
])
def test_absorbed_means_no_pose_sees_it(rig, joint, axis, absorbed):
    """Change one axis, let the target mount compensate at one pose, then look at random poses."""
    tree, found = rig
    assert (f"{joint}.{axis}" in found["target_joint"]) == absorbed
    change = _tangent(joint, axis, 0.03)
    q0 = {"j1": 0.0, "j2": 0.0}
    tool0 = tree.fk("tool", q0)
    tool1 = tree.fk("tool", q0, change)
    mount = tree.joints["target_joint"].origin
    fix = se3.inverse(mount) @ se3.inverse(tool1) @ tool0 @ mount  # the target mount's compensation at q0
    both = Offsets({**change.origin, "target_joint": fix})
    rng = np.random.default_rng(4)
    worst = 0.0
    for _ in range(6):
        q = {"j1": float(rng.uniform(-2, 2)), "j2": float(rng.uniform(-2, 2))}
        worst = max(worst, float(np.abs(_moved(tree, both, q) - _moved(tree, Offsets(), q)).max()))
    assert (worst < 1e-12) if absorbed else (worst > 1e-3)
