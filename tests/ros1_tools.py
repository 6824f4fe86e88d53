"""Running the real ROS 1 tools (Debian's packages, under the system Python) from the tests.

They are not importable from the venv: each check runs as a subprocess of /usr/bin/python3 or as a
command, and a test skips with the reason when the tool is missing.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

SYSTEM_PYTHON = "/usr/bin/python3"
RSP = "/usr/lib/robot_state_publisher/robot_state_publisher"


def system_imports(*modules: str) -> bool:
    """Whether the system Python imports ``modules`` (Debian's python3-rospy, python3-tf2-ros, ...)."""
    if not Path(SYSTEM_PYTHON).exists():
        return False
    code = "import " + ", ".join(modules)
    return subprocess.run([SYSTEM_PYTHON, "-c", code], capture_output=True, timeout=60).returncode == 0


def need_command(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pytest.skip(f"{name} is not installed (Debian: apt install liburdfdom-tools ros-core ...)")
    return path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def ros_env(home: Path, port: int) -> dict[str, str]:
    """The environment of a private ROS master on ``port`` whose logs go under ``home``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROS")}
    env.update(ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_HOSTNAME="127.0.0.1", ROS_HOME=str(home),
               ROS_LOG_DIR=str(home / "log"), PYTHONPATH="")
    return env


# system-Python script: roscore on a free port, robot_state_publisher with the URDF, one /joint_states
# message (latched, re-published), then the TF of each requested frame looked up with tf2_ros
_RSP_SCRIPT = r'''
import json, subprocess, sys, time
JOINT_STATE = """Header header
string[] name
float64[] position
float64[] velocity
float64[] effort
================================================================================
MSG: std_msgs/Header
uint32 seq
time stamp
string frame_id
"""
job = json.load(open(sys.argv[1]))
core = subprocess.Popen(["roscore", "-p", str(job["port"])], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
rsp = None
try:
    import rosgraph
    deadline = time.time() + 20
    while not rosgraph.is_master_online():
        if time.time() > deadline:
            sys.exit("roscore did not come up")
        time.sleep(0.1)
    import rospy, tf2_ros
    try:
        from sensor_msgs.msg import JointState
    except ImportError:  # Debian's ros-core lacks python3-sensor-msgs: genpy builds the class from its text
        import genpy.dynamic
        JointState = genpy.dynamic.generate_dynamic("sensor_msgs/JointState", JOINT_STATE)["sensor_msgs/JointState"]
    rospy.set_param("/robot_description", open(job["urdf"]).read())
    rsp = subprocess.Popen([job["rsp"]], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rospy.init_node("fgcalib_test", anonymous=True, disable_signals=True)
    buf = tf2_ros.Buffer()
    tf2_ros.TransformListener(buf)
    pub = rospy.Publisher("/joint_states", JointState, queue_size=1, latch=True)
    out = {}
    deadline = time.time() + 20
    while len(out) < len(job["frames"]) and time.time() < deadline:
        msg = JointState(name=job["names"], position=job["positions"])
        msg.header.stamp = rospy.Time.now()  # robot_state_publisher stamps the TFs with it
        pub.publish(msg)
        time.sleep(0.2)
        for frame in job["frames"]:
            try:
                t = buf.lookup_transform(job["base"], frame, rospy.Time(0)).transform
            except Exception:
                continue
            out[frame] = [t.translation.x, t.translation.y, t.translation.z,
                          t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w]
    print(json.dumps(out))
finally:
    for p in (rsp, core):
        if p is not None:
            p.terminate()
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
'''


def robot_state_publisher_tf(urdf: Path, base: str, frames: list[str], q: dict[str, float],
                             workdir: Path) -> dict[str, list[float]]:
    """base_T_frame (x y z qx qy qz qw) that the real robot_state_publisher publishes for ``urdf`` at ``q``."""
    if not (shutil.which("roscore") and Path(RSP).exists() and system_imports("rospy", "tf2_ros", "rosgraph")):
        pytest.skip("ROS 1 (ros-core, ros-robot-state-publisher, python3-rospy, python3-tf2-ros) is not installed")
    port = free_port()
    job: dict[str, Any] = {"port": port, "urdf": str(urdf), "rsp": RSP, "base": base, "frames": frames,
                           "names": list(q), "positions": [float(v) for v in q.values()]}
    (workdir / "job.json").write_text(json.dumps(job))
    (workdir / "rsp_tf.py").write_text(_RSP_SCRIPT)
    res = subprocess.run([SYSTEM_PYTHON, str(workdir / "rsp_tf.py"), str(workdir / "job.json")],
                         capture_output=True, text=True, timeout=90, env=ros_env(workdir, port))
    if res.returncode != 0:
        sys.stderr.write(res.stderr)
    assert res.returncode == 0, res.stderr[-2000:]
    got: dict[str, list[float]] = json.loads(res.stdout.strip().splitlines()[-1])
    return got
