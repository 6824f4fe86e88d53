"""Outputs ROS consumes (docs/outputs.md): static_tf.launch/.yaml/.txt in the result folder, and
``fgcalib export-bag``'s corrected copy of a bag (ROS 1 and ROS 2)."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import yaml

from fg_calib import cli, config, manifest, se3
from fg_calib.bags import (
    BagError,
    BagWriter,
    DetectionArray,
    JointState,
    TfEdge,
    bag_info,
    quaternion_to_matrix,
    read_bag,
)
from fg_calib.robot import KinematicTree, Offsets
from fg_calib.ros_outputs import OBJECTS_TOPIC, export_bag, mounts, write_static_tf
from tests.ros1_tools import SYSTEM_PYTHON, system_imports

ROOT = Path(__file__).resolve().parents[1]
DEMO_CFG = ROOT / "configs" / "demo.yaml"
SCENE = ROOT / "data" / "demo" / "sim" / "scenes" / "scene_000.bag"
CAMERAS = ("chest_camera_link", "arm_camera_link")


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def result(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ros") / "demo"
    assert cli.main(["run", str(DEMO_CFG), "--out", str(out), "--no-report", "--quiet"]) == 0
    return out


def _matrix(xyz, quat) -> np.ndarray:
    return se3.transform(quaternion_to_matrix(*quat), np.asarray(xyz, dtype=np.float64))


def _check_mount(tree: KinematicTree, parent: str, child: str, m: np.ndarray) -> None:
    q = dict.fromkeys(tree.actuated, 0.3)
    np.testing.assert_allclose(tree.fk(parent, q) @ m, tree.fk(child, q), rtol=0, atol=1e-12)


def test_static_tf_files_match_calibrated_urdf(result):
    files = set(manifest.read(result).files)
    assert {"static_tf.launch", "static_tf.yaml", "static_tf.txt"} <= files
    tree = KinematicTree.load(result / "calibrated.urdf", "robot_base_link")
    nodes = ET.parse(result / "static_tf.launch").getroot().findall("node")
    assert [n.get("name") for n in nodes] == ["fg_calib_chest_camera_joint", "fg_calib_arm_camera_joint"]
    for node in nodes:
        assert (node.get("pkg"), node.get("type")) == ("tf2_ros", "static_transform_publisher")
        x, y, z, qx, qy, qz, qw, parent, child = node.get("args", "").split()
        _check_mount(tree, parent, child, _matrix([float(v) for v in (x, y, z)], [float(v) for v in (qx, qy, qz, qw)]))
    doc = yaml.safe_load((result / "static_tf.yaml").read_text())
    assert [d["child"] for d in doc["static_transforms"]] == list(CAMERAS)
    for d in doc["static_transforms"]:
        _check_mount(tree, d["parent"], d["child"], _matrix(d["xyz"], d["quaternion"]))
    lines = (result / "static_tf.txt").read_text().splitlines()
    assert [ln.split()[-1] for ln in lines] == list(CAMERAS)
    assert lines[0].startswith("rosrun tf2_ros static_transform_publisher ")
    assert lines[0].split(maxsplit=3)[3] == nodes[0].get("args")


def test_mounts_of_locked_rotations_are_the_urdf_text(tmp_path):
    """The mount is what calibrated.urdf says (its kept rpy text), not the solver's noisy rotation."""
    tree = KinematicTree.load(ROOT / "data" / "demo" / "sim" / "nominal.urdf")
    noisy = Offsets({"chest_camera_joint": se3.xyz_rpy_to_matrix([0.01, 0, 0], [2e-12, 0, 0])})
    text = tree.calibrated_urdf(noisy, free={"chest_camera_joint": ("x",)})
    calibrated = KinematicTree.from_text(text, tmp_path / "c.urdf")
    (m,) = write_static_tf(tmp_path, calibrated, ["chest_camera_joint", "joint1"], "test")
    assert m.quaternion == pytest.approx((0.0, np.sin(0.4), 0.0, np.cos(0.4)), abs=1e-16)
    assert mounts(calibrated, ["joint1"]) == []  # a movable joint is robot_state_publisher's


@pytest.mark.skipif(not Path(SYSTEM_PYTHON).exists() or shutil.which("roslaunch") is None,
                    reason="roslaunch (python3-roslaunch) is not installed")
