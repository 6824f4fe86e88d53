"""FK against yourdfpy on the real URDFs; offsets; URDF export round trip."""

from pathlib import Path

import numpy as np
import pytest
import yourdfpy

from fg_calib import se3
from fg_calib.robot import FixedFrame, KinematicTree, Offsets, RobotError, add_fixed_frames

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "robots"
DEMO = ROOT / "data" / "demo" / "robot.urdf"
REAL = sorted(SHARED.glob("*.urdf")) if SHARED.is_dir() else []


def _yourdfpy(path):
    return yourdfpy.URDF.load(str(path), load_meshes=False, filename_handler=yourdfpy.filename_handler_null)


@pytest.mark.parametrize("path", REAL + [DEMO], ids=lambda p: p.name)
def test_fk_matches_yourdfpy(path):
    tree = KinematicTree.load(path)
    ref = _yourdfpy(path)
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(10):
        cfg = {}
        for name in ref.actuated_joint_names:
            j = tree.joints[name]
            cfg[name] = rng.uniform(0, 0.04) if j.type == "prismatic" else rng.uniform(-2.5, 2.5)
        ref.update_cfg(cfg)
        for link in tree.links:
            worst = max(worst, np.abs(ref.get_transform(link, ref.base_link) - tree.fk(link, cfg)).max())
    assert worst < 1e-12


@pytest.mark.parametrize("path", REAL + [DEMO], ids=lambda p: p.name)
def test_urdf_read_as_yourdfpy_reads_it(path):
    """The tree keeps yourdfpy's reading of the URDF to the last bit: origins, axes (normalised), mimics,
    links and the robot's name."""
    tree, ref = KinematicTree.load(path), _yourdfpy(path)
    assert tree.name == ref.robot.name and tree.links == {link.name for link in ref.robot.links}
    assert list(tree.joints) == [j.name for j in ref.robot.joints]
    for j in ref.robot.joints:
        ours = tree.joints[j.name]
        assert (ours.type, ours.parent, ours.child) == (j.type, j.parent, j.child)
        np.testing.assert_array_equal(ours.origin, np.eye(4) if j.origin is None else j.origin)
        np.testing.assert_array_equal(ours.axis, j.axis / (np.linalg.norm(j.axis) or 1.0))
        assert ours.mimic == (None if j.mimic is None else (j.mimic.joint, j.mimic.multiplier, j.mimic.offset))


@pytest.mark.parametrize(("old", "new", "needle"), [
    ('<robot name="open_manipulator_p_fgcalib_demo">', "<robot>", "a <robot> has no name attribute"),
    ('<link name="link5"/>', "<link/>", "a <link> has no name attribute"),
    ('<joint name="joint3" type="revolute">', '<joint type="revolute">', "a <joint> has no name attribute"),
    ('<parent link="link5"/>', "<parent/>", "joint 'joint5' has no <parent link="),
    ('<child link="link6"/>', "<child/>", "joint 'joint5' has no <child link="),
])
def test_urdf_without_a_name_or_a_link_is_refused(tmp_path, old, new, needle):
    text = DEMO.read_text()
    assert old in text
    with pytest.raises(RobotError, match=needle):
        KinematicTree.from_text(text.replace(old, new, 1).encode(), tmp_path / "r.urdf")


def _mdh(a: float, d: float, alpha: float, theta: float) -> np.ndarray:
    """Craig's modified Denavit-Hartenberg link transform Rx(alpha) Tx(a) Rz(theta) Tz(d)."""
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array([[ct, -st, 0.0, a],
                     [st * ca, ct * ca, -sa, -d * sa],
                     [st * sa, ct * sa, ca, d * ca],
                     [0.0, 0.0, 0.0, 1.0]])


# Franka's published modified-DH parameters of the Panda arm (a, d, alpha per joint), then the flange
PANDA_DH = [(0.0, 0.333, 0.0), (0.0, 0.0, -np.pi / 2), (0.0, 0.316, np.pi / 2), (0.0825, 0.0, np.pi / 2),
            (-0.0825, 0.384, -np.pi / 2), (0.0, 0.0, np.pi / 2), (0.088, 0.0, np.pi / 2)]
PANDA_FLANGE = (0.0, 0.107, 0.0)


def test_panda_fk_matches_frankas_dh_table():
    """FK of a real URDF against an independent model: Franka's DH table (flange at (0.088, 0, 0.926) at zero)."""
    panda = SHARED / "panda.urdf"
    if not panda.is_file():
        pytest.skip("../shared/robots/panda.urdf is absent: real-URDF FK checks skipped")
    tree = KinematicTree.load(panda)
    rng = np.random.default_rng(3)
    for k in range(6):
        q = np.zeros(7) if k == 0 else rng.uniform(-2.5, 2.5, 7)
        expected = np.eye(4)
        for (a, d, alpha), theta in [*zip(PANDA_DH, q), (PANDA_FLANGE, 0.0)]:
            expected = expected @ _mdh(a, d, alpha, theta)
        got = tree.fk("panda_link8", {f"panda_joint{i + 1}": float(v) for i, v in enumerate(q)})
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
        if k == 0:
            np.testing.assert_allclose(got[:3, 3], [0.088, 0.0, 0.926], rtol=0, atol=1e-12)


