"""The held-out self-check (fg_calib/selfcheck.py): generalises on the demo, names a corrupted scene,
agrees with the truth-based held-out figure on separate scenes, flags an over-fitted calibration; and the
CLI's ``run`` (the reading on the terminal, ``--no-check``)."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from fg_calib import config, pipeline, selfcheck
from fg_calib.association import cross_camera_distances
from fg_calib.cli import main
from fg_calib.results import Prepared, RunResult
from tests.test_run import make_scenario, simulate, with_bags

ROOT = Path(__file__).resolve().parents[1]
DEMO_CONFIG = ROOT / "configs" / "demo.yaml"
DEMO_SIM = ROOT / "data" / "demo" / "sim"
ALL_AXES = ["x", "y", "z", "roll", "pitch", "yaw"]
EVERYTHING_FREE = [{"joint": "chest_camera_joint", "offset": "origin", "free": ALL_AXES},
                   {"joints": [f"joint{i}" for i in range(1, 7)], "offset": "angle"},
                   {"joint": "arm_camera_joint", "offset": "origin", "free": ALL_AXES}]
SCENES = 24  # calibration scenes of the clean simulation; as many again are held out


def checked(prep: Prepared) -> tuple[RunResult, selfcheck.SelfCheck]:
    run = pipeline.calibrate(prep)
    check = selfcheck.check(run)
    assert check is not None
    return run, check


def biased(prep: Prepared, scene: int, camera: str, shift: float = 0.03) -> Prepared:
    """``prep`` with one camera's detections in one scene shifted by ``shift`` (m) along its y axis: as
    if that camera's mount had been knocked by 3 cm for that scene only."""
    cam = [c.name for c in prep.data.cameras].index(camera)
    views = [dataclasses.replace(v, z=v.z + np.array([0.0, shift, 0.0])) if (v.scene, v.camera) == (scene, cam)
             else v for v in prep.data.views]
    return dataclasses.replace(prep, data=dataclasses.replace(prep.data, views=views))


@pytest.fixture(scope="module")
def demo() -> Prepared:
    return pipeline.prepare(config.load(DEMO_CONFIG))


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> Path:
    """One simulation of 2 × SCENES demo-like scenes with more objects each (6-8 apples), so that the
    medians compared below are over ~150 landmarks each."""
    sc = yaml.safe_load((ROOT / "data" / "demo" / "scenario.yaml").read_text())
    objects = sc["objects"]
    objects["classes"]["apple"]["count"] = [6, 8]
    objects["min_separation"] = 0.09
    scenes = {"sample": dict(sc["scenes"]["sample"], count=2 * SCENES), "duration": 1.5}
    return simulate(make_scenario(tmp_path_factory.mktemp("selfcheck"), "sim", seed=3, objects=objects,
                                  scenes=scenes))


def bag_names(sim: Path) -> list[str]:
    return sorted(p.name for p in (sim / "scenes").glob("*.bag"))


def test_demo_generalises(demo):
    run, check = checked(demo)
    print(f"\n{check.reading}; nominal {check.nominal.median * 1000:.1f} mm; folds {check.folds}, "
          f"iterations {check.fold_iterations}, {check.time_s:.2f} s")
    assert (check.method, check.folds) == ("k-fold", 5)
    assert check.generalises and check.outlier_scenes == ()
    assert "the calibration generalises" in check.reading
    assert check.held_out.median <= 1.2 * check.in_sample.median
    assert check.in_sample.median == pytest.approx(float(np.median(run.cross_after)))
    assert len(check.scenes) == 11 and sum(s.landmarks for s in check.scenes) == len(demo.assoc.landmarks)
    assert not np.isnan(check.held_out_distances).any()


@pytest.mark.parametrize(("scene", "camera"), [(3, "chest"), (7, "arm")])
def test_names_the_corrupted_scene(demo, scene, camera):
    _, check = checked(biased(demo, scene, camera))
    medians = {s.scene: s.held_out_median for s in check.scenes}
    others = np.median([m for s, m in medians.items() if s != scene])
    print(f"\n{camera} camera biased 3 cm in scene {scene}: {check.reading}\n  held-out median of scene {scene} "
          f"{medians[scene] * 1000:.1f} mm = {medians[scene] / others:.1f} × the others' {others * 1000:.1f} mm "
          f"(threshold {selfcheck.OUTLIER_RATIO}×); re-checked candidates (scene, mm): "
          + ", ".join(f"{s} {m * 1000:.1f}" for s, m in check.rechecked))
    assert check.outlier_scenes == (scene,)
    assert not check.generalises
    assert f"scene {scene} (" in check.reading and "disagrees with the others" in check.reading


