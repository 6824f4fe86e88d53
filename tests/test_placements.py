"""fgcalib plan --objects: object placements planned with the poses (fg_calib.placements), written to
plan.yaml and replayed by simulate --poses; the placement beats random placements of as many objects."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from fg_calib import analysis, config, placements, plan, se3
from fg_calib.cli import main
from fg_calib.sim import load_scenario
from fg_calib.sim.plan import in_view

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "demo.yaml"
SCENARIO = ROOT / "data" / "demo" / "scenario.yaml"


@pytest.fixture(scope="module")
def setup() -> tuple[object, plan.Setup]:
    cfg = config.load(CONFIG)
    sc = load_scenario(SCENARIO)
    model = plan.scenario_model(sc)
    return sc, plan.prepare(cfg, sc, plan.sample_around(sc, model, 30, 4, 0.3), 3)


def test_one_pose_placement_beats_random_placements(setup):
    sc, st = setup
    points = placements.point_informations(config.load(CONFIG), sc, st)
    sep = sc.objects.min_separation
    wins = tried = 0
    rng = np.random.default_rng(0)
    placed = 0
    for i in range(len(points)):
        got = placements.place(points[i], st.h0, 3, st.score, st.grid, sep)
        if got is None:  # too few placeable points min_separation apart in this pose's view
            continue
        placed += 1
        chosen, h = got
        xy = st.grid[chosen, :2]
        assert all(np.linalg.norm(a - b) >= sep for k, a in enumerate(xy) for b in xy[k + 1:])
        assert np.allclose(h, st.h0 + sum(points[i][g] for g in chosen))
        # as many objects at random among the same pose's placeable points, min_separation apart
        keys = list(points[i])
        for _ in range(10):
            pick = list(rng.choice(keys, 3, replace=False))
            if any(np.linalg.norm(st.grid[a, :2] - st.grid[b, :2]) < sep for a in pick for b in pick if a != b):
                continue
            tried += 1
            wins += st.score(h) >= st.score(st.h0 + sum(points[i][g] for g in pick))
    assert placed >= 10 and tried >= 10 and wins == tried  # every random placement tried scores lower
    # the one-object informations add up to the pose's own information with the same points
    one = plan.build_views(config.load(CONFIG), st.tree, sc, [st.candidates[st.feasible[0]]], st.grid, st.labels,
                           [np.isin(np.arange(len(st.grid)), list(points[0]))])
    whole = analysis.group_information(one.problem, one.problem.initial, st.axes, one.groups)[0]
    assert np.allclose(whole, sum(points[0].values()), rtol=1e-6, atol=1e-9 * np.abs(whole).max())


def test_cli_plans_objects_and_simulate_puts_them_on_the_table(tmp_path, capsys):
    out = tmp_path / "plan.yaml"
    assert main(["plan", str(CONFIG), "--scenario", str(SCENARIO), "--sample", "30", "--around", "--seed", "4",
                 "--add", "2", "--objects", "3", "--out", str(out), "--quiet"]) == 0
    doc = yaml.safe_load(out.read_text())
    assert doc["plan"]["objects_per_pose"] == 3
    sc = load_scenario(SCENARIO)
    model = plan.scenario_model(sc)
    for pose in doc["poses"]:
        assert len(pose["objects"]) == 3
        q = pose["joints"]
        for cam in sc.cameras:  # every camera sees every planned object (nominal robot)
            local = se3.apply(se3.inverse(model.true_pose(cam.frame, q)), np.array([o["xyz"] for o in pose["objects"]]))
            assert in_view(cam, local).all()
    sim = tmp_path / "sim"
    assert main(["simulate", str(SCENARIO), "--poses", str(out), "--out", str(sim), "--quiet"]) == 0
    truth = yaml.safe_load((sim / "truth.yaml").read_text())
    for scene, pose in zip(truth["scenes"], doc["poses"]):
        planned = [(o["label"], o["xyz"]) for o in pose["objects"]]
        assert [(o["label"], o["centre"]) for o in scene["objects"]] == planned
    assert main(["plan", str(CONFIG), "--scenario", str(SCENARIO), "--sample", "30", "--around", "--add", "2",
                 "--objects", "1", "--out", str(tmp_path / "bad.yaml")]) == 2
    assert "scenes.min_visible = 2" in capsys.readouterr().err


@pytest.mark.parametrize("case", ["some_poses_only", "bad_xyz", "unknown_class"])
def test_simulate_refuses_bad_planned_objects_with_one_error_line(case, tmp_path, capsys):
    named = load_scenario(SCENARIO).poses
    two = [{"label": "apple", "xyz": [0.4, 0.0, 0.035]}, {"label": "apple", "xyz": [0.3, 0.1, 0.035]}]
    poses = [{"joints": named["above"], "objects": two}, {"joints": named["low"]}]
    if case == "some_poses_only":
        expected = "no 'objects:' list"
    elif case == "bad_xyz":
        poses[1]["objects"] = [{"label": "apple", "xyz": [0.4, 0.0]}]
        expected = "expected {label: CLASS, xyz: [x, y, z]}"
    else:
        poses[1]["objects"] = [{"label": "pear", "xyz": [0.4, 0.0, 0.035]}]
        expected = "class 'pear' is not one of the scenario's objects.classes"
    path = tmp_path / "plan.yaml"
    path.write_text(yaml.safe_dump({"poses": poses}))
    assert main(["simulate", str(SCENARIO), "--poses", str(path), "--out", str(tmp_path / "sim"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and expected in err[0], err
    assert not (tmp_path / "sim").exists()