def test_roslaunch_reads_the_launch_file(result, tmp_path):
    code = ("import json, sys, roslaunch.config\n"
            "c = roslaunch.config.load_config_default([sys.argv[1]], None, verbose=False)\n"
            "print(json.dumps([[n.name, n.package, n.type, n.args] for n in c.nodes]))\n")
    res = subprocess.run([SYSTEM_PYTHON, "-c", code, str(result / "static_tf.launch")], capture_output=True,
                         text=True, timeout=60, env={"ROS_HOME": str(tmp_path), "PATH": "/usr/bin:/bin"})
    assert res.returncode == 0, res.stderr
    nodes = json.loads(res.stdout.strip().splitlines()[-1])
    tree = KinematicTree.load(result / "calibrated.urdf", "robot_base_link")
    assert [n[:3] for n in nodes] == [["fg_calib_chest_camera_joint", "tf2_ros", "static_transform_publisher"],
                                      ["fg_calib_arm_camera_joint", "tf2_ros", "static_transform_publisher"]]
    for n in nodes:
        v = n[3].split()
        _check_mount(tree, v[7], v[8], _matrix([float(a) for a in v[:3]], [float(a) for a in v[3:7]]))


def _tf_chain(edges: dict[tuple[str, str], np.ndarray], static: dict[str, tuple[str, np.ndarray]],
              base: str, frame: str) -> np.ndarray:
    """base_T_frame composed from the child -> (parent, transform) edges of one instant."""
    parent_of = {c: (p, t) for (p, c), t in edges.items()} | static
    t = np.eye(4)
    while frame != base:
        p, e = parent_of[frame]
        t = e @ t
        frame = p
    return t


def _check_export(out: Path, tree: KinematicTree, cameras: dict[str, str]) -> None:
    records = list(read_bag(out, joint_topic="/joint_states", tf=True, detection_topics=[OBJECTS_TOPIC, *cameras]))
    states = [r for r in records if isinstance(r, JointState)]
    static = {r.child: (r.parent, r.transform) for r in records if isinstance(r, TfEdge) and r.static}
    dynamic: dict[float, dict[tuple[str, str], np.ndarray]] = {}
    for r in records:
        if isinstance(r, TfEdge) and not r.static:
            dynamic.setdefault(r.stamp, {})[(r.parent, r.child)] = r.transform
    assert states and len(dynamic) == len(states)
    for s in states:
        q = dict(zip(s.names, map(float, s.positions)))
        for frame in CAMERAS:
            want = tree.fk(frame, q)
            got = _tf_chain(dynamic[s.stamp], static, tree.base_frame, frame)
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    objects = [r for r in records if isinstance(r, DetectionArray) and r.topic == OBJECTS_TOPIC]
    dets = [r for r in records if isinstance(r, DetectionArray) and r.topic in cameras and r.labels]
    assert objects and len(objects) <= len(dets)
    stamps = [s.stamp for s in states]
    for o in objects[:20]:
        d = next(r for r in dets if r.stamp == o.stamp and r.labels == o.labels)
        s = states[int(np.argmin([abs(t - o.stamp) for t in stamps]))]
        m = tree.fk(cameras[d.topic], dict(zip(s.names, map(float, s.positions))))
        assert o.frame == tree.base_frame
        np.testing.assert_allclose(o.positions, d.positions @ m[:3, :3].T + m[:3, 3], rtol=0, atol=1e-12)


