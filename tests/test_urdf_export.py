"""calibrated.urdf is the input URDF with only the calibrated origins' numbers changed (docs/outputs.md,
"calibrated.urdf"), reproduces the calibrated model, and the real ROS 1 tools accept it."""

from __future__ import annotations

import difflib
import subprocess
from pathlib import Path

import numpy as np
import yourdfpy

from fg_calib import se3
from fg_calib.robot import KinematicTree, Offsets
from fg_calib.urdf_text import top_level_joints
from tests.ros1_tools import need_command, robot_state_publisher_tf

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "data" / "demo" / "sim" / "nominal.urdf"

# what re-serialising used to break: a transmission's and a ros2_control block's <joint>, xacro:
# elements, CDATA, comments holding <joint> tags, single quotes, attribute order, odd whitespace, an
# entity in a name, a joint without <origin> and an <origin> without rpy
ODD = """<?xml version='1.0' encoding='UTF-8'?>
<!-- licence: keep me -->
<robot name='odd' xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:property name="pi" value="3.14159"/>
  <link name="base"/>   <link name='l1'/>
  <link name="l2"><visual><geometry><mesh filename="package://odd/meshes/l2.stl"   scale="1 1 1"/></geometry>
    </visual></link>
  <link name="cam &amp; mount"/>
  <link name="tool"/>
  <!-- <joint name="j1" type="revolute"><origin xyz="9 9 9"/></joint> -->
  <joint type="revolute"
         name="j1">
    <parent link="base"/><child link="l1"/>
    <origin   rpy = "0.1 0.2 0.3"
      xyz='0.01   0.02 0.03' />
    <axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="j2" type="prismatic">
    <parent link="l1"/>
    <child link="l2"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="1" effort="1" velocity="1"/>
  </joint>
  <joint name="cam_joint" type="fixed"><parent link="l2"/><child link="cam &amp; mount"/>
    <origin xyz="0.1 0 0.2"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="l2"/><child link="tool"/>
    <origin xyz="0 0 0.3" rpy="0 1.5 0"/>
  </joint>
  <transmission name="t1">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="j1"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="m1"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <ros2_control name="odd" type="system">
    <joint name="j1"><command_interface name="position"/></joint>
    <joint name="cam_joint"><state_interface name="position"/></joint>
  </ros2_control>
  <gazebo><plugin name="p" filename="x.so"><![CDATA[<joint name="j1"><origin xyz="1 2 3"/></joint> & <raw>]]>
  </plugin></gazebo>
  <xacro:macro name="m" params="x"><joint name="j1"><origin xyz="${x} 0 0"/></joint></xacro:macro>
</robot>
"""

OFFSETS = Offsets(
    origin={"cam_joint": se3.xyz_rpy_to_matrix([0.01, -0.02, 0.005], [0.02, -0.01, 0.03]),
            "j1": se3.xyz_rpy_to_matrix([0.003, 0.0, -0.001], [0.0, 0.0, 0.0])},
    angle={"j2": 0.004, "j1": 0.02})
Q = {"j1": 0.4, "j2": 0.2}


def _odd(tmp_path: Path) -> tuple[KinematicTree, Path]:
    path = tmp_path / "odd.urdf"
    path.write_text(ODD, encoding="utf-8")
    return KinematicTree.load(path), path


def _changed_lines(before: str, after: str) -> tuple[list[str], list[str]]:
    removed, added = [], []
    for line in difflib.ndiff(before.splitlines(), after.splitlines()):
        if line.startswith("- "):
            removed.append(line[2:])
        elif line.startswith("+ "):
            added.append(line[2:])
    return removed, added


def test_only_calibrated_origins_change(tmp_path):
    tree, _ = _odd(tmp_path)
    out = tree.calibrated_urdf(OFFSETS, " calibrated by fg_calib (test) ").decode("utf-8")
    removed, added = _changed_lines(ODD, out)
    # j1's origin (two lines), cam_joint's origin; j2 gains one, the comment is new
    assert removed == ["    <origin   rpy = \"0.1 0.2 0.3\"", "      xyz='0.01   0.02 0.03' />",
                       '    <origin xyz="0.1 0 0.2"/>']
    assert len(added) == 5 and "<!-- calibrated by fg_calib (test) -->" in added[0]
    assert added[1].startswith('    <origin   rpy = "') and added[2].startswith("      xyz='")
    assert added[3] == '    <origin xyz="0.004 0 0" rpy="0 0 0"/>'  # j2 had none: its prismatic offset
    assert added[4].startswith('    <origin xyz="') and ' rpy="' in added[4] and added[4].endswith('"/>')
    # the transmission, ros2_control, CDATA, the comment and the xacro macro are byte for byte the same
    for kept in ("<![CDATA[<joint name=\"j1\"><origin xyz=\"1 2 3\"/></joint> & <raw>]]>",
                 '<xacro:macro name="m" params="x"><joint name="j1"><origin xyz="${x} 0 0"/></joint></xacro:macro>',
                 '<joint name="j1"><hardwareInterface>', '<joint name="cam_joint"><state_interface',
                 '<!-- <joint name="j1" type="revolute"><origin xyz="9 9 9"/></joint> -->',
                 "<?xml version='1.0' encoding='UTF-8'?>\n<!-- licence: keep me -->\n"):
        assert kept in out
    assert "ns0:" not in out and "xacro:property" in out


