"""Poisoned numbers and misleading messages (issue 11): each repro on a copy of data/demo/sim.

NaN/inf/absurd numbers in a URDF, a link with two parent joints, URDF encodings, unusable joint states,
a NaN estimate in a ``--from`` result, bags that are not regular files, bounds that pin the solution,
a poor fit, and data with fewer residuals than unknowns: each gets the real cause named (exit 2), or a
warning when the run is valid but its result is not to be trusted.
"""

from __future__ import annotations

import codecs
import os
import shutil
import signal
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from fg_calib import config as config_module
from fg_calib.bags import BagError, BagWriter, DetectionArray, JointState, TfEdge, bag_info, read_bag
from fg_calib.cli import main
from fg_calib.observations import JOINT_LIMIT, load_dataset
from fg_calib.robot import URDF_LIMIT, KinematicTree, Offsets, RobotError

ROOT = Path(__file__).resolve().parents[1]
SIM = ROOT / "data" / "demo" / "sim"
DEMO_URDF = ROOT / "data" / "demo" / "robot.urdf"
DETECTION_TOPICS = ["/yolo_chest_detection", "/yolo_arm_detection"]
JOINT3_ORIGIN = '<origin xyz="0.03 -0.0115 0.264" rpy="0.0 0.0 0.0"/>'


def _demo(tmp_path: Path, bags: int = 3, **changes) -> Path:
    """data/demo/sim with its first ``bags`` scenes copied to ``tmp_path``; its config.yaml (top-level
    sections replaced by ``changes``) names only those. Returns the config's path."""
    (tmp_path / "scenes").mkdir(parents=True)
    shutil.copy(SIM / "nominal.urdf", tmp_path / "nominal.urdf")
    cfg = yaml.safe_load((SIM / "config.yaml").read_text())
    cfg["bags"] = cfg["bags"][:bags]
    for b in cfg["bags"]:
        shutil.copy(SIM / b["path"], tmp_path / b["path"])
    cfg.update(changes)
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


def _edit_urdf(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))


JointEdit = Callable[[int, tuple[str, ...], np.ndarray], np.ndarray]


def _rewrite_bag(src: Path, dst: Path, positions: JointEdit | None = None,
                 detections: Callable[[DetectionArray], list[int]] | None = None) -> None:
    """``src`` as a ROS1 bag at ``dst`` with the i-th joint state's positions replaced by
    ``positions(i, names, q)`` and each detection message cut to the indices ``detections`` picks."""
    i = 0
    with BagWriter(dst, "ros1") as w:
        for rec in read_bag(src, joint_topic="/joint_states", tf=True, detection_topics=DETECTION_TOPICS):
            if isinstance(rec, JointState):
                q = rec.positions.copy() if positions is None else positions(i, rec.names, rec.positions.copy())
                w.write_joint_state(rec.stamp, rec.names, q)
                i += 1
            elif isinstance(rec, TfEdge):
                w.write_tf(rec.stamp, [(rec.parent, rec.child, rec.transform)], rec.static)
            else:
                keep = list(range(len(rec.labels))) if detections is None else detections(rec)
                if keep:
                    assert rec.frame is not None
                    w.write_detections(rec.topic, rec.stamp, rec.frame, [rec.labels[k] for k in keep],
                                       rec.positions[keep], rec.scores[keep])


def _replace_bag(bag: Path, **kwargs) -> None:
    tmp = bag.with_name("rewritten.bag")
    _rewrite_bag(bag, tmp, **kwargs)
    tmp.replace(bag)


def _error(capsys, argv: list[str], *needles: str) -> str:
    """Run the CLI; expect exit 2 and one ``error:`` line holding every needle."""
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    for n in needles:
        assert n in lines[0], f"{n!r} not in {lines[0]!r}"
    return lines[0]


@contextmanager
def _deadline(seconds: int) -> Iterator[None]:
    """Fail instead of hanging (reading a FIFO blocks until a writer comes)."""
    def hang(*_: object) -> None:
        raise TimeoutError(f"still blocked after {seconds} s")

    old = signal.signal(signal.SIGALRM, hang)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


# -- URDF numbers --------------------------------------------------------------------------------

