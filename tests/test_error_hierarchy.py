"""One error hierarchy: every layer's error is an InputError (the CLI's exit 2), importable where it
always was, and says where the problem is (file, key, topic, frame, joint) without changing its text."""

from __future__ import annotations

import importlib
import pickle
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import pytest
import yaml

from fg_calib import config, errors, schema
from fg_calib.bags import read_bag
from fg_calib.cli import main
from fg_calib.robot import KinematicTree

ROOT = Path(__file__).resolve().parents[1]
DEMO_URDF = ROOT / "data" / "demo" / "robot.urdf"
DEMO_BAG = ROOT / "data" / "demo" / "sim" / "scenes" / "scene_000.bag"

LAYERS = [("fg_calib.config", "ConfigError"), ("fg_calib.robot", "RobotError"), ("fg_calib.bags", "BagError"),
          ("fg_calib.observations", "DataError"), ("fg_calib.graph.params", "ParameterError"),
          ("fg_calib.solve", "SolveError"), ("fg_calib.export", "OutputError"), ("fg_calib.sim", "SimError"),
          ("fg_calib.recalibrate", "RecalibrationError"), ("fg_calib.experiment", "ExperimentError"),
          ("fg_calib.inspect", "InspectError")]


@pytest.mark.parametrize("module, name", LAYERS)
def test_every_layer_error_is_an_input_error(module, name):
    cls = getattr(importlib.import_module(module), name)
    assert cls is getattr(errors, name)
    assert issubclass(cls, errors.InputError) and issubclass(cls, errors.FgCalibError)


def test_prior_error_is_internal():
    from fg_calib.graph.priors import PriorError

    assert issubclass(PriorError, errors.FgCalibError) and not issubclass(PriorError, errors.InputError)


def test_the_cli_treats_any_input_error_as_bad_input(capsys, monkeypatch):
    class NewLayerError(errors.InputError):
        pass

    def load(path):
        raise NewLayerError(f"{path}: something the user can fix", file=path)

    monkeypatch.setattr(config, "load", load)
    assert main(["run", "any.yaml"]) == 2
    assert capsys.readouterr().err.strip() == "error: any.yaml: something the user can fix"


def _config(tmp_path: Path, **changes) -> Path:
    data = {"robot": {"urdf": str(DEMO_URDF)}, "bags": [{"path": "x.bag"}],
            "cameras": [{"name": "chest", "frame": "chest_camera_link", "topic": "/a"},
                        {"name": "arm", "frame": "arm_camera_link", "topic": "/b"}],
            "parameters": [{"joint": "chest_camera_joint", "offset": "origin"}], **changes}
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_config_errors_name_file_and_key(tmp_path):
    path = _config(tmp_path, noise={"sigma": -1.0})
    with pytest.raises(config.ConfigError) as info:
        config.load(path)
    err = info.value
    assert str(err) == f"{path}: noise.sigma: must be > 0, got -1.0"
    assert (err.file, err.key, err.detail) == (str(path), "noise.sigma", "noise.sigma: must be > 0, got -1.0")
    # a union's message joins its alternatives' reasons, without their key paths
    with pytest.raises(config.ConfigError) as info:
        config.load(_config(tmp_path, objects={"surface_offset": "guess"}))
    assert str(info.value) == (f"{path}: objects.surface_offset: expected a number, got 'guess' or 'guess' is not "
                               "one of estimate")
    with pytest.raises(config.ConfigError) as info:
        config.load(_config(tmp_path, parameters=[{"joints": ["joint1", "joint1"], "offset": "angle"}]))
    assert (info.value.key, info.value.joint) == ("parameters[0].joints", "joint1")
    with pytest.raises(config.ConfigError) as info:
        config.load(tmp_path / "none.yaml")
    assert info.value.file == str(tmp_path / "none.yaml") and info.value.key is None