def test_held_out_matches_truth_on_separate_scenes(clean):
    """The self-check's held-out median (on the calibration scenes) against the calibration's median
    cross-camera distance on as many other scenes simulated with the same truth. Deterministic (seeded);
    over other seeds the ratio scattered 0.88-1.16 with the scene sets (docs/model.md, "Held-out self-check")."""
    bags = bag_names(clean)
    run, check = checked(pipeline.prepare(config.load(with_bags(clean, bags[:SCENES], "calibrate"))))
    held = pipeline.prepare(config.load(with_bags(clean, bags[SCENES:], "separate")))
    truth = float(np.median(cross_camera_distances(held.data, held.assoc, held.tree, run.offsets, run.radii)))
    print(f"\nheld-out median: self-check {check.held_out.median * 1000:.2f} mm ({len(run.prepared.assoc.landmarks)} "
          f"landmarks, {check.folds} folds), truth-based {truth * 1000:.2f} mm on {len(held.assoc.landmarks)} "
          f"landmarks of {SCENES} separate scenes (ratio {check.held_out.median / truth:.3f}); in-sample "
          f"{check.in_sample.median * 1000:.2f} mm")
    assert check.generalises
    assert abs(check.held_out.median / truth - 1) <= 0.10


def test_over_fitted_is_flagged(clean):
    """Every axis of both mounts and every joint free, from 3 scenes: leave-one-scene-out."""
    cfg = config.load(with_bags(clean, bag_names(clean)[:3], "overfit", parameters=EVERYTHING_FREE))
    _, check = checked(pipeline.prepare(cfg))
    print(f"\n18 parameters, 3 scenes: {check.reading} (ratio {check.held_out.median / check.in_sample.median:.2f}, "
          f"threshold {selfcheck.GENERALISES_RATIO})")
    assert (check.method, check.folds) == ("leave-one-scene-out", 3)
    assert not check.generalises and "over-fitted" in check.reading
    assert check.outlier_scenes == ()  # 2 other scenes are no majority to judge one by


def test_too_few_scenes_skip_the_check(clean):
    cfg = config.load(with_bags(clean, bag_names(clean)[:2], "two"))
    assert selfcheck.check(pipeline.calibrate(pipeline.prepare(cfg))) is None


def test_fold_assignment_is_round_robin():
    assert selfcheck.fold_of_scenes([4, 0, 2, 1, 3, 5, 6], 5) == {0: 0, 1: 1, 2: 2, 3: 3, 4: 4, 5: 0, 6: 1}


def test_run_prints_the_reading_and_no_check_skips_it(tmp_path, capsys):
    shutil.copytree(DEMO_SIM, tmp_path / "sim")
    cfg = tmp_path / "sim" / "config.yaml"
    assert main(["run", str(cfg), "--out", str(tmp_path / "out"), "--no-report"]) == 0
    err = capsys.readouterr().err
    doc = yaml.safe_load((tmp_path / "out" / "calibration.yaml").read_text())
    sc = doc["self_check"]
    print(f"\n{sc['reading']}")
    assert sc["method"] == "k-fold" and sc["folds"] == 5 and sc["generalises"] is True
    assert set(sc) >= {"method", "folds", "held_out", "in_sample", "nominal", "generalises", "reading",
                       "outlier_scenes", "scenes", "units"}
    assert set(sc["scenes"][0]) == {"scene", "bag", "landmarks", "held_out_median", "in_sample_median",
                                    "nominal_median"}
    assert "self-check (5-fold over 11 scenes)" in err and sc["reading"] in err
    assert main(["inspect", str(tmp_path / "out")]) == 0
    assert sc["reading"] in capsys.readouterr().err

    assert main(["run", str(cfg), "--out", str(tmp_path / "bare"), "--no-report", "--no-check", "--quiet"]) == 0
    bare = yaml.safe_load((tmp_path / "bare" / "calibration.yaml").read_text())
    assert "self_check" not in bare
    assert bare["cross_camera"] == doc["cross_camera"]  # the check does not touch the result
