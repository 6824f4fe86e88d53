"""fgcalib inspect on the real Panda bags: URDF-vs-TF consistency, and a deliberately wrong URDF."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from fg_calib.cli import main

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
REAL = SHARED / "data" / "real"
PANDA = SHARED / "robots" / "panda.urdf"

pytestmark = pytest.mark.skipif(not REAL.is_dir() or not PANDA.is_file(),
                                reason="../shared/data/real or ../shared/robots is absent")


def _config(tmp_path, urdf, bags):
    cfg = {
        "robot": {"urdf": str(urdf)},
        "bags": [{"path": str(b)} for b in bags],
        "cameras": [{"name": "stand", "frame": "panda_link0", "topic": "/stand_detections"},
                    {"name": "hand", "frame": "panda_hand", "topic": "/hand_detections"}],
        "parameters": [{"joints": [f"panda_joint{i}" for i in range(1, 8)], "offset": "angle"}],
    }
    p = tmp_path / "panda.yaml"
    p.write_text(yaml.safe_dump(cfg))
    return p


def _inspect_json(capsys, cfg):
    assert main(["inspect", str(cfg), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_panda_urdf_consistent_with_both_bags(tmp_path, capsys):
    cfg = _config(tmp_path, PANDA, [REAL / "panda_moveit_ros1.bag", REAL / "panda_moveit_ros2"])
    out = _inspect_json(capsys, cfg)
    chain = [r for r in out["tf"] if r["on_camera_chain"]]
    assert {r["joint"] for r in chain} >= {f"panda_joint{i}" for i in range(1, 8)}
    assert all(r["consistent"] for r in chain)
    assert max(max(r["max_translation"], r["max_rotation"]) for r in chain) < 1e-6
    ros1 = {r["joint"]: r for r in chain if r["bag"] == "panda_moveit_ros1.bag"}
    assert ros1["panda_joint3"]["mode"] == "joint_states" and ros1["panda_joint3"]["samples"] == 110
    ros2 = {r["joint"]: r for r in chain if r["bag"] == "panda_moveit_ros2"}
    assert ros2["panda_joint3"]["mode"] == "from_tf"  # the ROS2 bag has no /joint_states
    assert out["bags"][0]["topics"]["/tf"]["count"] == 110
    assert not any("deviates" in p for p in out["problems"])
    assert any("/hand_detections is not in the bag" in p for p in out["problems"])


def test_wrong_joint_origin_is_reported(tmp_path, capsys):
    text = PANDA.read_text()
    start = text.index('<joint name="panda_joint4"')
    origin = text.index("<origin", start)
    end = text.index("/>", origin)
    wrong = text[:origin] + '<origin rpy="1.5707963267948966 0 0" xyz="0.0925 0 0"' + text[end:]
    assert wrong != text
    urdf = tmp_path / "panda_wrong.urdf"
    urdf.write_text(wrong)
    cfg = _config(tmp_path, urdf, [REAL / "panda_moveit_ros1.bag"])
    out = _inspect_json(capsys, cfg)
    bad = [r for r in out["tf"] if not r["consistent"] and r["on_camera_chain"]]
    assert [r["joint"] for r in bad] == ["panda_joint4"]
    assert bad[0]["max_translation"] == pytest.approx(0.0100, abs=1e-4)  # 0.0825 -> 0.0925 m
    assert any("panda_link3 -> panda_link4 (joint panda_joint4) deviates" in p for p in out["problems"])
    # the readable form names it too
    assert main(["inspect", str(cfg)]) == 0
    err = capsys.readouterr().err
    assert "DEVIATES" in err and "panda_joint4" in err


def test_tf_source_recovers_joint_states(tmp_path):
    """kinematics.source: tf — joint angles recovered from /tf through the URDF match /joint_states."""
    import numpy as np

    from fg_calib import config
    from fg_calib.observations import read_joint_tracks
    from fg_calib.robot import KinematicTree

    tree = KinematicTree.load(PANDA)
    base = yaml.safe_load(_config(tmp_path, PANDA, [REAL / "panda_moveit_ros1.bag"]).read_text())
    joints = [f"panda_joint{i}" for i in range(1, 8)]
    tracks = {source: read_joint_tracks(REAL / "panda_moveit_ros1.bag",
                                        config.parse(dict(base, kinematics={"source": source})), tree, joints)
              for source in ("joint_states", "tf")}
    for j in joints:
        a, b = tracks["joint_states"], tracks["tf"]
        assert len(b.stamps[j]) == 110
        q_js = a.at(j, b.stamps[j], 1e-6)
        assert not np.isnan(q_js).any()
        assert np.abs(q_js - b.values[j]).max() < 1e-9


def test_fk_reproduces_every_arm_tf_edge_to_1e9():
    """panda.urdf driven by the bag's /joint_states reproduces the 770 dynamic arm edges (7 joints x 110
    messages) and the static arm/hand edges. The two finger edges differ from this URDF by a 180° turn
    of the right finger frame (the recording used an older franka_description); they are reported, not
    hidden."""
    from fg_calib.inspect import tf_consistency
    from fg_calib.robot import KinematicTree

    checks = tf_consistency(KinematicTree.load(PANDA), REAL / "panda_moveit_ros1.bag", "/joint_states", 1e-6)
    arm = [c for c in checks if c.joint in {f"panda_joint{i}" for i in range(1, 8)}]
    assert sum(c.samples for c in arm) == 770
    assert all(c.mode == "joint_states" for c in arm)
    assert max(max(c.max_translation, c.max_rotation) for c in arm) < 1e-9
    static = [c for c in checks if c.static and c.joint is not None]
    assert static and max(max(c.max_translation, c.max_rotation) for c in static) < 1e-9
    finger = {c.joint: c for c in checks if c.joint and "finger" in c.joint}
    assert finger["panda_finger_joint1"].consistent
    assert abs(finger["panda_finger_joint2"].max_rotation - np.pi) < 1e-6