@pytest.mark.parametrize(("old", "new", "needles"), [
    (JOINT3_ORIGIN, JOINT3_ORIGIN.replace('xyz="0.03', 'xyz="nan'), ("x = nan", "not a finite number")),
    (JOINT3_ORIGIN, JOINT3_ORIGIN.replace('xyz="0.03', 'xyz="inf'), ("x = inf", "not a finite number")),
    (JOINT3_ORIGIN, JOINT3_ORIGIN.replace('xyz="0.03', 'xyz="1e308'), ("x = 1e308", f"±{URDF_LIMIT:g} m")),
    (JOINT3_ORIGIN, JOINT3_ORIGIN.replace('xyz="0.03 -0.0115 0.264"', 'xyz="0.03 -2000 0.264"'), ("y = -2000",)),
    (JOINT3_ORIGIN, JOINT3_ORIGIN.replace('rpy="0.0 0.0 0.0"', 'rpy="0.0 -inf 0.0"'), ("<origin rpy=", "pitch = -inf")),
    (JOINT3_ORIGIN, JOINT3_ORIGIN.replace('xyz="0.03 -0.0115 0.264"', 'xyz="0.03 0.264"'), ("expected 3 numbers",)),
])
def test_urdf_origin_numbers_are_checked_at_load(tmp_path, old, new, needles):
    urdf = tmp_path / "robot.urdf"
    shutil.copy(SIM / "nominal.urdf", urdf)
    _edit_urdf(urdf, old, new)
    with pytest.raises(RobotError) as info:
        KinematicTree.load(urdf)
    assert info.value.joint == "joint3"
    assert "joint 'joint3' <origin" in str(info.value)
    for n in needles:
        assert n in str(info.value)


def test_urdf_axis_limit_and_mimic_numbers(tmp_path):
    base = (SIM / "nominal.urdf").read_bytes()
    joint1_axis = b'<origin xyz="0.0 0.0 0.126" rpy="0.0 0.0 0.0"/>\n    <axis xyz="0 0 1"/>'
    cases = [(b'<axis xyz="0 0 1"/>', b'<axis xyz="0 0 nan"/>', "<axis xyz="),
             (b'lower="-1.5707963267948966"', b'lower="nan"', "<limit lower="),
             (b'velocity="6.5"', b'velocity="inf"', "<limit velocity="),
             (b'<axis xyz="0 0 1"/>', b'<axis xyz="0 0 1e300"/>', "beyond")]
    assert joint1_axis in base
    for old, new, needle in cases:
        with pytest.raises(RobotError, match="joint 'joint1'") as info:
            KinematicTree.from_text(base.replace(old, new, 1), tmp_path / "r.urdf")
        assert needle in str(info.value)
    mimic = base.replace(b"</robot>", b'<link name="finger"/><joint name="grip" type="revolute">'
                         b'<parent link="end_link"/><child link="finger"/><axis xyz="0 0 1"/>'
                         b'<mimic joint="joint6" multiplier="nan"/>'
                         b'<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>')
    with pytest.raises(RobotError, match="joint 'grip' <mimic multiplier=\"nan\">"):
        KinematicTree.from_text(mimic, tmp_path / "r.urdf")


def _nan_urdf(folder: Path) -> None:
    _edit_urdf(folder / "nominal.urdf", JOINT3_ORIGIN, JOINT3_ORIGIN.replace('xyz="0.03', 'xyz="nan'))


def test_nan_urdf_is_named_by_run_and_inspect(capsys, tmp_path):
    """Before: 'no object was seen by two cameras ... raise association.gate' (run), and inspect listed
    the edge as consistent, 0.00 mm."""
    cfg = _demo(tmp_path)
    _nan_urdf(tmp_path)
    for argv in (["run", str(cfg)], ["inspect", str(cfg), "--strict"]):
        line = _error(capsys, argv, "nominal.urdf", "joint 'joint3'", 'xyz="nan', "not a finite number")
        assert "association" not in line
    assert not (tmp_path / "out").exists()


