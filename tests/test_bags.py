"""Tests of fg_calib.bags: writer/reader round trips, determinism, real bags, error messages."""

from __future__ import annotations

import sqlite3
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from fg_calib.bags import (
    BagError,
    BagWriter,
    DetectionArray,
    JointState,
    TfEdge,
    bag_info,
    matrix_to_quaternion,
    quaternion_to_matrix,
    read_bag,
)
from fg_calib.bags.decoder import bag_typestore
from fg_calib.bags.reader import OpenBag, header_stamp

REAL = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real"
STORAGES = ("ros1", "sqlite3", "mcap")
# (detection_msg, thesis_package, thesis_header)
VARIANTS = {
    "thesis-header": ("thesis", "yolo_msgs", True),
    "thesis-noheader-custompkg": ("thesis", "my_pkg", False),
    "vision_msgs": ("vision_msgs", "yolo_msgs", True),
}
T0 = 1_700_000_000.0
JOINTS = ("joint1", "joint2", "joint3")


def bag_path(tmp_path: Path, storage: str, name: str = "bag") -> Path:
    return tmp_path / (f"{name}.bag" if storage == "ros1" else name)


def random_transform(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    out = np.eye(4)
    out[:3, :3] = quaternion_to_matrix(*q)
    out[:3, 3] = rng.normal(size=3)
    return out


def write_scenario(path: Path, storage: str, variant: str, seed: int = 0) -> dict[str, Any]:
    """Write a small but complete bag; return what a reader must get back."""
    detection_msg, package, header = VARIANTS[variant]
    rng = np.random.default_rng(seed)
    static_edges = [("world", "base_link", random_transform(rng)),
                    ("base_link", "chest_camera_link", random_transform(rng))]
    joints, tfs, dets = [], [], []
    with BagWriter(path, storage, detection_msg, thesis_package=package,  # type: ignore[arg-type]
                   thesis_header=header) as w:
        w.write_tf(T0 + 0.05, static_edges, static=True)
        for k in range(4):
            t = T0 + 0.1 + 0.2 * k
            q = np.array([k, 2 * k, -k]) if k == 0 else rng.normal(size=3)  # ints must work too
            w.write_joint_state(t, JOINTS, q)
            joints.append((t, np.asarray(q, dtype=np.float64)))
            edges = [("base_link", "link1", random_transform(rng)),
                     ("/link1", "/link2", random_transform(rng))]
            w.write_tf(t + 0.01, edges, static=False)
            tfs.append((t + 0.01, edges))
            for topic, frame, dt in (("/cam_a", "cam_a_link", 0.02), ("/cam_b", "/cam_b_link", 0.03)):
                n = k % 3  # includes an empty array
                # ROS1 vision_msgs (noetic) carry numeric class ids, not labels
                numeric = storage == "ros1" and detection_msg == "vision_msgs"
                labels = [str(i) if numeric else f"obj{i}" for i in range(n)]
                pos = rng.normal(size=(n, 3))
                scores = rng.uniform(0.5, 1.0, size=n)
                w.write_detections(topic, t + dt, frame, labels, pos, scores)
                dets.append((t + dt, topic, frame, labels, pos, scores))
        # written out of time order on purpose: readers must still yield by time
        w.write_joint_state(T0 + 0.02, JOINTS, np.array([0.1, 0.2, 0.3]))
        joints.insert(0, (T0 + 0.02, np.array([0.1, 0.2, 0.3])))
    return {"static": static_edges, "joints": joints, "tfs": tfs, "dets": dets,
            "header": header, "vision": detection_msg == "vision_msgs"}


def read_all(path: Path, **kwargs: Any) -> list[Any]:
    kwargs.setdefault("joint_topic", "/joint_states")
    kwargs.setdefault("tf", True)
    kwargs.setdefault("detection_topics", ["/cam_a", "/cam_b"])
    return list(read_bag(path, **kwargs))


def check_scenario(records: list[Any], expected: dict[str, Any]) -> None:
    joints = [r for r in records if isinstance(r, JointState)]
    edges = [r for r in records if isinstance(r, TfEdge)]
    dets = [r for r in records if isinstance(r, DetectionArray)]
    assert len(joints) + len(edges) + len(dets) == len(records)

    # Bag time order. Header stamps equal record times here, so stamps must be sorted.
    stamps = [r.stamp for r in records]
    assert stamps == sorted(stamps)

    assert len(joints) == len(expected["joints"])
    for got, (t, q) in zip(joints, expected["joints"]):
        assert got.stamp == pytest.approx(t, abs=1e-6)
        assert got.names == JOINTS
        assert got.positions.dtype == np.float64
        np.testing.assert_allclose(got.positions, q, rtol=0, atol=1e-12)

    static = [e for e in edges if e.static]
    assert [(e.parent, e.child) for e in static] == [(p, c) for p, c, _ in expected["static"]]
    for edge, (_, _, m) in zip(static, expected["static"]):
        assert edge.stamp == pytest.approx(T0 + 0.05, abs=1e-6)
        np.testing.assert_allclose(edge.transform, m, rtol=0, atol=1e-12)
    dynamic = [e for e in edges if not e.static]
    want = [(t, p.lstrip("/"), c.lstrip("/"), m) for t, es in expected["tfs"] for p, c, m in es]
    assert len(dynamic) == len(want)
    for edge, (t, p, c, m) in zip(dynamic, want):
        assert (edge.parent, edge.child) == (p, c)
        assert edge.stamp == pytest.approx(t, abs=1e-6)
        assert edge.transform.shape == (4, 4)
        np.testing.assert_allclose(edge.transform, m, rtol=0, atol=1e-12)

    assert len(dets) == len(expected["dets"])
    for det, (t, topic, frame, labels, pos, scores) in zip(dets, expected["dets"]):
        assert det.topic == topic
        assert det.stamp == pytest.approx(t, abs=1e-6)
        assert det.frame == (frame.lstrip("/") if expected["header"] else None)
        assert det.labels == tuple(labels)
        assert det.positions.shape == (len(labels), 3)
        np.testing.assert_allclose(det.positions, pos.reshape(-1, 3), rtol=0, atol=1e-12)
        want_scores = scores if expected["vision"] else np.ones(len(labels))
        np.testing.assert_allclose(det.scores, want_scores, rtol=0, atol=1e-12)


# --- round trips ----------------------------------------------------------------------------


@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("storage", STORAGES)
def test_round_trip(tmp_path: Path, storage: str, variant: str) -> None:
    path = bag_path(tmp_path, storage)
    expected = write_scenario(path, storage, variant)
    calls: list[tuple[int, int]] = []
    records = read_all(path, progress=lambda done, total: calls.append((done, total)))
    check_scenario(records, expected)
    # 1 tf_static + 5 joint states + 4 tf + 8 detection arrays
    assert calls[-1] == (18, 18)


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_sqlite3_without_stored_definitions(tmp_path: Path, variant: str) -> None:
    """rosbag2 sqlite3 bags before Iron store no definitions: the reader supplies them."""
    path = tmp_path / "bag"
    expected = write_scenario(path, "sqlite3", variant)
    db = path / "bag.db3"
    con = sqlite3.connect(db)
    assert con.execute("SELECT count(*) FROM message_definitions").fetchone()[0] > 0
    con.execute("DELETE FROM message_definitions")
    con.commit()
    con.close()
    check_scenario(read_all(path), expected)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_single_storage_file(tmp_path: Path, storage: str) -> None:
    path = tmp_path / "bag"
    expected = write_scenario(path, storage, "thesis-header")
    inner = path / ("bag.db3" if storage == "sqlite3" else "bag.mcap")
    check_scenario(read_all(inner), expected)  # file inside a bag directory
    bare = tmp_path / "elsewhere" / inner.name  # no metadata.yaml next to it
    bare.parent.mkdir()
    bare.write_bytes(inner.read_bytes())
    check_scenario(read_all(bare), expected)
    assert bag_info(bare).storage == storage


@pytest.mark.parametrize("storage", STORAGES)
def test_bag_info(tmp_path: Path, storage: str) -> None:
    path = bag_path(tmp_path, storage)
    write_scenario(path, storage, "vision_msgs")
    info = bag_info(path)
    assert info.storage == storage
    assert info.message_count == 18
    assert info.start == pytest.approx(T0 + 0.02, abs=1e-6)
    assert info.end == pytest.approx(T0 + 0.1 + 0.6 + 0.03, abs=1e-6)
    assert {n: (t.msgtype, t.count) for n, t in info.topics.items()} == {
        "/cam_a": ("vision_msgs/msg/Detection3DArray", 4),
        "/cam_b": ("vision_msgs/msg/Detection3DArray", 4),
        "/joint_states": ("sensor_msgs/msg/JointState", 5),
        "/tf": ("tf2_msgs/msg/TFMessage", 4),
        "/tf_static": ("tf2_msgs/msg/TFMessage", 1),
    }


@pytest.mark.parametrize("storage", STORAGES)
def test_output_is_deterministic(tmp_path: Path, storage: str) -> None:
    first = bag_path(tmp_path / "1", storage)
    second = bag_path(tmp_path / "2", storage)
    write_scenario(first, storage, "vision_msgs", seed=3)
    write_scenario(second, storage, "vision_msgs", seed=3)
    if storage == "ros1":
        assert first.read_bytes() == second.read_bytes()
    else:
        names = sorted(p.name for p in first.iterdir())
        assert names == sorted(p.name for p in second.iterdir())
        assert "metadata.yaml" in names
        for name in names:
            assert (first / name).read_bytes() == (second / name).read_bytes(), name
    # nothing left behind by the staging directory
    assert sorted(p.name for p in first.parent.iterdir()) == [first.name]


def test_quaternion_conversion_is_exact() -> None:
    rng = np.random.default_rng(1)
    rotations = [quaternion_to_matrix(*rng.normal(size=4)) for _ in range(200)]
    rotations += [np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]),
                  np.diag([-1.0, -1.0, 1.0]), np.eye(3)]
    for rot in rotations:
        q = matrix_to_quaternion(rot)
        assert q[3] >= 0.0
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
        np.testing.assert_allclose(quaternion_to_matrix(*q), rot, rtol=0, atol=2e-15)
    with pytest.raises(ValueError):
        quaternion_to_matrix(0.0, 0.0, 0.0, 0.0)