def test_export_bag_ros1(result, tmp_path):
    before = _sha(SCENE)
    out = tmp_path / "corrected.bag"
    assert cli.main(["export-bag", str(result), str(SCENE), "--out", str(out), "--config", str(DEMO_CFG),
                     "--quiet"]) == 0
    assert _sha(SCENE) == before
    cfg = config.load(DEMO_CFG)
    tree = KinematicTree.load(result / "calibrated.urdf", "robot_base_link")
    _check_export(out, tree, {c.topic: c.frame for c in cfg.cameras})
    info, src = bag_info(out), bag_info(SCENE)
    for topic in ("/joint_states", "/yolo_chest_detection", "/yolo_arm_detection"):  # copied as recorded
        assert info.topics[topic] == src.topics[topic]
    assert info.topics[OBJECTS_TOPIC].msgtype == "yolo_msgs/msg/DetectedObjectArray"
    # never over an existing bag (nor the input)
    assert cli.main(["export-bag", str(result), str(SCENE), "--out", str(out), "--config", str(DEMO_CFG)]) == 2
    assert cli.main(["export-bag", str(result), str(SCENE), "--out", str(SCENE), "--config", str(DEMO_CFG)]) == 2
    assert _sha(SCENE) == before
    if shutil.which("rosbag"):
        res = subprocess.run(["rosbag", "info", "--yaml", str(out)], capture_output=True, text=True, timeout=60,
                             env={"ROS_HOME": str(tmp_path), "PATH": "/usr/bin:/bin"})
        assert res.returncode == 0, res.stderr
        topics = {t["topic"]: t for t in yaml.safe_load(res.stdout)["topics"]}
        assert topics["/tf"]["messages"] == info.topics["/tf"].count and OBJECTS_TOPIC in topics
        assert topics["/tf_static"]["messages"] == 1


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_export_bag_ros2_keeps_foreign_transforms(tmp_path, storage):
    """A ROS 2 bag with a world -> base transform that is not the robot's: it is kept."""
    nominal = KinematicTree.load(ROOT / "data" / "demo" / "sim" / "nominal.urdf", "robot_base_link")
    offsets = Offsets({"arm_camera_joint": se3.xyz_rpy_to_matrix([0.01, 0.0, 0.002], [0.0, 0.02, 0.01])},
                      {"joint2": 0.01})
    tree = KinematicTree.from_text(nominal.calibrated_urdf(offsets), tmp_path / "calibrated.urdf", "robot_base_link")
    bag = tmp_path / "in_bag"
    names = nominal.actuated
    world = se3.xyz_rpy_to_matrix([1.0, 2.0, 0.0], [0.0, 0.0, 0.5])
    with BagWriter(bag, storage) as w:
        w.write_tf(10.0, [("world", "robot_base_link", world)], static=True)
        for k in range(5):
            t = 10.0 + 0.1 * k
            w.write_joint_state(t, names, np.full(len(names), 0.1 * k))
            w.write_tf(t, [(j.parent, j.child, j.origin @ j.motion(0.1 * k)) for j in nominal.joints.values()
                           if j.movable], static=False)
            w.write_detections("/yolo_arm_detection", t, "arm_camera_link", ["apple"], np.array([[0.0, 0.0, 0.4]]))
    before = hashlib.sha256(b"".join(p.read_bytes() for p in sorted(bag.iterdir()))).hexdigest()
    out = tmp_path / "out_bag"
    done = export_bag(tree, bag, out, joint_topic="/joint_states", cameras={"/yolo_arm_detection": "arm_camera_link"},
                      sync_tolerance=0.05)
    assert (done.joint_states, done.objects, done.kept_tf) == (5, 5, 1)
    assert hashlib.sha256(b"".join(p.read_bytes() for p in sorted(bag.iterdir()))).hexdigest() == before
    assert bag_info(out).storage == storage
    _check_export(out, tree, {"/yolo_arm_detection": "arm_camera_link"})
    static = [r for r in read_bag(out, joint_topic=None, tf=True, detection_topics=[]) if isinstance(r, TfEdge)
              and r.static and r.child == "robot_base_link"]
    assert len(static) == 1 and static[0].parent == "world"
    np.testing.assert_allclose(static[0].transform, world, atol=1e-15)
    with pytest.raises(BagError, match="must not end in .bag"):
        export_bag(tree, bag, tmp_path / "x.bag", joint_topic="/joint_states", cameras={}, sync_tolerance=0.05)


@pytest.mark.skipif(not system_imports("rosbag"), reason="python3-rosbag is not installed")
def test_real_rosbag_reads_the_corrected_bag(result, tmp_path):
    out = tmp_path / "c.bag"
    assert cli.main(["export-bag", str(result), str(SCENE), "--out", str(out), "--config", str(DEMO_CFG),
                     "--quiet"]) == 0
    code = ("import sys, rosbag\n"
            "b = rosbag.Bag(sys.argv[1])\n"
            "n = {}\n"
            "for topic, msg, t in b.read_messages():\n"
            "    n[topic] = n.get(topic, 0) + 1\n"
            "print(sorted(n.items()))\n")
    res = subprocess.run([SYSTEM_PYTHON, "-c", code, str(out)], capture_output=True, text=True, timeout=60,
                         env={"ROS_HOME": str(tmp_path), "PATH": "/usr/bin:/bin"})
    assert res.returncode == 0, res.stderr
    assert "('/object_positions'," in res.stdout and "('/tf_static', 1)" in res.stdout


def test_export_bag_finds_the_config_or_asks_for_it(result, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    # the run's config, as calibration.yaml names it (absolute here)
    assert cli.main(["export-bag", str(result), str(SCENE), "--out", str(tmp_path / "a.bag"), "--quiet"]) == 0
    moved = tmp_path / "moved"
    shutil.copytree(result, moved)
    doc = (moved / "calibration.yaml").read_text()
    (moved / "calibration.yaml").write_text(doc.replace(str(DEMO_CFG), "gone/demo.yaml"))
    assert cli.main(["export-bag", str(moved), str(SCENE), "--out", str(tmp_path / "o.bag")]) == 2
    assert "give the run's config with --config" in capsys.readouterr().err
    assert not (tmp_path / "o.bag").exists()