def test_nan_urdf_is_named_by_recalibrate(capsys, tmp_path, earlier_result):
    cfg = _demo(tmp_path)
    _nan_urdf(tmp_path)
    _error(capsys, ["recalibrate", str(cfg), "--from", str(earlier_result), "--free", "chest_camera_joint",
                    "--out", str(tmp_path / "again")], "joint 'joint3'", "not a finite number")


def test_nan_urdf_is_named_by_simulate(capsys, tmp_path):
    urdf = tmp_path / "robot.urdf"
    shutil.copy(DEMO_URDF, urdf)
    _edit_urdf(urdf, JOINT3_ORIGIN, JOINT3_ORIGIN.replace('xyz="0.03', 'xyz="1e308'))
    data = yaml.safe_load((ROOT / "data" / "demo" / "scenario.yaml").read_text())
    data["robot"]["urdf"] = str(urdf)
    scen = tmp_path / "scenario.yaml"
    scen.write_text(yaml.safe_dump(data, sort_keys=False))
    _error(capsys, ["simulate", str(scen), "--out", str(tmp_path / "sim")], "joint 'joint3'", "beyond ±1000 m")
    assert not (tmp_path / "sim").exists()


def test_inspect_reports_a_nan_deviation_as_one(tmp_path):
    """A NaN deviation stays NaN (max() kept the earlier 0.0): never 'consistent, 0.00 mm'."""
    from fg_calib.inspect import EdgeCheck, tf_consistency

    bag = tmp_path / "tf.bag"
    tree = KinematicTree.load(SIM / "nominal.urdf")
    with BagWriter(bag, "ros1") as w:
        w.write_tf(1.0, [("link3", "link4", tree.joints["joint3"].origin)], static=False)
    nan_tree = KinematicTree({**tree.joints, "joint3": replace(tree.joints["joint3"], origin=np.full((4, 4), np.nan))},
                             tree.root, None, None)
    (check,) = [c for c in tf_consistency(nan_tree, bag, None, 0.05) if c.joint == "joint3"]
    assert np.isnan(check.max_translation) and not check.consistent
    assert not EdgeCheck("a", "b", "j", False, 1, float("nan"), 0.0, "fixed").consistent


# -- URDF structure and encoding -------------------------------------------------------------------

def test_link_with_two_parent_joints(capsys, tmp_path):
    """Before: accepted (the second joint silently replaced the first as link4's parent)."""
    cfg = _demo(tmp_path)
    _edit_urdf(tmp_path / "nominal.urdf", "</robot>",
               '<joint name="extra" type="fixed"><parent link="link1"/><child link="link4"/></joint>\n</robot>')
    _error(capsys, ["run", str(cfg)], "link 'link4' is the child of two joints, 'joint3' and 'extra'")


def test_two_joints_with_one_name(tmp_path):
    text = (SIM / "nominal.urdf").read_text().replace(
        "</robot>", '<link name="x"/><joint name="joint3" type="fixed"><parent link="end_link"/>'
                    '<child link="x"/></joint></robot>')
    with pytest.raises(RobotError, match="two joints are named 'joint3'"):
        KinematicTree.from_text(text.encode(), tmp_path / "r.urdf")


def _utf16(text: str) -> bytes:
    return text.replace('<?xml version="1.0"?>', '<?xml version="1.0" encoding="utf-16"?>').encode("utf-16")


