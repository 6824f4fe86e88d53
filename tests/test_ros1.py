"""ROS 1 bags against the real ROS 1 tools (genpy/genmsg, rosbag), where the machine has them.

Each real-tool test skips with the reason when the tool is missing (Debian: python3-genpy, python3-rosbag,
ros-core); the tools run under the system Python as subprocesses, never in our venv.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from fg_calib.bags import BagError, BagWriter, bag_info, read_bag
from fg_calib.bags.ros1defs import Ros1Definitions
from fg_calib.bags.writer import CALLERID

SYSTEM_PYTHON = "/usr/bin/python3"
ROOT = Path(__file__).resolve().parents[1]
# noetic's md5s (`rosmsg md5` on a noetic system); Detection3DArray is the one a noetic subscriber wants
NOETIC_MD5 = {
    "tf2_msgs/TFMessage": "94810edda583a504dfda3829e70d7eec",
    "sensor_msgs/JointState": "3066dcd76a6cfaef579bd0f34173e9fd",
    "vision_msgs/Detection3DArray": "05c51d9aea1fb4cfdc8effb94f197b6f",
}
THESIS = {  # the thesis's detections as fg_calib writes them (package yolo_msgs, with a header)
    "yolo_msgs/DetectedObjectArray": "std_msgs/Header header\nDetectedObject[] objects",
    "yolo_msgs/DetectedObject": "string label\nfloat64[3] pos\nfloat64[3] rot",
}
WRITTEN = [*NOETIC_MD5, "yolo_msgs/DetectedObjectArray"]


def _system_module(module: str) -> None:
    if not Path(SYSTEM_PYTHON).exists():
        pytest.skip(f"{SYSTEM_PYTHON} missing: the ROS 1 tools run under the system Python")
    probe = subprocess.run([SYSTEM_PYTHON, "-c", f"import {module}"], capture_output=True)
    if probe.returncode:
        pytest.skip(f"{module} is not installed for {SYSTEM_PYTHON} (Debian: apt install python3-{module})")


def _tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pytest.skip(f"`{name}` is not installed (Debian: apt install python3-rosbag ros-core)")
    return path


def _msg_tree(root: Path, defs: Ros1Definitions) -> dict[str, list[str]]:
    """Our .msg texts as package folders (what genmsg loads): {package: [its msg folder]}."""
    types = set()
    for t in WRITTEN:
        types.add(t)
        types.update(_all_depends(defs, t))
    for t in types:
        pkg, name = t.split("/")
        (root / pkg / "msg").mkdir(parents=True, exist_ok=True)
        (root / pkg / "msg" / f"{name}.msg").write_text(defs.text(t), encoding="utf-8")
    return {p.name: [str(p / "msg")] for p in root.iterdir()}


def _all_depends(defs: Ros1Definitions, t: str) -> list[str]:
    full = defs.full_text(t)
    return [line[5:] for line in full.splitlines() if line.startswith("MSG: ")]


GENMSG = """
import json, sys, genmsg, genmsg.msg_loader as ml
from genmsg import gentools
search = json.loads(sys.argv[1]); out = {}
for t in sys.argv[2:]:
    ctx = genmsg.MsgContext.create_default()
    spec = ml.load_msg_by_type(ctx, t, search)
    ml.load_depends(ctx, spec, search)
    out[t] = [gentools.compute_md5(ctx, spec), gentools.compute_full_text(ctx, spec)]
print(json.dumps(out))
"""


def test_md5_and_full_text_of_every_type_we_write_equal_genmsgs(tmp_path: Path) -> None:
    _system_module("genmsg")
    defs = Ros1Definitions(THESIS)
    search = _msg_tree(tmp_path / "msg", defs)
    done = subprocess.run([SYSTEM_PYTHON, "-c", GENMSG, json.dumps(search), *WRITTEN], capture_output=True,
                          text=True, check=True)
    theirs = json.loads(done.stdout)
    for t in WRITTEN:
        assert defs.md5(t) == theirs[t][0], t
        assert defs.full_text(t) == theirs[t][1], t
    for t, md5 in NOETIC_MD5.items():
        assert defs.md5(t) == md5, t


def test_definitions_equal_the_installed_ros1_packages() -> None:
    """The system's generated std_msgs/geometry_msgs/tf2_msgs modules: the same full text, comments included."""
    _system_module("tf2_msgs.msg")
    code = ("import json, tf2_msgs.msg as t, std_msgs.msg as s; "
            "print(json.dumps([t.TFMessage._md5sum, t.TFMessage._full_text, s.Header._md5sum]))")
    md5, full, header = json.loads(subprocess.run([SYSTEM_PYTHON, "-c", code], capture_output=True, text=True,
                                                  check=True).stdout)
    defs = Ros1Definitions()
    assert (defs.md5("tf2_msgs/TFMessage"), defs.full_text("tf2_msgs/TFMessage")) == (md5, full)
    assert defs.md5("std_msgs/Header") == header


