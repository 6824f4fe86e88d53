"""``fgcalib node`` end to end on real ROS 1 (Debian's packages under /usr/bin/python3): roscore on a free port,
``rosbag play`` of the demo bags into the node, a calibration on request; the published corrected object
positions and camera mounts must agree with ``fgcalib run`` on the same bags to 1e-6.

The node runs under the system Python (rospy lives there) with this repository and the test's own
site-packages (gtsam, yourdfpy, rosbags: cp311 wheels) on PYTHONPATH; it skips, saying what is missing,
where ROS 1 or a Python 3.11 system interpreter is not installed.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import site
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from fg_calib.bags import quaternion_to_matrix
from fg_calib.node import Message, Recording, next_index
from fg_calib.robot import KinematicTree

ROOT = Path(__file__).resolve().parents[1]
SYSTEM_PYTHON = Path("/usr/bin/python3")
BAGS = sorted((ROOT / "data" / "demo" / "sim" / "scenes").glob("*.bag"))
TOPICS = ["/joint_states", "/yolo_chest_detection", "/yolo_arm_detection"]
MOUNTS = ["chest_camera_joint", "arm_camera_joint"]

# run under /usr/bin/python3: wait for the node's latched outputs and print them as JSON
LISTENER = r"""
import json, sys, threading
import rospy, genpy.dynamic
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage
got, done = {}, threading.Event()
def check():
    if {"objects", "tf", "result"} <= got.keys():
        done.set()
def on_objects(m):
    h = m._connection_header
    cls = genpy.dynamic.generate_dynamic(h["type"], h["message_definition"])[h["type"]]
    msg = cls().deserialize(m._buff)
    got["objects"] = {"frame": msg.header.frame_id if hasattr(msg, "header") else None,
                      "objects": [[o.label, list(o.pos)] for o in msg.objects]}
    check()
def on_tf(m):
    if m._connection_header.get("callerid") != "/fg_calib":
        return
    got["tf"] = [[t.header.frame_id, t.child_frame_id,
                  [t.transform.translation.x, t.transform.translation.y, t.transform.translation.z],
                  [t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z, t.transform.rotation.w]]
                 for t in m.transforms]
    check()
def on_result(m):
    got["result"] = m.data
    check()
