"""Plain-file datasets (bags/plainfile.py) and 6-DOF pose messages: the records they give, and bad input."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from fg_calib.bags import BagError, BagWriter, JointState, PlainLayout, PoseDetectionArray, bag_info, read_bag
from fg_calib.bags.records import DetectionArray, pose_matrix, unit_quaternion_problem
from fg_calib.config import MeasurementField, MeasurementMapping

SHARED = Path(__file__).resolve().parents[2] / "shared"
MEASUREMENTS = SHARED / "data" / "external" / "industrial_calibration_kinematic" / "measurements.yaml"
Q = (0.31366235539812415, -0.18054033537540953, -0.6483467308194604, -0.6698265676608786)  # qw qx qy qz
POSE = {"x": -0.53, "y": -0.77, "z": 0.93, "qw": Q[0], "qx": Q[1], "qy": Q[2], "qz": Q[3]}
MAPPING = MeasurementMapping((MeasurementField("pose", "/metrology", "target"),),
                             {"target_joints": ("j1", "j2"), "camera_joints": ()})


def _read(path, topics=("/metrology",), pose_topics=("/metrology",), **kw):
    return list(read_bag(path, joint_topic=None, tf=False, detection_topics=list(topics),
                         pose_topics=list(pose_topics), **kw))


def _write_yaml(tmp_path, doc, name="samples.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    return path


def test_yaml_samples_give_the_records_a_bag_gives(tmp_path):
    doc = {"samples": [
        {"stamp": 2.0, "joints": {"j1": 0.1, "j2": -0.2},
         "observations": [{"topic": "/metrology", "label": "target", "pose": POSE},
                          {"topic": "/stereo", "label": "ball", "point": [0.1, 0.2, 1.0]}]},
        {"stamp": 1.0, "joints": {"j1": 0.0, "j2": 0.0}, "observations": []},
    ]}
    path = _write_yaml(tmp_path, doc)
    recs = _read(path, topics=("/metrology", "/stereo"))
    assert [type(r).__name__ for r in recs] == ["JointState", "JointState", "PoseDetectionArray", "DetectionArray"]
    assert [r.stamp for r in recs] == [1.0, 2.0, 2.0, 2.0]  # stamp order, not file order
    pose = recs[2]
    assert isinstance(pose, PoseDetectionArray) and pose.labels == ("target",) and pose.poses.shape == (1, 4, 4)
    assert np.allclose(pose.poses[0], pose_matrix(POSE_XYZ := (-0.53, -0.77, 0.93), Q)) and POSE_XYZ
    assert np.allclose(pose.poses[0][:3, :3] @ pose.poses[0][:3, :3].T, np.eye(3), atol=1e-12)
    point = recs[3]
    assert isinstance(point, DetectionArray) and np.allclose(point.positions, [[0.1, 0.2, 1.0]])
    info = bag_info(path)
    assert info.storage == "plain" and set(info.topics) == {"/metrology", "/stereo"} and info.message_count == 2


def test_csv_samples_match_the_yaml_ones(tmp_path):
    path = tmp_path / "samples.csv"
    path.write_text("id,j1,j2,topic,label,x,y,z,qw,qx,qy,qz\n"
                    f"a,0.1,-0.2,/metrology,target,-0.53,-0.77,0.93,{Q[0]},{Q[1]},{Q[2]},{Q[3]}\n"
                    "a,0.1,-0.2,/stereo,ball,0.1,0.2,1.0,,,,\n"
                    "b,0.3,0.4,,,,,,,,,\n", encoding="utf-8")
    recs = _read(path, topics=("/metrology", "/stereo"))
    joints = [r for r in recs if isinstance(r, JointState)]
    assert [r.stamp for r in joints] == [0.0, 1.0] and joints[1].names == ("j1", "j2")
    poses = [r for r in recs if isinstance(r, PoseDetectionArray)]
    assert len(poses) == 1 and np.allclose(poses[0].poses[0], pose_matrix((-0.53, -0.77, 0.93), Q))


@pytest.mark.skipif(not MEASUREMENTS.is_file(), reason="../shared/data/external is absent")
def test_industrial_calibration_measurements_load_through_a_mapping():
    layout = PlainLayout("measurements", MAPPING)
    done = []
    recs = _read(MEASUREMENTS, plain=layout, progress=lambda d, t: done.append((d, t)))
    poses = [r for r in recs if isinstance(r, PoseDetectionArray)]
    joints = [r for r in recs if isinstance(r, JointState)]
    assert len(poses) == len(joints) == 205 and done[-1] == (205, 205)
    assert joints[0].stamp == 1593701755.0 and joints[0].names == ("j1", "j2")
    assert np.allclose(joints[0].positions, [-0.5229825973510742, 0.0002200359886046499])
    assert np.allclose(poses[0].poses[0][:3, 3], [-0.5325496958762886, -0.7712137113402057, 0.935626211340206])
    assert bag_info(MEASUREMENTS, layout).message_count == 205


def _measurements(tmp_path, entry):
    return _write_yaml(tmp_path, {"1593701755": entry}, "measurements.yaml")


GOOD = {"camera_joints": [], "target_joints": [0.1, 0.2], "pose": POSE}


@pytest.mark.parametrize("change, expected", [
    ({"pose": {**POSE, "qw": 0.5}}, "has norm 1.07313, off unit by 0.0731 (tolerance 0.001)"),
    ({"pose": {**POSE, "x": float("nan")}}, "x is nan, not a finite number"),
    ({"pose": {k: v for k, v in POSE.items() if k != "qz"}}, "pose lacks qz"),
    ({"target_joints": [0.1]}, "target_joints has 1 positions, the mapping names 2 joints (j1, j2)"),
    ({"target_joints": [0.1, float("nan")]}, "joint 'j2' is nan"),
    ({"target_joints": None}, "target_joints has no list positions"),
])
def test_bad_measurement_entries_name_the_file_and_the_entry(tmp_path, change, expected):
    entry = {**GOOD, **change}
    path = _measurements(tmp_path, entry)
    with pytest.raises(BagError) as err:
        _read(path, plain=PlainLayout("measurements", MAPPING))
    text = str(err.value)
    assert text.startswith(f"{path}: entry '1593701755': ") and expected in text and "\n" not in text


def test_a_missing_key_and_an_unknown_joint(tmp_path):
    path = _measurements(tmp_path, {k: v for k, v in GOOD.items() if k != "pose"})
    with pytest.raises(BagError, match="entry '1593701755': key 'pose' .pose. is missing"):
        _read(path, plain=PlainLayout("measurements", MAPPING))
    path = _measurements(tmp_path, GOOD)
    with pytest.raises(BagError, match="entry '1593701755': joint 'j2' is not a joint of the robot"):
        _read(path, plain=PlainLayout("measurements", MAPPING), known_joints={"j1"})


def test_quaternion_tolerance():
    assert unit_quaternion_problem(1.0, 0.0, 0.0, 0.0) is None
    assert unit_quaternion_problem(1.0 + 9e-4, 0.0, 0.0, 0.0) is None  # within 1e-3
    assert "off unit by 0.002" in unit_quaternion_problem(1.002, 0.0, 0.0, 0.0)


def test_a_point_on_a_pose_camera_topic_is_refused(tmp_path):
    doc = {"samples": [{"stamp": 0.0, "observations": [{"topic": "/metrology", "label": "t", "point": [0, 0, 1]}]}]}
    with pytest.raises(BagError, match="samples.0.: the observation on topic '/metrology' is a point, but"):
        _read(_write_yaml(tmp_path, doc))


@pytest.mark.parametrize("storage", ["ros1", "mcap"])
@pytest.mark.parametrize("kind", ["vision_poses", "pose_stamped", "pose_array"])
def test_pose_messages_round_trip(tmp_path, storage, kind):
    """vision_msgs/Detection3DArray with orientation, PoseStamped and PoseArray, ROS 1 and ROS 2 layouts."""
    rng = np.random.default_rng(1)
    poses = []
    for _ in range(1 if kind == "pose_stamped" else 2):
        q = rng.normal(size=4)
        poses.append(pose_matrix(rng.normal(size=3), q / np.linalg.norm(q)))
    labels = ["3", "7"][:len(poses)] if kind == "vision_poses" else [str(i) for i in range(len(poses))]
    path = tmp_path / ("poses.bag" if storage == "ros1" else "poses")
    with BagWriter(path, storage) as w:
        w.write_joint_state(1.0, ["j1"], np.array([0.5]))
        w.write_poses("/cam/poses", 1.0, "cam", labels, np.array(poses), kind=kind)
    recs = list(read_bag(path, joint_topic="/joint_states", tf=False, detection_topics=["/cam/poses"],
                         pose_topics=["/cam/poses"]))
    got = [r for r in recs if isinstance(r, PoseDetectionArray)]
    assert len(got) == 1 and got[0].frame == "cam" and got[0].labels == tuple(labels)
    assert np.allclose(got[0].poses, np.array(poses), atol=1e-12)


def test_a_point_topic_read_as_poses_is_refused(tmp_path):
    path = tmp_path / "points.bag"
    with BagWriter(path, "ros1") as w:
        w.write_detections("/cam/points", 1.0, "cam", ["apple"], np.array([[0.0, 0.0, 1.0]]))
    with pytest.raises(BagError, match="pose topic '/cam/points' has type"):
        list(read_bag(path, joint_topic=None, tf=False, detection_topics=["/cam/points"], pose_topics=["/cam/points"]))
