"""fgcalib experiment (the thesis's Exp. 1-4) and the thesis's scipy baseline, end to end through the CLI
on small simulated scenarios (the demo robot and truth, data/demo/scenario.yaml, made small: apples
only, 8 scenes, 1 s per pose, 10 Hz)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from fg_calib import baseline, config, pipeline, se3
from fg_calib.association import class_radius
from fg_calib.cli import main
from fg_calib.config import AXES
from fg_calib.observations import view_point_base
from fg_calib.robot import KinematicTree, Offsets

ROOT = Path(__file__).resolve().parents[1]
DEMO_SCENARIO = ROOT / "data" / "demo" / "scenario.yaml"
# the thesis's 15-parameter set has one gauge: joint 6 against the arm camera's roll (with the arm
# camera's translation following, since joint 6's axis does not pass through the camera)
GAUGE = {"joint6.angle", "arm_camera_joint.roll", "arm_camera_joint.y", "arm_camera_joint.z"}


def scenario(tmp: Path, name: str, noise: bool = True, scenes: int = 8) -> Path:
    sc = yaml.safe_load(DEMO_SCENARIO.read_text())
    sc["robot"]["urdf"] = str(ROOT / "data" / "demo" / "robot.urdf")
    sc["scenes"]["sample"]["count"] = scenes
    sc["scenes"]["duration"] = 1.0
    for cam in sc["cameras"]:
        cam["rate"] = 10
    sc["objects"]["classes"] = {"apple": {"radius": 0.035, "count": [3, 5]}}  # one class: a fixed surface offset
    if not noise:
        sc["noise"] = {}
        sc["detector"] = {"surface": True}
    sc["output"]["dir"] = str(tmp / name)
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(sc))
    return path


def simulate(path: Path) -> Path:
    assert main(["simulate", str(path), "--quiet"]) == 0
    return Path(yaml.safe_load(path.read_text())["output"]["dir"]) / "config.yaml"


def experiment(*args: str) -> int:
    return main(["experiment", *args, "--quiet"])


def rows_by(doc: dict, offset: float) -> dict[str, dict]:
    return {r["solver"]: r for r in doc["rows"] if r["offset"] == offset}


@pytest.fixture(scope="module")
def noisy(tmp_path_factory) -> Path:
    return simulate(scenario(tmp_path_factory.mktemp("noisy"), "sim"))


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> Path:
    return simulate(scenario(tmp_path_factory.mktemp("clean"), "sim", noise=False, scenes=6))


@pytest.fixture(scope="module")
def all_noisy(noisy, tmp_path_factory) -> Path:
    """`experiment all` on a config: solvers (2 offsets), spread, groups; perturbation skipped."""
    out = tmp_path_factory.mktemp("all") / "exp"
    assert experiment("all", str(noisy), "--out", str(out), "--offsets", "0,0.035") == 0
    return out


def load(path: Path) -> dict:
    return yaml.safe_load(path.read_text())


def test_baseline_residual_matches_forward_kinematics(clean):
    """The batched FK of the baseline equals KinematicTree.fk through view_point_base."""
    cfg = config.load(clean)
    prep = pipeline.prepare(cfg)
    problem = baseline.pair_problem(cfg, prep.tree, prep.data, prep.assoc)
    theta = np.random.default_rng(1).normal(0.0, 0.05, len(problem.axes))
    offsets = baseline.offsets_of(problem.axes, theta)
    ref = []
    for lm in prep.assoc.landmarks:
        r = class_radius(lm.label, cfg.objects.surface_offset, cfg.objects.classes)
        pts: dict[int, list[np.ndarray]] = {}
        for v in lm.views:
            view = prep.data.views[v]
            pts.setdefault(view.camera, []).append(view_point_base(view, prep.data.cameras[view.camera], prep.tree,
                                                                   offsets, r))
        ref += [a - b for a in pts[0] for b in pts[1]]
    got = problem.residual(theta)
    assert got.size == 3 * len(ref) == 3 * problem.n_pairs
    assert np.allclose(np.sort(got), np.sort(np.ravel(ref)), atol=1e-12)


def _offsets(estimates: dict[str, float], truth: dict) -> Offsets:
    """Offsets from axis estimates (``joint.axis``) over the truth's parameter layout."""
    origin, angle = {}, {}
    for joint, p in truth.items():
        if p["kind"] == "origin":
            v = {a: estimates.get(f"{joint}.{a}", 0.0) for a in AXES}
            origin[joint] = se3.xyz_rpy_to_matrix(np.array([v[a] for a in AXES[:3]]),
                                                  np.array([v[a] for a in AXES[3:]]))
        else:
            angle[joint] = estimates[f"{joint}.angle"]
    return Offsets(origin, angle)