def test_urdf_encodings(tmp_path):
    """UTF-8 with or without a BOM, UTF-16 with a BOM and a declared 8-bit encoding load the same robot
    and export the same UTF-8 calibrated URDF (but for its declaration); anything else is refused when loading."""
    text = (SIM / "nominal.urdf").read_text().replace("Derived from", "Derived (é) from")
    path = tmp_path / "r.urdf"
    plain = KinematicTree.from_text(text.encode(), path)
    offsets = Offsets({"chest_camera_joint": np.eye(4)}, {"joint2": 0.01})
    expected = plain.calibrated_urdf(offsets)
    latin = text.replace('<?xml version="1.0"?>', '<?xml version="1.0" encoding="ISO-8859-1"?>').encode("latin-1")
    for raw in (codecs.BOM_UTF8 + text.encode(), _utf16(text), latin):
        tree = KinematicTree.from_text(raw, path)
        assert tree.source is not None and tree.source.decode("utf-8")
        assert tree.joints.keys() == plain.joints.keys()
        # the same text after the XML declaration (which says utf-8 when the source was re-encoded)
        assert tree.calibrated_urdf(offsets).split(b"?>", 1)[1] == expected.split(b"?>", 1)[1]
        assert KinematicTree.from_text(tree.source, path).joints.keys() == plain.joints.keys()
    assert plain.source == text.encode()  # UTF-8 is kept byte for byte
    refused = [(text.encode("utf-16")[2:], "NUL bytes"), (text.encode("latin-1"), "is not UTF-8 text"),
               (text.encode("utf-32"), "UTF-32"),
               (text.replace('<?xml version="1.0"?>', '<?xml version="1.0" encoding="utf-16"?>').encode(),
                "no byte-order mark"),
               (text.replace('<?xml version="1.0"?>', '<?xml version="1.0" encoding="klingon"?>').encode(),
                "unknown encoding 'klingon'")]
    for raw, needle in refused:
        with pytest.raises(RobotError, match=needle):
            KinematicTree.from_text(raw, path)


def test_utf16_urdf_runs_and_exports(capsys, tmp_path):
    """Before: the whole solve ran, then writing calibrated.urdf crashed (UnicodeDecodeError, exit 1)."""
    cfg = _demo(tmp_path)
    urdf = tmp_path / "nominal.urdf"
    urdf.write_bytes(_utf16(urdf.read_text()))
    assert main(["run", str(cfg), "--quiet", "--no-report"]) == 0, capsys.readouterr().err
    out = (tmp_path / "out" / "calibrated.urdf").read_bytes()
    assert out.startswith(b'<?xml version="1.0" encoding="utf-8"?>')
    assert KinematicTree.from_text(out, tmp_path / "c.urdf").joints.keys() == KinematicTree.load(urdf).joints.keys()


# -- joint states ----------------------------------------------------------------------------------

def _joint3(value: float, every: int = 1) -> JointEdit:
    def edit(i: int, names: tuple[str, ...], q: np.ndarray) -> np.ndarray:
        if i % every == 0:
            q[names.index("joint3")] = value
        return q
    return edit


@pytest.mark.parametrize(("value", "needle"), [(np.nan, "NaN or infinite"), (np.inf, "NaN or infinite"),
                                               (1e308, f"beyond ±{JOINT_LIMIT:g} rad or m")])
def test_joint_with_no_usable_sample_is_named(capsys, tmp_path, value, needle):
    """Before: NaN → 'arm: no joint state within 0.05 s' and 'no object was seen by two cameras';
    1e308 → 'internal error: ValueError: math domain error', exit 1."""
    cfg = _demo(tmp_path)
    bag = tmp_path / "scenes" / "scene_001.bag"
    _replace_bag(bag, positions=_joint3(value))
    n = bag_info(bag).topics["/joint_states"].count
    _error(capsys, ["run", str(cfg)], "scene_001.bag", f"joint joint3's /joint_states positions are {needle} in all "
           f"{n} samples of this bag")


def test_unusable_joint_samples_are_dropped_and_counted(tmp_path):
    """Some NaN and some absurd samples: left out (counted per reason), the rest of the bag is used."""
    cfg_path = _demo(tmp_path, bags=1)
    bag = tmp_path / "scenes" / "scene_000.bag"
    n = bag_info(bag).topics["/joint_states"].count

    def edit(i: int, names: tuple[str, ...], q: np.ndarray) -> np.ndarray:
        q[names.index("joint3")] = np.nan if i % 10 == 0 else 1e308 if i % 10 == 1 else q[names.index("joint3")]
        return q

    cfg = config_module.load(cfg_path)
    tree = KinematicTree.load(cfg.robot.urdf, cfg.robot.base_frame)
    clean = load_dataset(cfg, tree)
    _replace_bag(bag, positions=edit)
    data = load_dataset(cfg, tree)
    assert data.dropped["joint3: /joint_states samples with a position NaN or infinite"] == len(range(0, n, 10))
    assert data.dropped[f"joint3: /joint_states samples with a position beyond ±{JOINT_LIMIT:g} rad or m"] == \
        len(range(1, n, 10))
    assert len(data.views) > 0.8 * len(clean.views)
    assert all(np.isfinite(v.q).all() and (np.abs(v.q) < 10).all() for v in data.views)