def test_base_frame_other_than_root():
    tree = KinematicTree.load(DEMO, base_frame="link1")
    q = {f"joint{i}": 0.3 * i for i in range(1, 7)}
    root = KinematicTree.load(DEMO)
    expected = se3.inverse(root.fk("link1", q)) @ root.fk("arm_camera_link", q)
    assert np.abs(tree.fk("arm_camera_link", q) - expected).max() < 1e-14
    with pytest.raises(RobotError, match="not below the base frame"):
        tree.chain("chest_camera_link")


def test_offsets_apply_as_documented():
    """origin ← origin·Δ and q ← q + δ, checked against a hand-built product."""
    tree = KinematicTree.load(DEMO)
    q = {f"joint{i}": 0.2 * i - 0.5 for i in range(1, 7)}
    delta = se3.xyz_rpy_to_matrix([0.01, -0.02, 0.005], [0.03, -0.01, 0.02])
    off = Offsets(origin={"arm_camera_joint": delta}, angle={"joint3": 0.05})
    t = np.eye(4)
    for j in tree.chain("arm_camera_link"):
        qq = q.get(j.name, 0.0) + (0.05 if j.name == "joint3" else 0.0)
        t = t @ j.origin @ (delta if j.name == "arm_camera_joint" else np.eye(4)) @ j.motion(qq)
    assert np.abs(tree.fk("arm_camera_link", q, off) - t).max() < 1e-14


def test_calibrated_urdf_reproduces_offsets_in_yourdfpy(tmp_path):
    tree = KinematicTree.load(DEMO)
    off = Offsets(origin={"chest_camera_joint": se3.xyz_rpy_to_matrix([0.01, 0.02, -0.01], [0.0, 0.05, 0.0])},
                  angle={"joint2": -0.03, "joint6": 0.07})
    text = tree.calibrated_urdf(off, "test")
    assert b"Apache-2.0" in text  # attribution comment kept
    out = tmp_path / "cal.urdf"
    out.write_bytes(text)
    ref = _yourdfpy(out)
    q = {f"joint{i}": 0.1 * i for i in range(1, 7)}
    ref.update_cfg(q)
    for frame in ("chest_camera_link", "arm_camera_link"):
        assert np.abs(ref.get_transform(frame, "robot_base_link") - tree.fk(frame, q, off)).max() < 1e-12


def test_joint_position_from_edge_roundtrip():
    tree = KinematicTree.load(DEMO)
    for name in ("joint1", "joint4"):
        j = tree.joints[name]
        for q in (-3.0, -0.5, 0.0, 1.2, 3.1):
            assert tree.joint_position_from_edge(j, j.origin @ j.motion(q)) == pytest.approx(q, abs=1e-12)


def test_errors(tmp_path):
    with pytest.raises(RobotError, match="does not exist"):
        KinematicTree.load(tmp_path / "nope.urdf")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'/><joint name='j' type='fixed'>")
    with pytest.raises(RobotError, match="not valid XML \\(line 1, column"):
        KinematicTree.load(bad)
    tree = KinematicTree.load(DEMO)
    with pytest.raises(RobotError, match="did you mean 'arm_camera_link'"):
        tree.check_frame("arm_camera_lnk", "cameras[1].frame")
    with pytest.raises(RobotError, match="robot.base_frame: .* no frame .nowhere."):
        KinematicTree.load(DEMO, base_frame="nowhere")


def test_add_fixed_frames_keeps_the_urdf_and_escapes_names():
    src = ROOT / "data" / "demo" / "robot.urdf"
    text = src.read_bytes()
    frames = [FixedFrame('cam "a" <1>', "link6", 'cam "a" <1>', (0.1, -0.02, 0.03), (0.1, 0.2, -0.3)),
              FixedFrame("stand--cam_joint", "robot_base_link", "stand--cam-", (1.0, 0.0, 0.5))]
    out = add_fixed_frames(text, frames, src)
    assert out.startswith(text[: text.rindex(b"</robot>")].rstrip())  # everything before is kept byte for byte
    tree = KinematicTree.from_text(out, src)
    q = dict.fromkeys(tree.actuated, 0.3)
    want = tree.fk("link6", q) @ se3.xyz_rpy_to_matrix(np.array([0.1, -0.02, 0.03]), np.array([0.1, 0.2, -0.3]))
    np.testing.assert_allclose(tree.fk('cam "a" <1>', q), want, atol=1e-12)
    np.testing.assert_allclose(tree.fk("stand--cam-", q)[:3, 3], [1.0, 0.0, 0.5], atol=1e-12)
    # calibrated_urdf edits the in-memory text (the mounts are in no file)
    offsets = Offsets({"stand--cam_joint": se3.xyz_rpy_to_matrix(np.array([0.01, 0, 0]), np.zeros(3))}, {})
    again = KinematicTree.from_text(tree.calibrated_urdf(offsets), src)
    np.testing.assert_allclose(again.fk("stand--cam-", q)[:3, 3], [1.01, 0.0, 0.5], atol=1e-12)
    with pytest.raises(RobotError, match="already has a link 'link6'"):
        add_fixed_frames(text, [FixedFrame("j", "link5", "link6")], src)


@pytest.mark.parametrize("value", ["link1", 'a"b', "it's", "both \" and '", "<&>", "tab\there\nnew\rline", ""])
def test_quoteattr_writes_what_saxutils_writes(value):
    from xml.sax.saxutils import quoteattr as reference

    from fg_calib.urdf_text import quoteattr

    assert quoteattr(value) == reference(value)