def test_zero_header_stamp_falls_back_to_record_time() -> None:
    zero = SimpleNamespace(stamp=SimpleNamespace(sec=0, nanosec=0))
    set_ = SimpleNamespace(stamp=SimpleNamespace(sec=12, nanosec=500_000_000))
    assert header_stamp(zero, 7_250_000_000) == 7.25
    assert header_stamp(None, 7_250_000_000) == 7.25
    assert header_stamp(set_, 7_250_000_000) == 12.5


def test_bags_of_the_same_definitions_share_one_typestore() -> None:
    """The definitions are parsed once per distinct set (not per bag, ~35 ms each); a definition that
    does not match its digest is still refused, as rosbags' AnyReader refuses it."""
    scenes = Path(__file__).resolve().parents[1] / "data" / "demo" / "sim" / "scenes"
    bags = [OpenBag(scenes / f"scene_00{i}.bag") for i in range(2)]
    for b in bags:
        b.open()
    try:
        assert bags[0].typestore is bags[1].typestore
        assert {c.msgtype for c in bags[0].connections} <= bags[0].typestore.fielddefs.keys()
        wrong = [c._replace(digest="0" * 32) for c in bags[0].connections]  # a NamedTuple's own _replace
        with pytest.raises(Exception, match="hash mismatch"):
            bag_typestore(False, wrong, None)
    finally:
        for b in bags:
            b.close()