# -- an earlier result with a NaN estimate ---------------------------------------------------------

@pytest.fixture(scope="module")
def earlier_result(tmp_path_factory) -> Path:
    """A run of the 3-bag demo (its calibration.yaml is edited by copies)."""
    folder = tmp_path_factory.mktemp("earlier")
    cfg = _demo(folder)
    assert main(["run", str(cfg), "--quiet", "--no-report"]) == 0
    doc = yaml.safe_load((folder / "out" / "calibration.yaml").read_text())
    assert "warnings" not in doc  # a sound run: the file's layout is unchanged
    return folder / "out"


def _poisoned_copy(tmp_path: Path, earlier: Path, edit: Callable[[dict], None]) -> Path:
    out = tmp_path / "earlier"
    shutil.copytree(earlier, out)
    doc = yaml.safe_load((out / "calibration.yaml").read_text())
    edit(doc)
    (out / "calibration.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    return out


def test_nan_estimate_in_from_result(capsys, tmp_path, earlier_result):
    """Before: 'no object was seen by two cameras ... under the earlier calibration ... raise association.gate'."""
    cfg = _demo(tmp_path / "data")

    def angle(doc: dict) -> None:
        doc["parameters"]["joint2"]["estimate"] = float("nan")

    def origin(doc: dict) -> None:
        doc["parameters"]["arm_camera_joint"]["estimate"]["yaw"] = float("inf")

    for edit, needle in ((angle, "parameters.joint2.estimate is nan"),
                         (origin, "parameters.arm_camera_joint.estimate.yaw is inf")):
        parent = _poisoned_copy(tmp_path / edit.__name__, earlier_result, edit)
        line = _error(capsys, ["recalibrate", str(cfg), "--from", str(parent), "--free", "chest_camera_joint",
                               "--out", str(tmp_path / "again")], needle, "not a finite number")
        assert "association" not in line


def test_nan_covariance_in_from_result(capsys, tmp_path, earlier_result):
    cfg = _demo(tmp_path / "data")

    def edit(doc: dict) -> None:
        doc["covariance"]["matrix"][3][3] = float("nan")

    parent = _poisoned_copy(tmp_path, earlier_result, edit)
    _error(capsys, ["recalibrate", str(cfg), "--from", str(parent), "--free", "chest_camera_joint",
                    "--keep-covariance", "--out", str(tmp_path / "again")], "covariance row joint1.angle",
           "not finite")


# -- bags that are not regular files ---------------------------------------------------------------

def _glob_config(tmp_path: Path) -> Path:
    cfg = _demo(tmp_path)
    data = yaml.safe_load(cfg.read_text())
    data["bags"] = [{"path": "scenes/*.bag", "scene_gap": 1.0}]
    cfg.write_text(yaml.safe_dump(data, sort_keys=False))
    return cfg


@pytest.mark.parametrize(("make", "needle"), [
    (lambda p: os.symlink(p.name, p), "a symbolic link that leads nowhere (dangling or a loop)"),
    (lambda p: os.symlink("gone.bag", p), "a symbolic link that leads nowhere"),
    (lambda p: os.mkfifo(p), "a FIFO (named pipe)"),
])
def test_glob_matched_bag_that_is_no_regular_file(capsys, tmp_path, make, needle):
    """Before: a symlink loop was skipped silently, a FIFO hung the run forever."""
    cfg = _glob_config(tmp_path)
    make(tmp_path / "scenes" / "x.bag")
    with _deadline(30):
        _error(capsys, ["run", str(cfg)], "bags[0].path", "x.bag", needle, "regular file")


def test_reader_refuses_special_files(tmp_path):
    fifo = tmp_path / "x.bag"
    os.mkfifo(fifo)
    folder = tmp_path / "ros2"
    folder.mkdir()
    (folder / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    os.mkfifo(folder / "ros2_0.mcap")
    with _deadline(30):
        with pytest.raises(BagError, match="FIFO"):
            bag_info(fifo)
        with pytest.raises(BagError, match="FIFO"):
            list(read_bag(fifo, joint_topic=None, tf=True, detection_topics=[]))
        with pytest.raises(BagError, match="its ros2_0.mcap is a FIFO"):
            bag_info(folder)


# -- warnings --------------------------------------------------------------------------------------

def test_bound_that_pins_the_solution_warns(capsys, tmp_path):
    """Before: exit 0, 1 iteration, every estimate 0, variance factor 20.7, 126 of 160 views down-weighted,
    and no warning."""
    cfg = _demo(tmp_path, priors={"bound_translation": 1.0e-6})
    assert main(["run", str(cfg), "--no-report"]) == 0
    err = capsys.readouterr().err
    doc = yaml.safe_load((tmp_path / "out" / "calibration.yaml").read_text())
    warnings = doc["warnings"]
    assert len(warnings) == 3, warnings
    assert "the bound pins 6 axes (priors.bound_translation = 1e-06 m" in warnings[0]
    assert "chest_camera_joint.x" in warnings[0] and warnings[0].endswith("raise priors.bound_translation")
    assert warnings[1].startswith("variance factor ") and "(above 3)" in warnings[1]
    assert warnings[2].startswith("the robust kernel down-weighted ") and "more than 25%" in warnings[2]
    assert list(doc)[:3] == ["fg_calib_version", "verdict", "warnings"]
    for w in warnings:
        assert f"warning: {w[:60]}" in err.replace("\n", " ")
    assert main(["inspect", str(tmp_path / "out")]) == 0
    assert "warning: the bound pins 6 axes" in capsys.readouterr().err


def test_overstated_noise_warns(capsys, tmp_path):
    cfg = _demo(tmp_path, noise={"model": "stereo", "sigma_lateral": 0.03, "range_a": 0.02, "range_b": 0.04,
                                 "view_sigma": 0.02})
    assert main(["run", str(cfg), "--quiet", "--no-report"]) == 0
    (warning,) = yaml.safe_load((tmp_path / "out" / "calibration.yaml").read_text())["warnings"]
    assert warning.startswith("variance factor ") and "(below 0.3)" in warning and "noise.*" in warning


def test_estimate_at_its_bound_warns(tmp_path):
    """|estimate| ≥ 0.99 × bound on a free axis (the barrier holds it) warns; a sound run does not."""
    import gtsam

    from fg_calib import analysis, pipeline

    cfg = config_module.load(_demo(tmp_path))
    run = pipeline.calibrate(pipeline.prepare(cfg))
    assert analysis.run_warnings(run.problem, run.solution.values, run.posterior, "huber", 2.8) == []
    spec = next(s for s in run.problem.specs if s.joint == "joint1")
    values = gtsam.Values(run.solution.values)
    values.update(spec.key, np.array([-0.995 * spec.bound[0]]))
    (warning,) = analysis.bound_warnings(run.problem, values, run.posterior)
    assert warning.startswith("the bound pins 1 axis (priors.bound_rotation = 0.393 rad")
    assert "joint1.angle (estimate -0.391" in warning and warning.endswith("raise priors.bound_rotation")


# -- no redundancy ---------------------------------------------------------------------------------

def test_fewer_residuals_than_unknowns(capsys, tmp_path):
    """Before: exit 0 with 'variance factor nan', 'nan σ' and dof −12 in calibration.yaml."""
    cfg = _demo(tmp_path, bags=1)
    _replace_bag(tmp_path / "scenes" / "scene_000.bag",
                 detections=lambda rec: [i for i, lab in enumerate(rec.labels) if lab == "apple"][:1])
    line = _error(capsys, ["run", str(cfg)], "observations (", "residuals) for ", "unknowns (",
                  "landmark", "x 3 + 15 calibration axes", "fewer residuals than unknowns",
                  "record more scenes, or more objects seen by both cameras")
    n = int(line.split("error: ")[1].split()[0])
    assert f"({3 * n} residuals)" in line
    assert not (tmp_path / "out").exists()
    code = main(["inspect", str(cfg), "--strict"])
    assert code == 2 and "fewer residuals than unknowns" in capsys.readouterr().err