def test_calibrated_urdf_reproduces_the_model(tmp_path):
    tree, _ = _odd(tmp_path)
    out = tmp_path / "calibrated.urdf"
    out.write_bytes(tree.calibrated_urdf(OFFSETS))
    again = KinematicTree.load(out)
    ref = yourdfpy.URDF.load(str(out), load_meshes=False, filename_handler=yourdfpy.filename_handler_null)
    ref.update_cfg(Q)
    for frame in ("l1", "l2", "cam & mount", "tool"):
        want = tree.fk(frame, Q, OFFSETS)
        np.testing.assert_allclose(again.fk(frame, Q), want, rtol=0, atol=1e-12)
        np.testing.assert_allclose(ref.get_transform(frame, "base"), want, rtol=0, atol=1e-12)


def test_locked_axes_keep_their_text(tmp_path):
    """A Δ whose locked rotation carries the locked prior's ~1e-12 rad leaves the rpy text as written
    when only x, y, z were free; an angle offset about y keeps roll and yaw as written."""
    tree = KinematicTree.load(DEMO)
    noisy = se3.xyz_rpy_to_matrix([0.01, -0.02, 0.003], [3e-12, -2e-12, 1e-12])
    offsets = Offsets({"chest_camera_joint": noisy}, {"joint2": 0.01})
    text = DEMO.read_text(encoding="utf-8")
    out = tree.calibrated_urdf(offsets, free={"chest_camera_joint": ("x", "y", "z")}).decode("utf-8")
    removed, added = _changed_lines(text, out)
    assert removed == ['    <origin xyz="0.0 0.069 0.033" rpy="0.0 0.0 0.0"/>',
                       '    <origin xyz="0.0 0.0 0.7" rpy="0.0 0.8 0.0"/>']
    assert added[0] == '    <origin xyz="0.0 0.069 0.033" rpy="0.0 0.01 0.0"/>'
    assert added[1].endswith(' rpy="0.0 0.8 0.0"/>') and "0.7" not in added[1]
    # only x free: the locked y, z (and rotation) noise moves no other number of the origin
    only_x = tree.calibrated_urdf(Offsets({"chest_camera_joint": noisy}), free={"chest_camera_joint": ("x",)})
    removed, added = _changed_lines(text, only_x.decode("utf-8"))
    assert removed == ['    <origin xyz="0.0 0.0 0.7" rpy="0.0 0.8 0.0"/>']
    x, y, z = (float(v) for v in added[0].split('"')[1].split())
    assert y == 0.0 and np.allclose((x, z), (0.01 * np.cos(0.8), 0.7 - 0.01 * np.sin(0.8)), rtol=0, atol=1e-15)
    assert added[0].endswith('rpy="0.0 0.8 0.0"/>')
    # without the free axes, the noise is a (tiny) rotation and is written
    assert "0.8 0.0\"" not in tree.calibrated_urdf(offsets).decode("utf-8").split("chest_camera_joint")[1][:300]


def test_scanner_finds_only_the_robots_joints():
    found = top_level_joints(ODD)
    assert sorted(found) == ["cam_joint", "j1", "j2", "tool_joint"]
    assert found["j2"].origin is None
    assert found["cam_joint"].origin is not None and "rpy" not in found["cam_joint"].origin.attrs
    j1 = found["j1"].origin
    assert j1 is not None and ODD[j1.attrs["xyz"].start:j1.attrs["xyz"].end] == "0.01   0.02 0.03"


def test_check_urdf_accepts_it(tmp_path):
    check = need_command("check_urdf")
    tree, _ = _odd(tmp_path)
    for name, text in (("odd.urdf", tree.calibrated_urdf(OFFSETS, "c")),
                       ("demo.urdf", KinematicTree.load(DEMO).calibrated_urdf(
                           Offsets({"arm_camera_joint": se3.xyz_rpy_to_matrix([0.01, 0, 0], [0, 0.02, 0])},
                                   {"joint3": 0.01}), "c"))):
        path = tmp_path / name
        path.write_bytes(text)
        res = subprocess.run([check, str(path)], capture_output=True, text=True, timeout=30)
        assert res.returncode == 0 and "Successfully Parsed XML" in res.stdout, res.stdout + res.stderr


def test_robot_state_publisher_reproduces_the_camera_poses(tmp_path):
    tree = KinematicTree.load(DEMO)
    offsets = Offsets({"arm_camera_joint": se3.xyz_rpy_to_matrix([0.01, -0.004, 0.002], [0.01, 0.02, -0.03]),
                       "chest_camera_joint": se3.xyz_rpy_to_matrix([0.02, 0.01, -0.01], [0, 0, 0])},
                      {f"joint{i}": 0.01 * i for i in range(1, 7)})
    urdf = tmp_path / "calibrated.urdf"
    urdf.write_bytes(tree.calibrated_urdf(offsets, "c"))
    q = {f"joint{i}": 0.1 * i - 0.2 for i in range(1, 7)}
    frames = ["arm_camera_link", "chest_camera_link"]
    got = robot_state_publisher_tf(urdf, "robot_base_link", frames, q, tmp_path)
    assert sorted(got) == frames
    for frame in frames:
        want = tree.fk(frame, q, offsets)
        x, y, z, qx, qy, qz, qw = got[frame]
        m = se3.transform(_quat_matrix(qx, qy, qz, qw), np.array([x, y, z]))
        np.testing.assert_allclose(m, want, rtol=0, atol=1e-12)


def _quat_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    from fg_calib.bags import quaternion_to_matrix

    return np.asarray(quaternion_to_matrix(x, y, z, w), dtype=np.float64)
