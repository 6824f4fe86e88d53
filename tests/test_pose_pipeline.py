"""A fixed board whose 6-DOF pose the wrist camera measures, from fg_calib's own plain-file format, through
`fgcalib run`: the board becomes one Pose3 for all samples and the camera mount is recovered."""

from pathlib import Path

import numpy as np
import yaml

from fg_calib import cli, se3
from fg_calib.bags.records import matrix_to_quaternion
from fg_calib.robot import KinematicTree, Offsets

ROOT = Path(__file__).resolve().parents[1]
URDF = ROOT / "data" / "demo" / "robot.urdf"
JOINTS = [f"joint{i}" for i in range(1, 7)]
TRUTH_XYZ, TRUTH_RPY = np.array([0.004, -0.003, 0.005]), np.array([0.01, -0.008, 0.012])


def board_samples(n=25, seed=3, noise: tuple[float, float] | None = None, camera: np.ndarray | None = None):
    """The wrist camera's poses of a fixed board from ``n`` random arm poses, exact or (``noise`` = rotation
    rad, position m sigmas) measured camera_T_board·Exp([ω, v]), ω ~ N(0, σ_r²·I), v ~ N(0, σ_p²·I) (the
    residual's tangent: graph/poses.py); ``camera``: the wrist camera mount's true offset (4x4; default the
    TRUTH_XYZ / TRUTH_RPY one)."""
    rng = np.random.default_rng(seed)
    tree = KinematicTree.load(URDF)
    mount = se3.xyz_rpy_to_matrix(TRUTH_XYZ, TRUTH_RPY) if camera is None else camera
    truth = Offsets({"arm_camera_joint": mount}, {})
    board = se3.xyz_rpy_to_matrix(np.array([0.45, 0.05, 0.05]), np.array([0.0, np.pi, 0.3]))
    out = []
    for i in range(n):
        q = dict(zip(JOINTS, rng.uniform(-0.5, 0.5, 6).tolist()))
        z = se3.inverse(tree.fk("arm_camera_link", q, truth)) @ board
        if noise is not None:
            import gtsam

            xi = np.concatenate([rng.normal(0, noise[0], 3), rng.normal(0, noise[1], 3)])
            z = z @ gtsam.Pose3.Expmap(xi).matrix()
        qx, qy, qz, qw = matrix_to_quaternion(z[:3, :3])
        pose = {"x": float(z[0, 3]), "y": float(z[1, 3]), "z": float(z[2, 3]), "qw": qw, "qx": qx, "qy": qy, "qz": qz}
        out.append({"id": f"s{i}", "joints": q, "observations": [{"topic": "/board", "label": "board", "pose": pose}]})
    return {"samples": out}


def board_config(bag: str, labels: dict[str, str] | None = None,
                 parameters: list[dict] | None = None) -> dict:
    """The wrist camera measuring a fixed board of free pose (6-DOF poses) from ``bag``, as a config dict."""
    camera = {"name": "arm", "frame": "arm_camera_link", "topic": "/board", "observation": "pose",
              **({"labels": labels} if labels else {})}
    return {"robot": {"urdf": str(URDF), "base_frame": "robot_base_link"},
            "bags": [{"path": bag, "scene_gap": None}], "cameras": [camera],
            "landmarks": [{"name": "board", "kind": "fixed", "labels": ["board"],
                           "free": ["x", "y", "z", "roll", "pitch", "yaw"], "prior_translation": 1.0,
                           "prior_rotation": 1.0}],
            "parameters": parameters or [{"joint": "arm_camera_joint", "offset": "origin"}],
            "solver": {"robust": "none"}}


def test_a_fixed_board_calibrates_the_wrist_camera_mount(tmp_path):
    (tmp_path / "samples.yaml").write_text(yaml.safe_dump(board_samples()), encoding="utf-8")
    cfg = board_config("samples.yaml")
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(cfg), encoding="utf-8")
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--out", str(out), "--quiet", "--no-report"]) == 0
    doc = yaml.safe_load((out / "calibration.yaml").read_text(encoding="utf-8"))
    assert doc["solver"]["status"] == "converged"
    got = doc["parameters"]["arm_camera_joint"]["estimate"]
    want = dict(zip(("x", "y", "z", "roll", "pitch", "yaw"), [*TRUTH_XYZ, *TRUTH_RPY]))
    # the estimate's coordinates (Pose3 logmap) differ from xyz/rpy at second order: ~1e-5 here
    assert max(abs(got[a] - want[a]) for a in want) < 2e-4, (got, want)
    pose = doc["residuals"]["pose"]["arm"]
    assert pose["observations"] == 25 and pose["position_mm"]["after"]["max"] < 1e-3
    assert pose["orientation_deg"]["after"]["max"] < 1e-4 and pose["position_mm"]["before"]["mean"] > 1.0


