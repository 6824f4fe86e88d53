"""Bad input through the CLI: exit 2, one `error:` line naming the problem, no traceback, no output."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from fg_calib.bags import BagWriter
from fg_calib.cli import main

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "configs" / "demo.yaml"


def _demo_config(tmp_path: Path, **changes) -> Path:
    data = yaml.safe_load(DEMO.read_text())
    data["robot"]["urdf"] = str((DEMO.parent / data["robot"]["urdf"]).resolve())
    data["bags"] = [{"path": str((DEMO.parent / "../data/demo/sim/scenes/scene_00[0-2].bag").resolve())}]
    data["output"] = {"dir": str(tmp_path / "out")}
    for key, value in changes.items():
        if callable(value):
            value(data)
        else:
            data[key] = value
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _bag(tmp_path: Path, name: str, positions=None, topic="/yolo_chest_detection") -> Path:
    path = tmp_path / name
    with BagWriter(path, "ros1") as w:
        if positions is not None:
            w.write_joint_state(1.0, [f"joint{i}" for i in range(1, 7)], np.zeros(6))
            w.write_detections(topic, 1.0, "chest_camera_link", ["apple"] * len(positions),
                               np.asarray(positions, dtype=np.float64))
    return path


def _expect_error(capsys, tmp_path, argv, *needles):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], f"{n!r} not in {lines[0]!r}"
    assert not (tmp_path / "out").exists()  # nothing half-written
    return lines[0]


def test_missing_config(capsys, tmp_path):
    _expect_error(capsys, tmp_path, ["run", str(tmp_path / "nope.yaml")], "nope.yaml", "does not exist")
    (tmp_path / "cfg.yaml").mkdir()
    _expect_error(capsys, tmp_path, ["run", str(tmp_path / "cfg.yaml")], "cfg.yaml", "is not a file")


def test_missing_urdf(capsys, tmp_path):
    cfg = _demo_config(tmp_path, robot={"urdf": "missing.urdf"})
    _expect_error(capsys, tmp_path, ["run", str(cfg)], "missing.urdf", "does not exist", "robot.urdf")


def test_missing_bag(capsys, tmp_path):
    cfg = _demo_config(tmp_path, bags=[{"path": "gone/*.bag"}])
    _expect_error(capsys, tmp_path, ["run", str(cfg)], "bags[0].path", "gone/*.bag")


def test_unknown_key(capsys, tmp_path):
    cfg = _demo_config(tmp_path, solver={"methd": "dogleg"})
    _expect_error(capsys, tmp_path, ["run", str(cfg)], "solver.methd", "did you mean 'method'")


def test_unknown_joint(capsys, tmp_path):
    cfg = _demo_config(tmp_path, parameters=[{"joints": ["joint1", "joint7"], "offset": "angle"}])
    _expect_error(capsys, tmp_path, ["run", str(cfg)], "parameters[0]", "'joint7'", "did you mean")


def test_angle_offset_on_fixed_joint(capsys, tmp_path):
    cfg = _demo_config(tmp_path, parameters=[{"joint": "chest_camera_joint", "offset": "angle"}])
    _expect_error(capsys, tmp_path, ["run", str(cfg)], "chest_camera_joint", "offset: origin")


def test_unknown_frame(capsys, tmp_path):
    cfg = _demo_config(tmp_path, cameras=[{"name": "chest", "frame": "chest_cam", "topic": "/yolo_chest_detection"},
                                          {"name": "arm", "frame": "arm_camera_link", "topic": "/yolo_arm_detection"}])
    _expect_error(capsys, tmp_path, ["run", str(cfg)], "cameras[0].frame", "'chest_cam'", "did you mean")


def test_camera_topic_absent(capsys, tmp_path):
    cfg = _demo_config(tmp_path, cameras=[{"name": "chest", "frame": "chest_camera_link", "topic": "/yolo_chest"},
                                          {"name": "arm", "frame": "arm_camera_link", "topic": "/yolo_arm_detection"}])
    line = _expect_error(capsys, tmp_path, ["run", str(cfg)], "'/yolo_chest'", "scene_000.bag")
    assert "/yolo_chest_detection" in line  # lists what the bag has


def test_empty_bag(capsys, tmp_path):
    bag = _bag(tmp_path, "empty.bag")
    cfg = _demo_config(tmp_path, bags=[{"path": str(bag)}])
    _expect_error(capsys, tmp_path, ["run", str(cfg)], "empty.bag")


def test_corrupt_bag(capsys, tmp_path):
    bag = tmp_path / "corrupt.bag"
    bag.write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)) * 4)
    cfg = _demo_config(tmp_path, bags=[{"path": str(bag)}])
    _expect_error(capsys, tmp_path, ["run", str(cfg)], "corrupt.bag")


def test_nan_detection(capsys, tmp_path):
    bag = _bag(tmp_path, "nan.bag", [[0.5, 0.0, 0.1], [np.nan, 0.1, 0.2]])
    cfg = _demo_config(tmp_path, bags=[{"path": str(bag)}],
                       cameras=[{"name": "chest", "frame": "chest_camera_link", "topic": "/yolo_chest_detection"},
                                {"name": "arm", "frame": "arm_camera_link", "topic": "/yolo_chest_detection"}])
    _expect_error(capsys, tmp_path, ["run", str(cfg)], "nan.bag", "/yolo_chest_detection")


def test_no_object_seen_by_two_cameras(capsys, tmp_path):
    cfg = _demo_config(tmp_path, association={"gate": 1e-6})
    _expect_error(capsys, tmp_path, ["run", str(cfg)], "no object was seen by two cameras", "association.gate")


def test_no_object_left_after_sync_names_the_reason(capsys, tmp_path):
    """Detections stamped where no joint state is near: the error says that is where they went."""
    cfg = _demo_config(tmp_path, kinematics={"sync_tolerance": 1e-9})
    _expect_error(capsys, tmp_path, ["run", str(cfg)], "no object was seen by two cameras",
                  "dropped: ", "no joint state within 1e-09 s")


def test_output_dir_holding_an_input(capsys, tmp_path):
    cfg = _demo_config(tmp_path)
    data = yaml.safe_load(cfg.read_text())
    data["output"] = {"dir": str(tmp_path)}  # the config itself lives there
    cfg.write_text(yaml.safe_dump(data))
    code = main(["run", str(cfg), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith("error: ") and "overwrite" in err
    assert cfg.is_file()


def test_inspect_bad_config_and_result_dir(capsys, tmp_path):
    _expect_error(capsys, tmp_path, ["inspect", str(tmp_path / "nothing.yaml")], "does not exist")
    (tmp_path / "emptydir").mkdir()
    _expect_error(capsys, tmp_path, ["inspect", str(tmp_path / "emptydir")], "no calibration.yaml")


@pytest.mark.parametrize("bad", ["robot: [", "just a string",
                                 "robot: {urdf: x}\nbags: []\ncameras: []\nparameters: []"])
def test_malformed_config(capsys, tmp_path, bad):
    path = tmp_path / "bad.yaml"
    path.write_text(bad)
    _expect_error(capsys, tmp_path, ["run", str(path)], "bad.yaml")


@pytest.mark.parametrize("change, needle", [
    (lambda d: d["association"].update(min_detections=-1), "association.min_detections: must be > 0"),
    (lambda d: d["priors"].update(bound_translation=-0.01), "priors.bound_translation: must be > 0"),
    (lambda d: d["priors"].update(bound_rotation=0), "priors.bound_rotation: must be > 0"),
    (lambda d: d["bags"][0].update(scene_gap=-1), "bags[0].scene_gap: must be > 0"),
    (lambda d: d["objects"]["classes"]["apple"].update(radius=-0.1), "objects.classes.apple.radius: must be >= 0"),
    (lambda d: d["objects"]["classes"]["apple"].update(sigma=-0.1), "objects.classes.apple.sigma: must be > 0"),
    (lambda d: d["objects"].update(surface_offset=-0.1), "objects.surface_offset: must be >= 0"),
    (lambda d: d["solver"].update(relative_tolerance=-1), "solver.relative_tolerance: must be >= 0"),
    (lambda d: d["solver"].update(step_tolerance=-1), "solver.step_tolerance: must be >= 0"),
    (lambda d: d.update(output={"dir": 5}), "output.dir: expected a path, got 5"),
    (lambda d: d.update(parameters=[{"joints": ["joint1", "joint1"], "offset": "angle"}]),
     "parameters[0].joints: joint 'joint1' is listed twice"),
])
def test_bad_values_are_named(capsys, tmp_path, change, needle):
    _expect_error(capsys, tmp_path, ["run", str(_demo_config(tmp_path, _=change))], needle)


def test_bag_named_twice(capsys, tmp_path):
    bags = DEMO.parent / "../data/demo/sim/scenes"
    cfg = _demo_config(tmp_path, bags=[{"path": str((bags / "scene_000.bag").resolve())},
                                       {"path": str(bags.resolve() / "scene_00[0-1].bag")}])
    _expect_error(capsys, tmp_path, ["run", str(cfg)], "bags[1].path", "scene_000.bag", "already named by bags[0]")


def test_bad_urdfs(capsys, tmp_path):
    _expect_error(capsys, tmp_path, ["run", str(_demo_config(tmp_path, robot={"urdf": str(tmp_path)}))],
                  "is a folder, not a file")
    (tmp_path / "text.urdf").write_text("not xml at all")  # yourdfpy logs to stderr too: only our line may show
    _expect_error(capsys, tmp_path, ["run", str(_demo_config(tmp_path, robot={"urdf": "text.urdf"}))],
                  "text.urdf", "not valid XML (line 1, column 1)")
    (tmp_path / "launch.urdf").write_text("<launch><node pkg='x'/></launch>")
    _expect_error(capsys, tmp_path, ["run", str(_demo_config(tmp_path, robot={"urdf": "launch.urdf"}))],
                  "launch.urdf", "<launch>, not <robot>")
    urdf = (ROOT / "data" / "demo" / "robot.urdf").read_text().replace('<parent link="link5"/>',
                                                                      '<parent link="link9"/>')
    (tmp_path / "dangling.urdf").write_text(urdf)
    _expect_error(capsys, tmp_path, ["run", str(_demo_config(tmp_path, robot={"urdf": "dangling.urdf"}))],
                  "joint 'joint5'", "'link9'", "not a <link>")


def test_output_folder_that_is_not_a_result(capsys, tmp_path):
    cfg = _demo_config(tmp_path)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    _expect_error(capsys, tmp_path, ["run", str(cfg), "--quiet", "--out", str(mine)], "mine", "'notes.txt'",
                  "not an fg_calib result")
    assert [p.name for p in mine.iterdir()] == ["notes.txt"] and (mine / "notes.txt").read_text() == "keep me"
    afile = tmp_path / "afile.txt"
    afile.write_text("keep me too")
    _expect_error(capsys, tmp_path, ["experiment", "groups", str(cfg), "--out", str(afile)], "is an existing file")
    assert afile.read_text() == "keep me too"
    assert not list(tmp_path.glob(".*.tmp-*")) and not list(tmp_path.glob(".*.old-*"))


def test_damaged_result_dir(capsys, tmp_path):
    res = tmp_path / "res"
    res.mkdir()
    (res / "calibration.yaml").write_text("parameters: 5\n")
    _expect_error(capsys, tmp_path, ["inspect", str(res)], "'robot' is missing or not a mapping")
    (res / "calibration.yaml").write_text("robot: {name: r}\nparameters:\n  chest_camera_joint:\n"
                                          "    kind: origin\n    free: [x]\n")  # cut short
    _expect_error(capsys, tmp_path, ["inspect", str(res)], "incomplete or damaged", "rerun 'fgcalib run'")


def _scenario(tmp_path: Path, **changes) -> Path:
    data = yaml.safe_load((ROOT / "data" / "demo" / "scenario.yaml").read_text())
    data["robot"]["urdf"] = str(ROOT / "data" / "demo" / "robot.urdf")
    data["scenes"]["sample"]["count"] = 1
    data.update(changes)
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_bad_scenarios(capsys, tmp_path):
    _expect_error(capsys, tmp_path, ["simulate", str(_scenario(tmp_path, seed=-5))], "seed: expected an integer >= 0")
    sc = _scenario(tmp_path)
    data = yaml.safe_load(sc.read_text())
    data["cameras"][0]["topic"] = "/joint_states"
    sc.write_text(yaml.safe_dump(data))
    _expect_error(capsys, tmp_path, ["simulate", str(sc)], "cameras[0].topic", "/joint_states")
    data["scenes"]["sample"]["count"] = "two"
    sc.write_text(yaml.safe_dump(data))
    _expect_error(capsys, tmp_path, ["simulate", str(sc)], "scenes.sample.count: expected an integer")


def test_simulate_into_an_unwritable_place(capsys, tmp_path):
    _expect_error(capsys, tmp_path, ["simulate", str(_scenario(tmp_path)), "--out", "/proc/fg_calib_out"],
                  "cannot create the output folder /proc/fg_calib_out")