def _write_all(path: Path, detection_msg: str, class_ids: dict[str, int] | None = None) -> None:
    with BagWriter(path, "ros1", detection_msg, class_ids=class_ids) as w:  # type: ignore[arg-type]
        w.write_tf(1.0, [("base", "cam", np.eye(4))], static=True)
        for k in range(3):
            t = 1.0 + 0.1 * k
            w.write_joint_state(t, ["j1"], np.array([0.1 * k]))
            w.write_tf(t, [("base", "link", np.eye(4))], static=False)
            w.write_detections("/det", t, "cam", ["apple", "orange"], np.array([[1, 2, 3], [4, 5, 6.0]]))


@pytest.mark.parametrize("detection_msg", ["thesis", "vision_msgs"])
def test_connections_carry_noetic_md5_full_text_and_callerid(tmp_path: Path, detection_msg: str) -> None:
    from rosbags.rosbag1 import Reader

    path = tmp_path / "x.bag"
    _write_all(path, detection_msg, {"apple": 0, "orange": 1})
    defs = Ros1Definitions(THESIS)
    with Reader(path) as reader:
        for conn in reader.connections:
            name = conn.msgtype.replace("/msg/", "/")
            assert (conn.digest, conn.msgdef.data) == (defs.md5(name), defs.full_text(name)), name
            assert conn.ext.callerid == CALLERID
            assert conn.ext.latching == (1 if conn.topic == "/tf_static" else None)
    if detection_msg == "vision_msgs":  # noetic: the class id comes back as text without a map
        dets = [r for r in read_bag(path, joint_topic=None, tf=False, detection_topics=["/det"])]
        assert dets[0].labels == ("0", "1")


# Python modules for the types the system lacks (sensor_msgs, vision_msgs, yolo_msgs), as catkin would
# generate them, so that `rosbag check` can compare our stored definitions with "installed" ones.
GENPY = """
import json, os, sys, genpy.generator
search = json.loads(sys.argv[1]); out = sys.argv[2]
for pkg in sys.argv[3:]:
    d = os.path.join(out, pkg, "msg")
    files = [os.path.join(search[pkg][0], f) for f in sorted(os.listdir(search[pkg][0]))]
    rc = genpy.generator.MsgGenerator().generate_messages(pkg, files, d, search)
    assert rc == 0, pkg
    open(os.path.join(out, pkg, "__init__.py"), "w").close()
    names = sorted(f[:-4] for f in os.listdir(search[pkg][0]))
    open(os.path.join(d, "__init__.py"), "w").write("".join(f"from ._{n} import *\\n" for n in names))
"""


@pytest.mark.parametrize("detection_msg", ["thesis", "vision_msgs"])
def test_rosbag_info_and_check_accept_our_bags(tmp_path: Path, detection_msg: str) -> None:
    rosbag = _tool("rosbag")
    _system_module("genpy")
    path = tmp_path / "x.bag"
    _write_all(path, detection_msg, {"apple": 0, "orange": 1})
    info = subprocess.run([rosbag, "info", "--yaml", str(path)], capture_output=True, text=True, check=True)
    doc = yaml.safe_load(info.stdout)
    assert doc["messages"] == 10 and doc["indexed"] is True
    md5s = {t["type"]: t["md5"] for t in doc["types"]}
    assert all(md5s[t] == md5 for t, md5 in NOETIC_MD5.items() if t in md5s)
    defs = Ros1Definitions(THESIS)
    search = _msg_tree(tmp_path / "msg", defs)
    mine = [p for p in ("sensor_msgs", "vision_msgs", "yolo_msgs") if p in search]
    gen = tmp_path / "py"
    subprocess.run([SYSTEM_PYTHON, "-c", GENPY, json.dumps(search), str(gen), *mine], check=True,
                   capture_output=True)
    env = {**os.environ, "PYTHONPATH": str(gen)}
    check = subprocess.run([rosbag, "check", str(path)], capture_output=True, text=True, env=env)
    assert check.returncode == 0, check.stderr
    assert "need to occur" not in check.stdout and "Unknown" not in check.stdout, check.stdout
    assert "Bag file does not need any migrations" in check.stdout, check.stdout