def test_pose_stamped_in_a_bag_still_segments_become_views(tmp_path, capsys):
    """The same rig recorded as a ROS 2 bag: joint states at 20 Hz, the board's PoseStamped at 10 Hz during
    holds of 1 s between moves; each hold's frames become one view (cameras[].labels names PoseStamped's
    "0"), the moves' frames none; an id the map lacks is one error line."""
    from fg_calib.bags import BagWriter

    rng = np.random.default_rng(4)
    tree = KinematicTree.load(URDF)
    truth = Offsets({"arm_camera_joint": se3.xyz_rpy_to_matrix(TRUTH_XYZ, TRUTH_RPY)}, {})
    board = se3.xyz_rpy_to_matrix(np.array([0.45, 0.05, 0.05]), np.array([0.0, np.pi, 0.3]))
    holds = [rng.uniform(-0.5, 0.5, 6) for _ in range(12)]
    bag = tmp_path / "rec"
    with BagWriter(bag, "mcap") as w:
        t = 0.0
        for k, q in enumerate(holds):
            nxt = holds[k + 1] if k + 1 < len(holds) else q
            for i in range(20):  # hold 1 s, then move 0.5 s to the next hold
                w.write_joint_state(t + 0.05 * i, JOINTS, q)
                if i % 2 == 0:
                    z = se3.inverse(tree.fk("arm_camera_link", dict(zip(JOINTS, q.tolist())), truth)) @ board
                    w.write_poses("/board", t + 0.05 * i, "arm_camera_link", ["0"], z[None], kind="pose_stamped")
            for i in range(10):
                w.write_joint_state(t + 1.0 + 0.05 * i, JOINTS, q + (nxt - q) * (i + 1) / 10)
            t += 1.5
    cfg = board_config("rec", labels={"0": "board"})
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(cfg), encoding="utf-8")
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--out", str(out), "--quiet", "--no-report"]) == 0
    doc = yaml.safe_load((out / "calibration.yaml").read_text(encoding="utf-8"))
    assert doc["data"]["views"] == len(holds) and doc["residuals"]["pose"]["arm"]["observations"] == len(holds)
    got = doc["parameters"]["arm_camera_joint"]["estimate"]
    want = dict(zip(("x", "y", "z", "roll", "pitch", "yaw"), [*TRUTH_XYZ, *TRUTH_RPY]))
    assert max(abs(got[a] - want[a]) for a in want) < 2e-4, (got, want)
    # a marker id the map lacks: one error line naming the id, the map and the key to fix
    cfg["cameras"][0]["labels"] = {"3": "board"}
    path.write_text(yaml.safe_dump(cfg), encoding="utf-8")
    assert cli.main(["run", str(path), "--out", str(tmp_path / "out2"), "--quiet", "--no-report"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "class id '0' is not in cameras[0].labels" in err[0]
    assert "which maps 3" in err[0] and not (tmp_path / "out2").exists()


def test_recalibrate_check_tests_a_board_rig_and_names_the_bumped_camera(tmp_path):
    """`recalibrate --check` on a rig of landmark views only (it used to refuse: no free objects, dof 0): the
    board's poses of the same rig are consistent with the calibration; after the wrist camera's mount is
    bumped by 4 mm and 0.5 deg they are not, and freeing that mount alone explains them."""
    noise = (0.001, 0.001)  # rad, m: the board_config's pose_rotation and pose_position
    (tmp_path / "a.yaml").write_text(yaml.safe_dump(board_samples(30, 3, noise)), encoding="utf-8")
    bumped = se3.xyz_rpy_to_matrix(TRUTH_XYZ, TRUTH_RPY) @ se3.xyz_rpy_to_matrix(
        np.array([0.004, 0.0, 0.0]), np.array([0.0, 0.0, np.radians(0.5)]))
    (tmp_path / "same.yaml").write_text(yaml.safe_dump(board_samples(30, 4, noise)), encoding="utf-8")
    (tmp_path / "moved.yaml").write_text(yaml.safe_dump(board_samples(30, 5, noise, bumped)), encoding="utf-8")
    for name in ("a", "same", "moved"):
        (tmp_path / f"{name}.cfg.yaml").write_text(yaml.safe_dump(board_config(f"{name}.yaml")), encoding="utf-8")
    assert cli.main(["run", str(tmp_path / "a.cfg.yaml"), "--out", str(tmp_path / "out"), "--no-report"]) == 0
    for name, consistent in (("same", True), ("moved", False)):
        out = tmp_path / f"check_{name}"
        assert cli.main(["recalibrate", str(tmp_path / f"{name}.cfg.yaml"), "--from", str(tmp_path / "out"),
                         "--check", "--out", str(out), "--quiet"]) == 0
        doc = yaml.safe_load((out / "check.yaml").read_text())
        test = doc["test"]
        assert test["observations"] == 30 and test["dof"] == 30 * 6 - 6  # the board's free pose solved
        assert (test["verdict"] == "consistent") == consistent, test
    assert doc["most_likely_moved"]["joint"] == "arm_camera_joint" and doc["most_likely_moved"]["explains_the_data"]