def test_baseline_trf_recovers_truth_on_noise_free_data(clean, tmp_path):
    out = tmp_path / "solvers"
    assert experiment("solvers", str(clean), "--out", str(out), "--offsets", "0.035") == 0
    doc = load(out / "experiment.yaml")
    truth = load(clean.parent / "truth.yaml")["parameters"]
    trf = rows_by(doc, 0.035)["trf"]
    assert trf["status"] == "converged" and trf["bounds"] == "inside"
    checked = 0
    for name, est in trf["estimates"].items():
        if name in GAUGE or name.startswith("arm_camera_joint."):
            continue  # the gauge mixes the arm camera's rpy at second order: checked through its pose below
        joint, axis = name.rsplit(".", 1)
        t = truth[joint]["estimate"]
        assert est == pytest.approx(t[axis] if isinstance(t, dict) else t, abs=1e-5), name
        checked += 1
    assert checked == 8
    # the arm camera's pose (what the data sees) is exact at every recorded arm configuration
    tree = KinematicTree.load(clean.parent / "nominal.urdf")
    true = _offsets({f"{j}.{a}": (p["estimate"][a] if p["kind"] == "origin" else p["estimate"])
                     for j, p in truth.items() for a in (AXES if p["kind"] == "origin" else ["angle"])}, truth)
    est = _offsets(trf["estimates"], truth)
    poses = [p["joints"] for s in load(clean.parent / "truth.yaml")["scenes"] for p in s["poses"]]
    for q in poses:
        d = tree.fk("arm_camera_link", q, est) - tree.fk("arm_camera_link", q, true)
        assert np.abs(d).max() < 1e-5
    # an exact fit: both cameras put every object at the same point
    assert trf["median_after"] < 1e-5 < trf["median_before"]
    assert trf["grasp_after"] == 1.0


def test_solvers_rows_and_distances(all_noisy):
    doc = load(all_noisy / "solvers" / "experiment.yaml")
    assert doc["offsets"] == [0.0, 0.035]
    assert len(doc["rows"]) == 12
    for off in (0.0, 0.035):
        rows = rows_by(doc, off)
        assert set(rows) == {"LM", "Dogleg", "GN", "trf", "dogbox", "lm"}
        for r in rows.values():
            assert r["median_after"] < r["median_before"] / 2, (off, r["solver"])
            assert r["bounds"] in ("inside", "at bound", "beyond")
        for r in ("trf", "dogbox"):  # bounded: never beyond
            assert rows[r]["bounds"] != "beyond"
    # the right surface offset matters (the thesis's verdict: 0.035 m)
    assert rows_by(doc, 0.035)["LM"]["median_after"] < rows_by(doc, 0.0)["LM"]["median_after"]
    # unbounded lm may wander along the gauge (as the thesis saw): its largest rotation is only recorded, as the
    # largest |rotation| among its estimates, while the gauge's observable sum still agrees with ours (LM)
    at_035 = rows_by(doc, 0.035)
    lm = at_035["lm"]
    rotations = [abs(v) for n, v in lm["estimates"].items() if n.endswith((".roll", ".pitch", ".yaw", ".angle"))]
    assert len(rotations) == 9 and lm["largest_rotation"] == pytest.approx(max(rotations), rel=1e-12)
    gauge_sum = {r: at_035[r]["estimates"]["joint6.angle"] + at_035[r]["estimates"]["arm_camera_joint.roll"]
                 for r in ("lm", "LM")}
    assert gauge_sum["lm"] == pytest.approx(gauge_sum["LM"], abs=2e-3), gauge_sum
    assert isinstance(lm["bound_axes"], list)
    assert (all_noisy / "solvers" / "solvers.png").stat().st_size > 0
    assert "| thesis trf |" in (all_noisy / "solvers" / "README.md").read_text()


def test_baseline_and_our_lm_agree_on_observable_parameters(all_noisy):
    solvers = rows_by(load(all_noisy / "solvers" / "experiment.yaml"), 0.035)
    spread = {r["axis"]: r for r in load(all_noisy / "spread" / "experiment.yaml")["rows"]}
    ours, trf = solvers["LM"]["estimates"], solvers["trf"]["estimates"]
    compared = 0
    for name, r in spread.items():
        if r["unobservable"]:  # the gauge: there the prior (ours) or the start point (trf) decides
            continue
        assert abs(trf[name] - ours[name]) < 3 * r["posterior_sigma"], (name, trf[name], ours[name])
        compared += 1
    assert compared == 12