rospy.init_node("listener", anonymous=True, disable_signals=True)
rospy.Subscriber("/object_positions", rospy.AnyMsg, on_objects)
rospy.Subscriber("/tf_static", TFMessage, on_tf)
rospy.Subscriber("/fg_calib/result", String, on_result)
sys.exit(0 if done.wait(float(sys.argv[1])) and print(json.dumps(got)) is None else 3)
"""


def _missing() -> str | None:
    for tool in ("roscore", "rosbag", "rostopic"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed (Debian: apt install ros-core python3-rosbag python3-rostopic)"
    if not SYSTEM_PYTHON.exists():
        return f"{SYSTEM_PYTHON} does not exist"
    probe = subprocess.run([str(SYSTEM_PYTHON), "-c", "import sys, rospy, rosbag, genpy.dynamic, tf2_msgs.msg; "
                            "print('%d.%d' % sys.version_info[:2])"], capture_output=True, text=True)
    if probe.returncode != 0:
        return f"{SYSTEM_PYTHON} cannot import rospy/rosbag/genpy/tf2_msgs: {probe.stderr.strip().splitlines()[-1:]}"
    mine = f"{sys.version_info[0]}.{sys.version_info[1]}"
    if probe.stdout.strip() != mine:
        return f"{SYSTEM_PYTHON} is Python {probe.stdout.strip()}, these tests' {mine}: its wheels would not import"
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _env(tmp: Path, port: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_IP="127.0.0.1", ROS_HOME=str(tmp / "ros_home"),
               ROS_LOG_DIR=str(tmp / "ros_log"),
               PYTHONPATH=os.pathsep.join([str(ROOT), *site.getsitepackages()]))
    env.pop("ROS_HOSTNAME", None)
    return env


def _stop(proc: subprocess.Popen[bytes], sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
    if proc.poll() is None:
        os.killpg(proc.pid, sig)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return int(proc.returncode)


def _wait_master(env: dict[str, str], deadline: float) -> None:
    probe = "import rosgraph, sys; sys.exit(0 if rosgraph.is_master_online() else 1)"
    while subprocess.run([str(SYSTEM_PYTHON), "-c", probe], env=env).returncode != 0:
        assert time.monotonic() < deadline, "roscore did not come up"
        time.sleep(0.2)


def _bag_count(bag: Path, topics: list[str]) -> int:
    info = yaml.safe_load(subprocess.run(["rosbag", "info", "--yaml", str(bag)], capture_output=True, text=True,
                                         check=True).stdout)
    return sum(t["messages"] for t in info.get("topics", []) if t["topic"] in topics)


def test_live_node_matches_the_offline_run(tmp_path):
    missing = _missing()
    if missing:
        pytest.skip(f"real ROS 1 not available: {missing}")
    start = time.monotonic()
    port = _free_port()
    env = _env(tmp_path, port)
    procs: list[subprocess.Popen[bytes]] = []

    def spawn(*cmd: str, **kw) -> subprocess.Popen[bytes]:
        proc = subprocess.Popen(list(cmd), env=env, cwd=ROOT, start_new_session=True, **kw)
        procs.append(proc)
        return proc

    offline = tmp_path / "offline"
    try:
        # the offline answer, computed while ROS comes up
        batch = spawn(sys.executable, "-m", "fg_calib.cli", "run", "configs/demo.yaml", "--out", str(offline),
                      "--no-report", "--quiet")
        spawn("roscore", "-p", str(port), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        _wait_master(env, start + 30)
        live = tmp_path / "live"
        node_log = open(tmp_path / "node.log", "wb")  # noqa: SIM115 (closed with the process)
        node = spawn(str(SYSTEM_PYTHON), "-m", "fg_calib.cli", "node", "configs/demo.yaml", "--out", str(live),
                     "--no-report", stdout=node_log, stderr=subprocess.STDOUT)
        # --wait-for-subscribers: nothing is published before the node listens; a deep queue: nothing dropped
        play = subprocess.run(["rosbag", "play", "-q", "--wait-for-subscribers", "--queue=100000", "-r", "25",
                               "--skip-empty=0.5", *map(str, BAGS), "--topics", *TOPICS],
                              env=env, cwd=ROOT, capture_output=True, timeout=60)
        assert play.returncode == 0, play.stderr
        time.sleep(1.0)  # the last messages reach the node's queue
        subprocess.run(["rostopic", "pub", "-1", "/fg_calib/calibrate", "std_msgs/Empty"], env=env, check=True,
                       capture_output=True, timeout=30)
        listen = subprocess.run([str(SYSTEM_PYTHON), "-c", LISTENER, "60"], env=env, capture_output=True, text=True,
                                timeout=90)
        assert listen.returncode == 0, (listen.stderr, (tmp_path / "node.log").read_text())
        got = json.loads(listen.stdout.strip().splitlines()[-1])
        assert batch.wait(60) == 0

        # the node calibrated on everything rosbag play sent
        recorded = live / "001.bag"
        assert _bag_count(recorded, TOPICS) == sum(_bag_count(b, TOPICS) for b in BAGS)

        # corrected object positions: objects.csv of the offline run, same order
        rows = [line.split(",") for line in (offline / "objects.csv").read_text().splitlines()[1:]]
        assert got["objects"]["frame"] == "robot_base_link"
        assert [o[0] for o in got["objects"]["objects"]] == [r[2] for r in rows]
        published = np.array([o[1] for o in got["objects"]["objects"]])
        expected = np.array([[float(v) for v in r[3:6]] for r in rows])
        worst = {"objects": float(np.abs(published - expected).max())}
        assert worst["objects"] < 1e-6

        # corrected camera mounts: the offline calibrated.urdf's fixed joints
        tree = KinematicTree.load(offline / "calibrated.urdf", "robot_base_link")
        by_child = {child: (parent, xyz, q) for parent, child, xyz, q in got["tf"]}
        for name in MOUNTS:
            joint = tree.joints[name]
            parent, xyz, q = by_child[joint.child]
            assert parent == joint.parent
            m = np.eye(4)
            m[:3, :3], m[:3, 3] = quaternion_to_matrix(*q), xyz
            worst[name] = float(np.abs(m - joint.origin).max())
            assert worst[name] < 1e-6, name
        print(f"live vs offline, largest difference: {worst}")

        # ~result is the result folder's calibration.yaml, whose estimates are the offline ones
        assert got["result"] == (live / "001" / "calibration.yaml").read_text()
        mine, theirs = yaml.safe_load(got["result"]), yaml.safe_load((offline / "calibration.yaml").read_text())
        assert mine["parameters"].keys() == theirs["parameters"].keys()
        for name, p in mine["parameters"].items():
            a, b = p["estimate"], theirs["parameters"][name]["estimate"]
            a, b = (a, b) if isinstance(a, float) else (list(a.values()), list(b.values()))
            assert np.abs(np.subtract(a, b)).max() < 1e-9, name
            assert p["sigma"] == theirs["parameters"][name]["sigma"] or np.allclose(
                list(np.atleast_1d(list(p["sigma"].values()) if isinstance(p["sigma"], dict) else p["sigma"])),
                list(np.atleast_1d(list(theirs["parameters"][name]["sigma"].values())
                                   if isinstance(p["sigma"], dict) else theirs["parameters"][name]["sigma"])),
                rtol=1e-9, atol=1e-12), name
        assert (live / "latest").resolve() == (live / "001").resolve()

        # recalibrate one link on new data (the first four scenes again): what `fgcalib recalibrate` gives
        again = BAGS[:4]
        cfg = yaml.safe_load((ROOT / "configs" / "demo.yaml").read_text())
        cfg["robot"]["urdf"] = str(ROOT / "data" / "demo" / "sim" / "nominal.urdf")
        cfg["bags"] = [{"path": str(b), "group": "demo", "scene_gap": 1.0} for b in again]
        (tmp_path / "again.yaml").write_text(yaml.safe_dump(cfg))
        held = spawn(sys.executable, "-m", "fg_calib.cli", "recalibrate", str(tmp_path / "again.yaml"), "--from",
                     str(offline), "--free", "chest_camera_joint", "--out", str(tmp_path / "held"), "--no-report",
                     "--quiet")
        play = subprocess.run(["rosbag", "play", "-q", "--queue=100000", "-r", "25", "--skip-empty=0.5",
                               *map(str, again), "--topics", *TOPICS], env=env, cwd=ROOT, capture_output=True,
                              timeout=60)
        assert play.returncode == 0, play.stderr
        time.sleep(1.0)
        subprocess.run(["rostopic", "pub", "-1", "/fg_calib/recalibrate", "std_msgs/String", "chest_camera_joint"],
                       env=env, check=True, capture_output=True, timeout=30)
        for _ in range(300):
            if (live / "002" / "calibration.yaml").is_file():
                break
            time.sleep(0.1)
        assert held.wait(60) == 0
        mine = yaml.safe_load((live / "002" / "calibration.yaml").read_text())
        theirs = yaml.safe_load((tmp_path / "held" / "calibration.yaml").read_text())
        for name, p in mine["parameters"].items():
            a, b = p["estimate"], theirs["parameters"][name]["estimate"]
            a, b = (a, b) if isinstance(a, float) else (list(a.values()), list(b.values()))
            assert np.abs(np.subtract(a, b)).max() < 1e-9, name
        assert mine["mode"] == theirs["mode"]
        assert _bag_count(live / "002.bag", TOPICS) == sum(_bag_count(b, TOPICS) for b in again)

        # Ctrl-C: exit 130, the result stays
        assert _stop(node) == 130, (tmp_path / "node.log").read_text()
        assert (live / "002" / "calibration.yaml").is_file()
    finally:
        for proc in reversed(procs):
            _stop(proc)
    assert time.monotonic() - start < 90


def _listen(env: dict[str, str]) -> dict:
    listen = subprocess.run([str(SYSTEM_PYTHON), "-c", LISTENER, "60"], env=env, capture_output=True, text=True,
                            timeout=90)
    assert listen.returncode == 0, listen.stderr
    return json.loads(listen.stdout.strip().splitlines()[-1])


def test_live_node_on_tf_from_robot_state_publisher(tmp_path):
    """kinematics.source: tf, the URDF from robot_description: robot_state_publisher turns the played
    /joint_states into /tf (and the fixed joints into /tf_static, which the node must tell from its own); the
    joint angles the node recovers from /tf are the joint states', so the result is `fgcalib run`'s on
    /joint_states (three scenes)."""
    missing = _missing()
    rsp = Path("/usr/lib/robot_state_publisher/robot_state_publisher")
    if missing or not rsp.exists():
        pytest.skip(f"real ROS 1 not available: {missing or f'{rsp} is not installed (ros-robot-state-publisher)'}")
    start = time.monotonic()
    port = _free_port()
    env = _env(tmp_path, port)
    bags = BAGS[:3]
    cfg = yaml.safe_load((ROOT / "configs" / "demo.yaml").read_text())
    cfg["robot"]["urdf"] = str(ROOT / "data" / "demo" / "sim" / "nominal.urdf")
    cfg["bags"] = [{"path": str(b), "group": "demo", "scene_gap": 1.0} for b in bags]
    (tmp_path / "offline.yaml").write_text(yaml.safe_dump(cfg))
    cfg["kinematics"]["source"] = "tf"
    cfg["robot"]["urdf"] = "/nonexistent.urdf"  # --robot-description replaces it
    (tmp_path / "live.yaml").write_text(yaml.safe_dump(cfg))
    procs: list[subprocess.Popen[bytes]] = []

    def spawn(*cmd: str, **kw) -> subprocess.Popen[bytes]:
        proc = subprocess.Popen(list(cmd), env=env, cwd=ROOT, start_new_session=True, **kw)
        procs.append(proc)
        return proc

    offline, live = tmp_path / "offline", tmp_path / "live"
    try:
        batch = spawn(sys.executable, "-m", "fg_calib.cli", "run", str(tmp_path / "offline.yaml"), "--out",
                      str(offline), "--no-report", "--quiet")
        spawn("roscore", "-p", str(port), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        _wait_master(env, start + 30)
        subprocess.run(["rosparam", "set", "-t", str(ROOT / "data" / "demo" / "sim" / "nominal.urdf"),
                        "robot_description"], env=env, check=True, capture_output=True, timeout=30)
        spawn(str(rsp), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        node_log = open(tmp_path / "node.log", "wb")  # noqa: SIM115 (closed with the process)
        spawn(str(SYSTEM_PYTHON), "-m", "fg_calib.cli", "node", str(tmp_path / "live.yaml"), "--out", str(live),
              "--robot-description", "--no-report", stdout=node_log, stderr=subprocess.STDOUT)
        # the node subscribes to /tf, which robot_state_publisher (not the bag) publishes: wait for the node
        # on the detection topics only, and play /joint_states to robot_state_publisher
        # robot_state_publisher keeps one joint state in its queue: slower, so that it drops none
        play = subprocess.run(["rosbag", "play", "-q", "--wait-for-subscribers", "--queue=100000", "-r", "4",
                               "--skip-empty=0.5", *map(str, bags), "--topics", *TOPICS],
                              env=env, cwd=ROOT, capture_output=True, timeout=60)
        assert play.returncode == 0, play.stderr
        time.sleep(1.0)
        subprocess.run(["rostopic", "pub", "-1", "/fg_calib/calibrate", "std_msgs/Empty"], env=env, check=True,
                       capture_output=True, timeout=30)
        got = _listen(env)
        assert batch.wait(60) == 0, (tmp_path / "node.log").read_text()
        info = yaml.safe_load(subprocess.run(["rosbag", "info", "--yaml", str(live / "001.bag")], capture_output=True,
                                             text=True, check=True).stdout)
        assert {t["topic"] for t in info["topics"]} == {"/tf", "/tf_static", *TOPICS[1:]}
        rows = [line.split(",") for line in (offline / "objects.csv").read_text().splitlines()[1:]]
        published = np.array([o[1] for o in got["objects"]["objects"]])
        expected = np.array([[float(v) for v in r[3:6]] for r in rows])
        assert published.shape == expected.shape
        worst = {"objects": float(np.abs(published - expected).max())}
        tree = KinematicTree.load(offline / "calibrated.urdf", "robot_base_link")
        by_child = {child: (parent, xyz, q) for parent, child, xyz, q in got["tf"]}
        for name in MOUNTS:
            joint = tree.joints[name]
            m = np.eye(4)
            m[:3, :3], m[:3, 3] = quaternion_to_matrix(*by_child[joint.child][2]), by_child[joint.child][1]
            worst[name] = float(np.abs(m - joint.origin).max())
        print(f"live (tf from robot_state_publisher) vs offline (joint states), largest difference: {worst}")
        # robot_state_publisher may drop a joint state (its subscriber queue holds one): not 1e-6 then, but close
        assert max(worst.values()) < 1e-4, worst
        # on exactly what the node received, the node's result is `fgcalib run`'s
        cfg["robot"]["urdf"] = str(live / "robot_description.urdf")
        cfg["bags"] = [{"path": str(live / "001.bag"), "group": "demo", "scene_gap": 1.0}]
        (tmp_path / "received.yaml").write_text(yaml.safe_dump(cfg))
        subprocess.run([sys.executable, "-m", "fg_calib.cli", "run", str(tmp_path / "received.yaml"), "--out",
                        str(tmp_path / "received"), "--no-report", "--quiet"], cwd=ROOT, check=True, timeout=60)
        rows = [line.split(",") for line in (tmp_path / "received" / "objects.csv").read_text().splitlines()[1:]]
        assert np.abs(published - np.array([[float(v) for v in r[3:6]] for r in rows])).max() < 1e-9
        mine = yaml.safe_load((live / "001" / "calibration.yaml").read_text())["parameters"]
        theirs = yaml.safe_load((tmp_path / "received" / "calibration.yaml").read_text())["parameters"]
        assert {k: p["estimate"] for k, p in mine.items()} == {k: p["estimate"] for k, p in theirs.items()}
    finally:
        for proc in reversed(procs):
            _stop(proc)


def test_node_without_rospy_says_how_to_install(tmp_path):
    """Under an interpreter without rospy (this venv), one error: line and exit 2."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    probe = subprocess.run([sys.executable, "-c", "import rospy"], env=env, capture_output=True)
    if probe.returncode == 0:
        pytest.skip("rospy is importable here")
    res = subprocess.run([sys.executable, "-m", "fg_calib.cli", "node", "configs/demo.yaml", "--out",
                          str(tmp_path / "x")], env=env, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "--system-site-packages" in lines[0]


def test_recording_counts_scenes_as_load_dataset_splits_them(tmp_path):
    """No ROS needed: scenes begin after more than scene_gap s without detections; joint states do not count;
    the mark starts the count (and the data of a recalibration) again."""
    rec = Recording(scene_gap=1.0)

    def add(topic: str, stamp: float | None) -> None:
        rec.add(Message(topic, "t/T", "0" * 32, "", b"", 0, stamp))

    for t in (0.0, 0.5, 1.4):
        add("/cam", t)
        add("/joint_states", None)
    assert rec.scenes_since_mark() == 1
    add("/cam", 2.6)  # 1.2 s gap: a second scene
    add("/cam", 2.5)  # late message of the same scene
    assert rec.scenes_since_mark() == 2
    rec.set_mark(len(rec))
    assert rec.scenes_since_mark() == 0 and rec.snapshot(since_mark=True) == []
    add("/cam", 9.0)
    assert rec.scenes_since_mark() == 1 and len(rec.snapshot(since_mark=True)) == 1 and len(rec) == 9
    (tmp_path / "001").mkdir()
    (tmp_path / "001.bag").touch()
    (tmp_path / "latest").symlink_to("001")
    assert next_index(tmp_path) == 2 and next_index(tmp_path / "none") == 1