def test_ros2_bags_offer_latched_tf_static(tmp_path: Path) -> None:
    for storage in ("sqlite3", "mcap"):
        path = tmp_path / storage
        with BagWriter(path, storage) as w:  # type: ignore[arg-type]
            w.write_tf(1.0, [("base", "cam", np.eye(4))], static=True)
            w.write_tf(1.0, [("base", "link", np.eye(4))], static=False)
        meta = yaml.safe_load((path / "metadata.yaml").read_text())
        qos = {t["topic_metadata"]["name"]: yaml.safe_load(t["topic_metadata"]["offered_qos_profiles"])
               for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]}
        # rosbag2's enums: history 1 keep_last, reliability 1 reliable, durability 1 transient_local, 2 volatile
        assert [(q["history"], q["depth"], q["reliability"], q["durability"]) for q in qos["/tf_static"]] == \
            [(1, 1, 1, 1)], storage
        assert [(q["history"], q["reliability"], q["durability"]) for q in qos["/tf"]] == [(1, 1, 2)], storage


def test_interrupted_recording_says_to_reindex(tmp_path: Path) -> None:
    good = tmp_path / "x.bag"
    _write_all(good, "thesis")
    active = tmp_path / "y.bag.active"
    active.write_bytes(good.read_bytes())
    with pytest.raises(BagError, match=r"interrupted .*`rosbag reindex .*y\.bag\.active`, rename it to y\.bag"):
        bag_info(active)
    raw = bytearray(good.read_bytes())
    at = raw.index(b"index_pos=") + 10
    raw[at:at + 8] = bytes(8)  # what a killed `rosbag record` leaves: the header's index position never set
    unindexed = tmp_path / "z.bag"
    unindexed.write_bytes(bytes(raw))
    with pytest.raises(BagError, match=r"interrupted \(it has no index\): run `rosbag reindex .*z\.bag`"):
        bag_info(unindexed)


def _scenario(tmp_path: Path, name: str, output: dict[str, object]) -> Path:
    sc = yaml.safe_load((ROOT / "data/demo/scenario.yaml").read_text())
    sc["robot"]["urdf"] = str(ROOT / "data/demo/robot.urdf")
    sc["scenes"]["sample"]["count"] = 3
    sc["output"] = {**sc["output"], **output, "dir": name}
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(sc))
    return path


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "fg_calib.cli", *args], capture_output=True, text=True, env=env)


def test_vision_msgs_ros1_round_trip_equals_the_thesis_format(tmp_path: Path) -> None:
    """simulate -> run with noetic vision_msgs (class ids mapped back by cameras[].labels) calibrates exactly
    as the same scenario written with the thesis's messages."""
    results = {}
    for name, msg in (("thesis", "thesis"), ("vision", "vision_msgs")):
        scenario = _scenario(tmp_path, name, {"detection_msg": msg})
        assert _cli("simulate", str(scenario), "--out", str(tmp_path / name)).returncode == 0
        done = _cli("run", str(tmp_path / name / "config.yaml"), "--out", str(tmp_path / f"{name}_out"))
        assert done.returncode == 0, done.stderr
        results[name] = (tmp_path / f"{name}_out" / "objects.csv").read_text()
    cfg = yaml.safe_load((tmp_path / "vision" / "config.yaml").read_text())
    assert cfg["cameras"][0]["labels"] == {0: "apple", 1: "orange"}
    assert results["vision"] == results["thesis"]
    assert "apple" in results["vision"]


def test_a_split_without_detection_topics_does_not_abort(tmp_path: Path) -> None:
    """`rosbag record --split`: the first split holds /tf_static and joint states but no detection yet (its
    connection is only written into the splits its messages fall in)."""
    scenario = _scenario(tmp_path, "sim", {})
    assert _cli("simulate", str(scenario), "--out", str(tmp_path / "sim")).returncode == 0
    first = tmp_path / "sim" / "scenes" / "scene_000-split.bag"
    with BagWriter(first, "ros1") as w:
        w.write_tf(1.6e9, [("robot_base_link", "x", np.eye(4))], static=True)
        w.write_joint_state(1.6e9, ["joint1"], np.array([0.0]))
    done = _cli("run", str(tmp_path / "sim" / "config.yaml"), "--out", str(tmp_path / "out"))
    assert done.returncode == 0, done.stderr
    # a dataset where no bag has the topic still stops, naming it
    cfg = yaml.safe_load((tmp_path / "sim" / "config.yaml").read_text())
    cfg["cameras"][0]["topic"] = cfg["cameras"][1]["topic"] = "/typo"
    cfg["cameras"][1]["topic"] = "/typo2"
    (tmp_path / "sim" / "bad.yaml").write_text(yaml.safe_dump(cfg))
    bad = _cli("run", str(tmp_path / "sim" / "bad.yaml"), "--out", str(tmp_path / "bad"))
    assert bad.returncode == 2 and "detection topic '/typo' is not in the bag" in bad.stderr, bad.stderr


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait(condition, what: str, timeout: float = 20.0) -> None:  # type: ignore[no-untyped-def]
    import time

    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.2)