def test_spread_marks_the_gauge(all_noisy):
    doc = load(all_noisy / "spread" / "experiment.yaml")
    rows = {r["axis"]: r for r in doc["rows"]}
    assert len(rows) == 15 and len(doc["scenes"]) == 8
    assert rows["joint6.angle"]["unobservable"] and rows["arm_camera_joint.roll"]["unobservable"]
    assert not rows["chest_camera_joint.x"]["unobservable"] and not rows["joint2.angle"]["unobservable"]
    assert len(doc["unobservable"]) == 1 and "joint6.angle" in doc["unobservable"][0]
    for r in rows.values():
        assert len(r["per_scene"]) == len(r["per_scene_thesis"]) == 8
        assert r["std"] > 0 and r["posterior_sigma"] > 0 and r["truth"] is not None


def test_groups_one_row_per_group(all_noisy, noisy):
    doc = load(all_noisy / "groups" / "experiment.yaml")
    groups = sorted({b["group"] for b in load(noisy)["bags"]})
    assert [r["group"] for r in doc["rows"]] == groups == ["A", "B", "C", "D"]
    for r in doc["rows"]:
        assert r["median_after"] < r["median_before"]
        assert r["iqr_after"][0] <= r["median_after"] <= r["iqr_after"][1]
        assert r["grasp_after"] >= r["grasp_before"]  # simulated grasp (truth.yaml beside the config)
    top = load(all_noisy / "experiment.yaml")
    assert top["ran"] == ["solvers", "spread", "groups"] and "perturbation" in top["skipped"]


def test_perturbation_recovers_the_shift(tmp_path):
    out = tmp_path / "pert"
    assert experiment("perturbation", str(scenario(tmp_path, "pert")), "--out", str(out)) == 0
    doc = load(out / "experiment.yaml")
    assert doc["truth_change"] == {"chest_camera_joint.y": pytest.approx(0.03)}
    assert not [n for n in doc["notes"] if n.startswith("warning:")]  # inside the prior bound
    cases = {(c["case"], c["solver"]): c for c in doc["cases"]}
    only = cases[("c", "ours recalibrate")]
    assert abs(only["error"]) < 0.002 and set(only["estimated"]) == {f"chest_camera_joint.{a}" for a in "xyz"}
    full = cases[("a", "ours LM")]
    assert len(full["estimated"]) == 15 and len(full["other_changes"]) == 14  # the split over the other links
    assert full["largest_other_translation"] > 0
    assert ("a", "thesis trf") in cases and ("b", "ours LM") in cases
    assert (out / "perturbation.png").is_file() and (out / "data" / "after" / "truth.yaml").is_file()


def test_bad_input_exits_2_with_one_error_line(noisy, tmp_path, capsys):
    capsys.readouterr()
    assert experiment("perturbation", str(noisy), "--out", str(tmp_path / "x")) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "scenario" in err and len(err.splitlines()) == 1
    assert experiment("solvers", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "y")) == 2
    assert capsys.readouterr().err.startswith("error:")
    assert experiment("solvers", str(noisy), "--out", str(tmp_path / "z"), "--offsets", "a,b") == 2
    assert capsys.readouterr().err.startswith("error: --offsets")
    assert experiment("perturbation", str(scenario(tmp_path, "s")), "--out", str(tmp_path / "w"),
                      "--link", "joint9") == 2
    assert "joint9" in capsys.readouterr().err
    # a shift that moves the chest camera away from every object: named as the user gave it, no temp path
    assert experiment("perturbation", str(scenario(tmp_path, "s")), "--out", str(tmp_path / "w"),
                      "--shift", "3") == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --shift +3 on chest_camera_joint.y: the shifted scenario cannot be simulated")
    assert "impossible visibility" in err and ".tmp-" not in err and len(err.splitlines()) == 1
    assert experiment("solvers", str(noisy), "--out", str(noisy.parent)) == 2  # would replace its inputs
    assert not (tmp_path / "x").exists() and not (tmp_path / "w").exists()
    with pytest.raises(SystemExit) as exc:  # unknown experiment name: argparse's job
        main(["experiment", "nope", str(noisy), "--out", str(tmp_path / "v")])
    assert exc.value.code == 2


def test_perturbation_past_the_prior_bound_is_flagged(tmp_path, capsys):
    out = tmp_path / "pert"
    # the demo's true chest y is -0.015 m: +0.07 puts it at +0.055, past the default bound of ±0.05 m
    assert main(["experiment", "perturbation", str(scenario(tmp_path, "pert")), "--out", str(out),
                 "--shift", "0.07"]) == 0
    printed = capsys.readouterr().out
    doc = load(out / "experiment.yaml")
    warnings = [n for n in doc["notes"] if n.startswith("warning:")]
    assert len(warnings) == 1 and "outside the prior bound ±0.05" in warnings[0]
    assert "outside the prior bound" in printed.replace("\n", " ")
    cases = {(c["case"], c["solver"]): c for c in doc["cases"]}
    assert cases[("c", "ours recalibrate")]["error"] < -0.004  # held inside the bound: short of the shift