def test_robot_errors_name_the_joint_or_frame():
    tree = KinematicTree.load(DEMO_URDF)
    with pytest.raises(errors.RobotError) as info:
        tree.joint("joint_2", "parameters[3]")
    err = info.value
    assert str(err) == f"parameters[3]: the URDF {DEMO_URDF} has no joint 'joint_2' (did you mean 'joint2'?)"
    assert (err.key, err.joint, err.frame, err.file) == ("parameters[3]", "joint_2", None, str(DEMO_URDF))
    with pytest.raises(errors.RobotError) as info:
        tree.check_frame("chest_cam", "cameras[0].frame")
    assert (info.value.key, info.value.frame) == ("cameras[0].frame", "chest_cam")


def test_bag_errors_name_file_and_topic():
    with pytest.raises(errors.BagError) as info:
        list(read_bag(DEMO_BAG, joint_topic="/joint_states", tf=False, detection_topics=["/nope"]))
    assert (info.value.file, info.value.topic) == (str(DEMO_BAG), "/nope")


def _scenario(tmp_path: Path, **changes) -> Path:
    data = yaml.safe_load((ROOT / "data" / "demo" / "scenario.yaml").read_text())
    data["robot"]["urdf"] = str(DEMO_URDF)
    data.update(changes)
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_scenario_errors_keep_the_key_and_say_scenario(tmp_path):
    from fg_calib import sim

    path = _scenario(tmp_path, seed=-5)
    with pytest.raises(sim.SimError) as info:
        sim.load_scenario(path)
    err = info.value
    assert str(err) == f"{path}: seed: expected an integer >= 0, got -5"
    assert (err.file, err.key, err.detail) == (str(path), "seed", "seed: expected an integer >= 0, got -5")
    # the robot layer names the file kind itself: no message is patched afterwards
    path = _scenario(tmp_path, robot={"urdf": str(tmp_path / "missing.urdf")})
    with pytest.raises(sim.SimError) as info:
        sim.simulate(path, tmp_path / "out")
    assert str(info.value) == (f"{path}: robot: URDF {tmp_path / 'missing.urdf'} does not exist: fix robot.urdf "
                               "in the scenario")
    assert info.value.key == "robot"


def test_fields_survive_pickling():
    err = errors.SimError.in_file("s.yaml", errors.SchemaError("cameras[0].frame", "no such frame", frame="x"))
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is errors.SimError and str(back) == str(err) == "s.yaml: cameras[0].frame: no such frame"
    assert back.where == err.where == {"file": "s.yaml", "key": "cameras[0].frame", "frame": "x"}
    assert back.detail == "cameras[0].frame: no such frame"
    inner = pickle.loads(pickle.dumps(errors.SchemaError("k", "why", joint="j")))
    assert (str(inner), inner.key, inner.joint, inner.detail) == ("k: why", "k", "j", "why")


@dataclass(frozen=True)
class _Spec:
    rate: float = field(default=1.0, metadata=schema.check("> 0"))
    p: float = field(default=0.0, metadata=schema.check(">= 0", "<= 1", message="expected a probability, got {value}"))
    names: tuple[str, ...] = field(default=("a",), metadata=schema.check("non-empty", message="name one"))
    offset: float | Literal["estimate"] = field(default=0.0, metadata=schema.check(">= 0"))


@pytest.mark.parametrize("raw, message", [
    ({"rate": 0}, "s.rate: must be > 0, got 0.0"),
    ({"p": 1.5}, "s.p: expected a probability, got 1.5"),
    ({"names": []}, "s.names: name one"),
    ({"offset": -1}, "s.offset: must be >= 0, got -1.0"),
    ({"rate": 0, "p": 2}, "s.rate: must be > 0, got 0.0"),  # in field order
])
def test_checks_declared_on_fields(raw, message):
    with pytest.raises(errors.SchemaError) as info:
        schema.build(raw, _Spec, "s")
    assert str(info.value) == message
    assert schema.build({"offset": "estimate", "p": 1}, _Spec, "s") == _Spec(offset="estimate", p=1.0)


def test_a_check_typo_fails_at_declaration():
    with pytest.raises(ValueError, match="unknown check condition"):
        schema.check("=> 0")