# --- real bags ------------------------------------------------------------------------------


def real(name: str) -> Path:
    if not REAL.is_dir():
        pytest.skip(f"real bags folder {REAL} is absent (it lives outside the repository)")
    return REAL / name


def test_real_ros1_bag() -> None:
    records = list(read_bag(real("panda_moveit_ros1.bag"), joint_topic="/joint_states", tf=True,
                            detection_topics=[]))
    joints = [r for r in records if isinstance(r, JointState)]
    edges = [r for r in records if isinstance(r, TfEdge)]
    info = bag_info(real("panda_moveit_ros1.bag"))
    assert info.storage == "ros1"
    assert info.topics["/tf"].count == 110
    assert info.topics["/tf_static"].count == 2
    assert info.topics["/joint_states"].count == 110
    assert len(joints) == 110
    assert sum(e.static for e in edges) == 13
    assert ("world", "panda_link0") in {(e.parent, e.child) for e in edges if e.static}
    first = dict(zip(joints[0].names, joints[0].positions))
    want = [2.74769, 0.26201, -2.74241, -1.62759, 0.10245, 1.38626, 0.79736]
    got = [first[f"panda_joint{i}"] for i in range(1, 8)]
    np.testing.assert_allclose(got, want, atol=1e-5)
    for e in edges:
        np.testing.assert_allclose(e.transform[:3, :3] @ e.transform[:3, :3].T, np.eye(3),
                                   atol=1e-12)