def _stop(proc: subprocess.Popen[bytes], sig: int) -> None:
    """Signal one process we started (its own session: roscore's children, record's C++ recorder)."""
    import signal

    if proc.poll() is None:
        os.killpg(proc.pid, sig)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def test_real_rosbag_record_split_set_and_a_killed_recording(tmp_path: Path) -> None:
    """roscore on a free port; `rosbag record --split --duration 1` of the demo bags played back (its first
    splits hold no detection: only joint states, or nothing); `fgcalib run` on the split set calibrates;
    a `rosbag record` killed with SIGKILL leaves X.bag.active, which fg_calib says to reindex, and which
    reads after `rosbag reindex` and the rename."""
    import signal

    roscore, rosbag, rostopic = _tool("roscore"), _tool("rosbag"), _tool("rostopic")
    port = _free_port()
    env = {**os.environ, "ROS_MASTER_URI": f"http://127.0.0.1:{port}", "ROS_HOME": str(tmp_path / "home"),
           "ROS_LOG_DIR": str(tmp_path / "log")}
    env.pop("PYTHONPATH", None)

    def start(*cmd: str) -> subprocess.Popen[bytes]:
        return subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)

    scenes = ROOT / "data/demo/sim/scenes"
    topics = ["/joint_states", "/tf", "/tf_static", "/yolo_chest_detection", "/yolo_arm_detection"]
    core = start(roscore, "-p", str(port))
    procs = [core]
    try:
        _wait(lambda: subprocess.run([rostopic, "list"], env=env, capture_output=True).returncode == 0, "roscore")
        split = start(rosbag, "record", "--split", "--duration=1", "-O", "split", *topics)
        # small chunks: a killed recorder loses its open chunk, and the test wants messages on disk
        killed = start(rosbag, "record", "--chunksize=1", "-O", "killed", "/joint_states")
        procs += [split, killed]
        _wait(lambda: (tmp_path / "split_0.bag.active").exists() and (tmp_path / "killed.bag.active").exists(),
              "rosbag record")
        play = [rosbag, "play", "-q", "-d", "1"]
        subprocess.run([*play, "-u", "1.5", "--topics", "/joint_states", "/tf", "/tf_static", "--",
                        str(scenes / "scene_010.bag")], env=env, check=True, capture_output=True, cwd=tmp_path)
        subprocess.run([*play, "-r", "4", str(scenes / "scene_000.bag"), str(scenes / "scene_001.bag")], env=env,
                       check=True, capture_output=True, cwd=tmp_path)
        _stop(split, signal.SIGINT)  # a clean stop: every split indexed and renamed to .bag
        _stop(killed, signal.SIGKILL)
    finally:
        for proc in reversed(procs):
            _stop(proc, signal.SIGINT)
    splits = sorted(tmp_path.glob("split_*.bag"))
    first = [bag_info(p) for p in splits[:2]]
    assert not any(t in info.topics for info in first for t in topics[3:]), "the first splits hold no detection"
    cfg = yaml.safe_load((ROOT / "data/demo/sim/config.yaml").read_text())
    cfg["robot"]["urdf"] = str(ROOT / "data/demo/sim/nominal.urdf")
    cfg["bags"] = [{"path": "split_*.bag", "scene_gap": 1.0}]
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(cfg))
    done = _cli("run", str(tmp_path / "config.yaml"), "--out", str(tmp_path / "out"))
    assert done.returncode == 0, done.stderr
    assert f"bag {splits[0].name}: no detections on the camera topics" in done.stdout + done.stderr

    active = tmp_path / "killed.bag.active"
    with pytest.raises(BagError, match=r"interrupted .*run `rosbag reindex .*killed\.bag\.active`, rename it"):
        bag_info(active)
    subprocess.run([rosbag, "reindex", str(active)], env=env, check=True, capture_output=True, cwd=tmp_path)
    active.rename(tmp_path / "killed.bag")
    assert bag_info(tmp_path / "killed.bag").message_count > 0
