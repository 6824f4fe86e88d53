"""Bounded work: YAML inputs (size, aliases, nesting) and what a scenario may ask for are capped, and
past a cap the CLI exits 2 with one `error:` line, quickly and in little memory."""

from __future__ import annotations

import importlib.util
import shutil
import sys
import time
import tracemalloc
from pathlib import Path

import pytest
import yaml

from fg_calib import calibration_file, config, schema
from fg_calib.cli import main
from fg_calib.errors import ConfigError, OutputError, SchemaError, SimError
from fg_calib.sim.scenario import MAX_DETECTIONS, demand, load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "data" / "demo" / "scenario.yaml"


def billion_laughs(levels: int = 9) -> str:
    """The classic: 9 lists of 9 aliases of the level below, 9^9 ~ 3.9e8 strings once expanded."""
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, levels)]
    return "\n".join(lines) + f"\nbags: *a{levels - 1}\n"


def _one_error(capsys, argv: list[str], *needles: str) -> str:
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert len(lines[0]) < 1000
    for n in needles:
        assert n in lines[0], f"{n!r} not in {lines[0]!r}"
    return lines[0]


def test_billion_laughs_is_refused_quickly_in_little_memory(capsys, tmp_path):
    path = tmp_path / "bomb.yaml"
    path.write_text(billion_laughs())
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=r"too many YAML aliases \(73\)"):
        config.load(path)
    assert time.perf_counter() - t0 < 2.0
    tracemalloc.start()
    with pytest.raises(ConfigError):
        config.load(path)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 50e6, peak
    line = _one_error(capsys, ["run", str(path), "--out", str(tmp_path / "out")],
                      f"{path}: too many YAML aliases (73)")
    assert not (tmp_path / "out").exists(), line


def test_recursive_alias_deep_nesting_and_alias_count(tmp_path):
    cases = {"recursive.yaml": "a: &x [*x, 1]\n",
             "deep.yaml": "[" * 5_000 + "]" * 5_000,
             "many.yaml": "a: &x 1\nb: [" + ", ".join(["*x"] * (schema.MAX_ALIASES + 1)) + "]\n"}
    needles = {"recursive.yaml": "too many YAML aliases (1)", "deep.yaml": "nested too deeply",
               "many.yaml": "too many YAML aliases (more than 10,000)"}
    for name, text in cases.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(ConfigError) as info:
            config.load(tmp_path / name)
        assert needles[name] in str(info.value) and str(tmp_path / name) in str(info.value)


def test_fair_anchors_and_aliases_still_load(tmp_path):
    text = ("defaults: &d {sigma: 0.01, radius: 0.035}\n"
            "classes:\n  apple: {<<: *d}\n  orange: {<<: *d, radius: 0.04}\nshared: [&p [1, 2], *p, *p]\n")
    assert schema.parse_yaml(text) == yaml.safe_load(text)
    # PyYAML's dumper writes aliases for a shared value: such a file reads back the same
    shared = [0.1, 0.2]
    dumped = yaml.safe_dump({"a": shared, "b": shared})
    assert "&id" in dumped and schema.parse_yaml(dumped) == {"a": shared, "b": shared}
    assert schema.parse_yaml("") is None


def test_file_size_is_capped_before_reading(capsys, tmp_path):
    path = tmp_path / "huge.yaml"
    with open(path, "w") as f:  # sparse: 11 MB of size, nothing on the disk
        f.write("robot: {urdf: r.urdf}\n")
        f.truncate(schema.MAX_INPUT_BYTES + 1_000_000)
    _one_error(capsys, ["run", str(path)], "huge.yaml", "11.0 MB", "10 MB")
    small = tmp_path / "small.yaml"
    small.write_text("a: [1, 2, 3]\n")
    with pytest.raises(schema.YamlLimitError, match="more than fg_calib reads"):
        schema.load_yaml(small, max_bytes=5)
    assert schema.load_yaml(small) == {"a": [1, 2, 3]}


def test_calibration_yaml_bomb_is_refused(capsys, tmp_path):
    (tmp_path / "calibration.yaml").write_text(billion_laughs().replace("bags:", "parameters:"))
    with pytest.raises(OutputError, match="too many YAML aliases"):
        calibration_file.load(tmp_path)
    _one_error(capsys, ["inspect", str(tmp_path)], "too many YAML aliases")