def test_real_ros2_bag_matches_ros1() -> None:
    ros1 = [r for r in read_bag(real("panda_moveit_ros1.bag"), joint_topic=None, tf=True,
                                detection_topics=[]) if isinstance(r, TfEdge)]
    ros2 = list(read_bag(real("panda_moveit_ros2"), joint_topic=None, tf=True,
                         detection_topics=[]))
    assert all(isinstance(r, TfEdge) for r in ros2)
    assert bag_info(real("panda_moveit_ros2")).storage == "sqlite3"

    def keyed(edges: list[Any]) -> dict[tuple[str, str, bool, int], np.ndarray]:
        return {(e.parent, e.child, e.static, round(e.stamp * 1e6)): e.transform for e in edges}

    a, b = keyed(ros1), keyed(ros2)
    assert len(ros2) == len(ros1) == 1003
    assert {k[:2] for k in a if k[2]} == {k[:2] for k in b if k[2]}
    assert a.keys() == b.keys()  # same edges at the same stamps
    for k in a:
        np.testing.assert_allclose(a[k], b[k], rtol=0, atol=1e-12)


def test_real_ros2_bag_has_no_joint_states() -> None:
    with pytest.raises(BagError) as err:
        list(read_bag(real("panda_moveit_ros2"), joint_topic="/joint_states", tf=True,
                      detection_topics=[]))
    msg = str(err.value)
    assert "'/joint_states'" in msg and "panda_moveit_ros2" in msg
    assert "/tf_static" in msg and "/tf " in msg and "fix the topic in the config" in msg


# --- errors ---------------------------------------------------------------------------------


def expect_bag_error(path: Path, *fragments: str, **kwargs: Any) -> str:
    with pytest.raises(BagError) as err:
        read_all(path, **kwargs)
    msg = str(err.value)
    for fragment in (path.name, *fragments):
        assert fragment in msg, msg
    return msg


def test_missing_path(tmp_path: Path) -> None:
    expect_bag_error(tmp_path / "nope.bag", "no such file")
    with pytest.raises(BagError, match="nope"):
        bag_info(tmp_path / "nope")


def test_garbage_files(tmp_path: Path) -> None:
    for name in ("x.bag", "x.mcap", "x.db3"):
        (tmp_path / name).write_bytes(b"definitely not a bag\n" * 20)
        expect_bag_error(tmp_path / name, "corrupt")
    (tmp_path / "x.txt").write_text("hello")
    expect_bag_error(tmp_path / "x.txt", "unknown bag format")
    (tmp_path / "emptydir").mkdir()
    expect_bag_error(tmp_path / "emptydir", "metadata.yaml")


