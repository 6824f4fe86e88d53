"""Config schema: defaults, relative paths, key-path errors with suggestions."""

from pathlib import Path

import pytest
import yaml

from fg_calib.config import AXES, ConfigError, load, parse

MINIMAL = {
    "robot": {"urdf": "robot.urdf"},
    "bags": [{"path": "scenes/*.bag"}],
    "cameras": [{"name": "chest", "frame": "c", "topic": "/a"}, {"name": "arm", "frame": "d", "topic": "/b"}],
    "parameters": [{"joint": "j1", "offset": "origin", "free": ["z", "x"]},
                   {"joints": ["a", "b"], "offset": "angle"}],
}


def _write(tmp_path, data) -> Path:
    p = tmp_path / "cfg" / "c.yaml"
    p.parent.mkdir(exist_ok=True)
    p.write_text(yaml.safe_dump(data))
    return p


def test_defaults_and_relative_paths(tmp_path):
    cfg = load(_write(tmp_path, MINIMAL))
    assert cfg.robot.urdf == tmp_path / "cfg" / "robot.urdf"
    assert cfg.output.dir == (tmp_path / "cfg" / "out" / "c").resolve()
    assert cfg.kinematics.source == "joint_states" and cfg.kinematics.topic == "/joint_states"
    assert cfg.association.gate == 0.10 and cfg.association.labels == "strict"
    assert cfg.solver.method == "levenberg_marquardt"
    assert cfg.priors.bounds == (0.05, 0.3927)
    assert cfg.bags[0].scene_gap == 1.0
    # free axes are kept in canonical order; angle offsets expand per joint
    assert cfg.parameters[0].free == ("x", "z")
    assert cfg.parameters[1].joints == ("a", "b") and cfg.parameters[1].free == AXES


def test_pinned_example_parses(tmp_path):
    """The complete example of docs/config.md, in structure."""
    data = dict(MINIMAL)
    data.update({
        "robot": {"urdf": "../data/demo/robot.urdf", "base_frame": "robot_base_link"},
        "bags": [{"path": "../data/demo/scenes/*.bag", "group": "A", "scene_gap": 1.0}],
        "kinematics": {"source": "joint_states", "topic": "/joint_states"},
        "association": {"labels": "strict", "gate": 0.10},
        "objects": {"surface_offset": 0.035, "classes": {"apple": {"radius": 0.035}}},
        "priors": {"translation": 0.05, "rotation": 0.3927},
        "noise": {"model": "stereo", "sigma_lateral": 0.003, "range_a": 0.002, "range_b": 0.004,
                  "view_sigma": 0.002},
        "solver": {"method": "levenberg_marquardt", "robust": "huber", "max_iterations": 100},
        "output": {"dir": "../out/demo"},
    })
    cfg = load(_write(tmp_path, data))
    assert cfg.objects.classes["apple"].radius == 0.035
    assert cfg.objects.surface_offset == 0.035
    data["objects"] = {"surface_offset": "estimate"}
    assert load(_write(tmp_path, data)).objects.surface_offset == "estimate"
    data["bags"] = [{"path": "x.bag", "scene_gap": None}]
    assert load(_write(tmp_path, data)).bags[0].scene_gap is None


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d["solver"].update(metod="dogleg"), r"solver\.metod: unknown key \(did you mean 'method'\?\)"),
    (lambda d: d.update(camera=[]), r"camera: unknown key \(did you mean 'cameras'\?\)"),
    (lambda d: d["parameters"][0].update(free=["x", "rol"]),
     r"parameters\[0\]\.free\[1\]: unknown axis 'rol' \(did you mean 'roll'\?\)"),
    (lambda d: d["cameras"][1].pop("topic"), r"cameras\[1\]\.topic: required key is missing"),
    (lambda d: d.pop("robot"), r"robot: required key is missing"),
    (lambda d: d["solver"].update(method="newton"), r"solver\.method: 'newton' is not one of"),
    (lambda d: d["association"].update(gate="far"), r"association\.gate: expected a number"),
    (lambda d: d["objects"].update(surface_offset="guess"), r"objects\.surface_offset: .*estimate"),
    (lambda d: d["parameters"].append({"joint": "j1", "offset": "origin"}), r"already has an origin offset"),
    (lambda d: d["parameters"][1].update(free=["x"]), r"parameters\[1\]\.free: an angle offset has one value"),
    (lambda d: d["parameters"][0].update(joints=["k"]), r"parameters\[0\]: give exactly one of"),
    (lambda d: d["parameters"][0].pop("offset"), r"parameters\[0\]\.offset: required key is missing"),
])
def test_errors_name_the_key(tmp_path, mutate, message):
    data = yaml.safe_load(yaml.safe_dump(MINIMAL))
    data["solver"], data["association"], data["objects"] = {}, {}, {}
    mutate(data)
    with pytest.raises(ConfigError, match=message) as info:
        load(_write(tmp_path, data))
    assert str(tmp_path / "cfg" / "c.yaml") in str(info.value)


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load(tmp_path / "none.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot: [unclosed")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load(bad)
    with pytest.raises(ConfigError, match="must hold a mapping"):
        parse(["a"])


def test_bag_glob_without_match(tmp_path):
    cfg = load(_write(tmp_path, MINIMAL))
    with pytest.raises(ConfigError, match=r"bags\[0\]\.path: no bag at .*scenes/\*\.bag"):
        cfg.bag_paths()


def test_non_positive_numbers(tmp_path):
    data = yaml.safe_load(yaml.safe_dump(MINIMAL))
    data["association"] = {"gate": 0}
    with pytest.raises(ConfigError, match=r"association\.gate: must be > 0"):
        load(_write(tmp_path, data))


def test_per_camera_noise_replaces_only_the_keys_given(tmp_path):
    import copy

    data = copy.deepcopy(MINIMAL)
    data["noise"] = {"sigma_lateral": 0.004, "range_b": 0.006}
    data["cameras"][1]["noise"] = {"sigma_lateral": 0.008, "view_sigma": 0.004}
    cfg = load(_write(tmp_path, data))
    chest, arm = cfg.cameras
    assert chest.noise is None  # the config's noise: as it is
    assert arm.noise is not None and (arm.noise.sigma_lateral, arm.noise.view_sigma) == (0.008, 0.004)
    assert (arm.noise.range_b, arm.noise.range_a, arm.noise.model) == (0.006, cfg.noise.range_a, "stereo")
    data["cameras"][1]["noise"] = {"sigma_latral": 0.008}
    with pytest.raises(ConfigError, match=r"cameras\[1\]\.noise\.sigma_latral: unknown key \(did you mean "
                                          r"'sigma_lateral'\?\)"):
        load(_write(tmp_path, data))
    data["cameras"][1]["noise"] = {"sigma_lateral": -0.001}
    with pytest.raises(ConfigError, match=r"cameras\[1\]\.noise\.sigma_lateral: must be > 0"):
        load(_write(tmp_path, data))
    data["cameras"][1]["noise"] = 0.003
    with pytest.raises(ConfigError, match=r"cameras\[1\]\.noise: expected a mapping of noise keys"):
        load(_write(tmp_path, data))