def _scenario(tmp_path: Path, edit) -> Path:
    data = yaml.safe_load(SCENARIO.read_text())
    data["robot"]["urdf"] = str(SCENARIO.parent / data["robot"]["urdf"])
    edit(data)
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("edit, needles", [
    (lambda d: d["scenes"]["sample"].update(count=100_000), ["scenes.sample.count", "1 to 2,000 scenes"]),
    (lambda d: d["cameras"][0].update(rate=1.0e6), ["cameras[0].rate", "<= 1000"]),
    (lambda d: d.update(joint_rate=5000.0), ["joint_rate", "<= 1000"]),
    (lambda d: d["scenes"]["sample"].update(poses=[2, 500]), ["scenes.sample.poses", "500 poses"]),
    (lambda d: d["objects"]["classes"]["apple"].update(count=[3, 5000]), ["objects.classes", "5,001 objects"]),
    (lambda d: (d["scenes"]["sample"].update(count=2000), d["cameras"][0].update(rate=900)),
     ["scenes: the scenario asks for about", "detections", "2,000 scenes", "reduce scenes.sample.count"]),
    (lambda d: d["scenes"].update(duration=1.0e6), ["detections", "GB of bags", "scenes.duration"]),
    (lambda d: (d["scenes"]["sample"].update(count=2000), d.update(joint_rate=1000.0),
                d["objects"]["classes"]["apple"].update(count=0), d["objects"]["classes"]["orange"].update(count=0)),
     ["bag messages", "joint_rate"]),
])
def test_scenario_past_a_limit_is_refused_before_simulating(capsys, tmp_path, edit, needles):
    path = _scenario(tmp_path, edit)
    t0 = time.perf_counter()
    _one_error(capsys, ["simulate", str(path), "--out", str(tmp_path / "out")], str(path), *needles)
    assert time.perf_counter() - t0 < 2.0
    assert not (tmp_path / "out").exists()
    assert not list(tmp_path.glob(".*"))  # no staging folder either


def test_demo_scenario_estimate_and_the_explicit_scene_count(tmp_path):
    d = demand(load_scenario(SCENARIO))
    # the demo wrote 7,688 detections and 1.89 MB of bags: the estimate is of that order
    assert d.scenes == 11 and 5_000 < d.detections < 20_000 and 1e6 < d.bag_bytes < 4e6
    assert d.detections < MAX_DETECTIONS / 1000
    scene = {"poses": [{"joint1": 0.0}]}
    path = _scenario(tmp_path, lambda s: s.update(scenes={"explicit": [scene] * 2001}))
    with pytest.raises(SimError, match=r"scenes.explicit: 2,001 scenes, more than the 2,000"):
        load_scenario(path)


def _hostile():
    spec = importlib.util.spec_from_file_location("hostile", ROOT / "bench" / "hostile.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["hostile"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_hostile_sweep_subset(tmp_path):
    """A few cases of bench/hostile.py end to end (the ones this branch fixes), and a case that
    cannot be built is reported, not the end of the sweep."""
    hostile = _hostile()
    names = ["yaml_alias_bomb", "scenario_count_100000", "scenario_rate_1e6", "missing_config", "unknown_key"]
    outcomes = hostile.sweep(names, jobs=2, keep=tmp_path / "sweep", timeout=60.0)
    assert [o.name for o in outcomes] == names
    for o in outcomes:
        assert o.code == "2" and o.err_lines == 1 and o.first.startswith("error: "), o
        assert o.inputs_unchanged and not o.staging and not o.lost, o

    def broken(d, base):
        raise RuntimeError("no such fixture")
    failed = hostile.run_case(hostile.Case("broken", broken), tmp_path / "broken", hostile.Base(None))
    assert failed.code == "not built" and "no such fixture" in failed.first
    text = hostile.report(outcomes + [failed])
    assert "cases: 6" in text and "exit codes: 2: 5, not built: 1" in text and "user files lost: 0" in text


def test_ros2_metadata_bomb_is_refused_before_rosbags_parses_it(capsys, tmp_path):
    """rosbags would parse a ROS 2 bag's metadata.yaml without bounds: the bags layer reads it first."""
    sim = tmp_path / "sim"
    shutil.copytree(ROOT / "data" / "demo" / "sim", sim)
    bag = sim / "scenes" / "ros2_bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text(billion_laughs().replace("bags:", "rosbag2_bagfile_information:"))
    (bag / "ros2_bag_0.db3").write_bytes(b"")
    cfg = yaml.safe_load((sim / "config.yaml").read_text())
    cfg["bags"] = [{"path": "scenes/ros2_bag"}]
    (sim / "bomb_bag.yaml").write_text(yaml.safe_dump(cfg))
    _one_error(capsys, ["run", str(sim / "bomb_bag.yaml"), "--out", str(tmp_path / "out")],
               "metadata.yaml: too many YAML aliases (73)")


def test_an_exponent_without_a_point_gets_a_hint(tmp_path):
    """PyYAML reads `rate: 1e6` as the string '1e6': say so and how to write it."""
    with pytest.raises(SchemaError, match=r"expected a number, got '1e6' \(YAML reads 1e6 as text: write 1\.0e6\)"):
        schema.convert("1e6", float, "cameras[0].rate")
    with pytest.raises(SchemaError, match=r"got 'fast'$"):
        schema.convert("fast", float, "cameras[0].rate")