def test_truncated_ros1_bag(tmp_path: Path) -> None:
    good = tmp_path / "good.bag"
    write_scenario(good, "ros1", "thesis-header")
    cut = tmp_path / "cut.bag"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    expect_bag_error(cut, "corrupt")


@pytest.mark.parametrize("storage", STORAGES)
def test_empty_bag(tmp_path: Path, storage: str) -> None:
    path = bag_path(tmp_path, storage, "empty")
    with BagWriter(path, storage):  # type: ignore[arg-type]
        pass
    expect_bag_error(path, "no messages")
    assert bag_info(path).message_count == 0


@pytest.mark.parametrize("storage", STORAGES)
def test_absent_topic(tmp_path: Path, storage: str) -> None:
    path = bag_path(tmp_path, storage)
    write_scenario(path, storage, "thesis-header")
    msg = expect_bag_error(path, "'/cam_c'", "fix the topic in the config", "/cam_a",
                           "/joint_states", detection_topics=["/cam_a", "/cam_c"])
    assert "DetectedObjectArray" in msg  # the listing gives the types too
    expect_bag_error(path, "'/joints'", joint_topic="/joints")


def test_no_tf_topics(tmp_path: Path) -> None:
    path = tmp_path / "bag"
    with BagWriter(path, "mcap") as w:
        w.write_joint_state(1.0, JOINTS, np.zeros(3))
    expect_bag_error(path, "/tf_static", "/joint_states", detection_topics=[])
    assert len(read_all(path, tf=False, detection_topics=[])) == 1


@pytest.mark.parametrize("storage", STORAGES)
def test_nan_detection(tmp_path: Path, storage: str) -> None:
    path = bag_path(tmp_path, storage)
    with BagWriter(path, storage) as w:  # type: ignore[arg-type]
        w.write_detections("/cam", 5.0, "cam", ["apple"], np.array([[0.1, 0.2, 0.3]]))
        w.write_detections("/cam", 6.0, "cam", ["apple", "pear"],
                           np.array([[0.1, 0.2, 0.3], [np.nan, 0.0, 1.0]]))
    got: list[Any] = []
    with pytest.raises(BagError) as err:
        for rec in read_bag(path, joint_topic=None, tf=False, detection_topics=["/cam"]):
            got.append(rec)
    msg = str(err.value)
    assert len(got) == 1
    for fragment in (path.name, "'/cam'", "'pear'", "6.000000", "fix the detector output"):
        assert fragment in msg, msg


def test_unrecognised_detection_type(tmp_path: Path) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    path = tmp_path / "chatter"
    with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        msg = store.types["std_msgs/msg/String"](data="hello")
        writer.write(conn, 1_000_000_000, store.serialize_cdr(msg, "std_msgs/msg/String"))
    expect_bag_error(path, "'/chatter'", "std_msgs/msg/String", "fields: data", "does not have the layout",
                     joint_topic=None, tf=False, detection_topics=["/chatter"])
    expect_bag_error(path, "'/chatter'", "sensor_msgs/JointState",
                     joint_topic="/chatter", tf=False, detection_topics=[])


def test_writer_never_overwrites(tmp_path: Path) -> None:
    path = tmp_path / "bag.bag"
    path.write_bytes(b"precious")
    with pytest.raises(BagError, match="exists already"), BagWriter(path, "ros1"):
        pass
    assert path.read_bytes() == b"precious"


def test_writer_leaves_nothing_on_error(tmp_path: Path) -> None:
    path = tmp_path / "bag"
    with pytest.raises(RuntimeError), BagWriter(path, "sqlite3") as w:
        w.write_joint_state(1.0, JOINTS, np.zeros(3))
        raise RuntimeError("simulated crash")
    assert list(tmp_path.iterdir()) == []
