"""fgcalib run end to end, through the CLI, on simulated scenarios with known ground truth."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
import yourdfpy

from fg_calib import calibration_file, config, pipeline
from fg_calib.association import cross_camera_distances
from fg_calib.cli import main
from fg_calib.config import AXES
from fg_calib.robot import NO_OFFSETS, KinematicTree
from tests.helpers import observable_vs_truth

ROOT = Path(__file__).resolve().parents[1]
DEMO_SCENARIO = ROOT / "data" / "demo" / "scenario.yaml"
ARM = [f"joint{i}" for i in range(1, 7)]


def make_scenario(tmp: Path, name: str, **changes) -> Path:
    """The demo scenario (OM-P, two cameras, stereo noise, surface bias, label flips, false positives),
    smaller and with overrides."""
    sc = yaml.safe_load(DEMO_SCENARIO.read_text())
    sc["robot"]["urdf"] = str(ROOT / "data" / "demo" / "robot.urdf")
    sc["scenes"]["sample"]["count"] = 12
    sc["scenes"]["duration"] = 1.5
    sc["output"]["dir"] = str(tmp / name)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(sc.get(key), dict):
            sc[key].update(value)
        else:
            sc[key] = value
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(sc))
    return path


def simulate(scenario: Path) -> Path:
    assert main(["simulate", str(scenario), "--quiet"]) == 0
    return Path(yaml.safe_load(scenario.read_text())["output"]["dir"])


def with_bags(sim_dir: Path, bags: list[str], name: str, **changes) -> Path:
    """A copy of the simulator's config.yaml restricted to some bags, with overrides."""
    cfg = yaml.safe_load((sim_dir / "config.yaml").read_text())
    cfg["bags"] = [b for b in cfg["bags"] if Path(b["path"]).name in bags]
    cfg["output"] = {"dir": f"out_{name}"}
    for key, value in changes.items():
        cfg[key] = dict(cfg.get(key, {}), **value) if isinstance(value, dict) else value
    path = sim_dir / f"{name}.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def run_cli(cfg: Path, *extra: str) -> dict:
    assert main(["run", str(cfg), "--quiet", *extra]) == 0
    out = config.load(cfg).output.dir
    return yaml.safe_load((out / "calibration.yaml").read_text())


@pytest.fixture(scope="module")
def scenario_data(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("run")
    return simulate(make_scenario(tmp, "sim"))


@pytest.fixture(scope="module")
def calibrated(scenario_data):
    """Calibrate on 8 of the 12 scenes; the other 4 are held out."""
    bags = sorted(p.name for p in (scenario_data / "scenes").glob("*.bag"))
    train, held = bags[:8], bags[8:]
    cfg = with_bags(scenario_data, train, "train")
    doc = run_cli(cfg)
    return cfg, doc, held


def test_recovers_truth_within_three_sigma(scenario_data, calibrated):
    _, doc, _ = calibrated
    truth = yaml.safe_load((scenario_data / "truth.yaml").read_text())["parameters"]
    checked = observable_vs_truth(doc, truth)
    for name, est, tru, sig in checked:
        assert abs(est - tru) < 3 * sig, f"{name}: {est:.5f} vs truth {tru:.5f} (sigma {sig:.5f})"
    assert len(checked) >= 12
    print("\n".join(f"{n}: est {e:+.5f} truth {t:+.5f} sigma {s:.5f}" for n, e, t, s in checked))
    # the thesis's 15-parameter set has exactly one gauge: joint 6 against the arm camera's roll
    assert len(doc["unobservable"]) == 1
    comps = doc["unobservable"][0]["components"]
    assert abs(comps["joint6.angle"]) > 0.5 and abs(comps["arm_camera_joint.roll"]) > 0.5
    assert doc["solver"]["status"] == "converged"


def test_held_out_cross_camera_distance(scenario_data, calibrated):
    cfg_path, _, held = calibrated
    cal_urdf = config.load(cfg_path).output.dir / "calibrated.urdf"
    held_cfg = config.load(with_bags(scenario_data, held, "held"))
    nominal = KinematicTree.load(held_cfg.robot.urdf)
    prep = pipeline.prepare(held_cfg, tree=nominal)
    truth = yaml.safe_load((scenario_data / "truth.yaml").read_text())
    radius = {o["label"]: o["radius"] for s in truth["scenes"] for o in s["objects"]}
    med = {}
    for name, urdf in (("nominal", held_cfg.robot.urdf), ("truth", scenario_data / "truth.urdf"),
                       ("calibrated", cal_urdf)):
        tree = KinematicTree.load(urdf)
        med[name] = float(np.median(cross_camera_distances(prep.data, prep.assoc, tree, NO_OFFSETS, radius)))
    print("\nheld-out median cross-camera distance (mm): " + ", ".join(f"{k} {v * 1000:.2f}" for k, v in med.items()))
    assert len(prep.assoc.landmarks) >= 10
    assert med["nominal"] >= 3 * med["truth"]
    assert med["calibrated"] <= 1.2 * med["truth"]


def test_calibrated_urdf_reproduces_solver_camera_poses(scenario_data, calibrated):
    cfg_path, doc, _ = calibrated
    cfg = config.load(cfg_path)
    prep = pipeline.prepare(cfg)
    run = pipeline.calibrate(prep)
    ref = yourdfpy.URDF.load(str(cfg.output.dir / "calibrated.urdf"), load_meshes=False,
                             filename_handler=yourdfpy.filename_handler_null)
    from fg_calib.graph.factors import chain_pose

    worst = 0.0
    for model, (_, v) in zip(run.problem.chains, run.problem.observations):
        view = prep.data.views[v]
        cam = prep.data.cameras[view.camera]
        solver_pose, _ = chain_pose(model, run.solution.values)
        q = dict(zip(cam.joints, view.q))
        ref.update_cfg({j: q.get(j, 0.0) for j in ref.actuated_joint_names})
        worst = max(worst, np.abs(ref.get_transform(cam.frame, "robot_base_link") - solver_pose).max())
    assert worst < 1e-9
    # the run is deterministic: same estimates as the CLI run
    again = calibration_file.document(run)["parameters"]
    assert again["joint3"]["estimate"] == doc["parameters"]["joint3"]["estimate"]


def test_ros1_bags_and_one_mcap_with_vision_msgs_agree(tmp_path):
    groups = yaml.safe_load(DEMO_SCENARIO.read_text())["scenes"]["sample"]["groups"]
    scenes = {"sample": {"count": 8, "poses": [2, 3], "groups": groups}}
    ros1 = simulate(make_scenario(tmp_path, "ros1", scenes=scenes))
    mcap = simulate(make_scenario(tmp_path, "mcap", scenes=scenes,
                                  output={"storage": "mcap", "detection_msg": "vision_msgs", "bags": "single"}))
    a = run_cli(ros1 / "config.yaml", "--no-report")
    b = run_cli(mcap / "config.yaml", "--no-report")
    assert b["data"]["bags"] == 1 and a["data"]["bags"] == 8
    assert a["data"]["scenes"] == b["data"]["scenes"] == 8
    assert a["data"]["landmarks"] == b["data"]["landmarks"]
    for name, p in a["parameters"].items():
        q = b["parameters"][name]
        if p["kind"] == "origin":
            for axis in p["free"]:
                assert q["estimate"][axis] == pytest.approx(p["estimate"][axis], abs=1e-9)
        else:
            assert q["estimate"] == pytest.approx(p["estimate"], abs=1e-9)


def test_lm_and_dogleg_agree_on_demo(tmp_path):
    demo = ROOT / "configs" / "demo.yaml"
    data = yaml.safe_load(demo.read_text())
    estimates = {}
    for method in ("levenberg_marquardt", "dogleg"):
        cfg = dict(data, solver=dict(data["solver"], method=method), output={"dir": str(tmp_path / method)})
        cfg["robot"] = dict(cfg["robot"], urdf=str((demo.parent / data["robot"]["urdf"]).resolve()))
        cfg["bags"] = [dict(b, path=str(demo.parent / b["path"])) for b in data["bags"]]
        path = tmp_path / f"{method}.yaml"
        path.write_text(yaml.safe_dump(cfg))
        doc = run_cli(path, "--no-report")
        estimates[method] = np.array([x for n in doc["covariance"]["names"] for x in [_axis(doc, n)]])
        assert doc["solver"]["status"] == "converged"
    assert np.abs(estimates["dogleg"] - estimates["levenberg_marquardt"]).max() < 1e-6


def _axis(doc: dict, name: str) -> float:
    joint, axis = name.rsplit(".", 1)
    p = doc["parameters"][joint]
    return p["estimate"][axis] if p["kind"] == "origin" else p["estimate"]


def test_outputs_are_complete(calibrated):
    cfg_path, doc, _ = calibrated
    out = config.load(cfg_path).output.dir
    for f in ("calibration.yaml", "calibrated.urdf", "objects.csv", "report.html", "correlation.png",
              "cross_camera_per_scene.png", "scene3d.png", "residuals.png", "estimates.png", "correlation.svg",
              "cross_camera_per_scene.svg", "scene3d.svg", "residuals.svg", "estimates.svg"):
        assert (out / f).is_file(), f
    assert doc["cross_camera"]["after"]["median"] < doc["cross_camera"]["before"]["median"] / 3
    assert doc["inputs"]["urdf"]["sha256"] and len(doc["inputs"]["bags"]) == 8
    assert doc["fg_calib_version"]
    # report.html: one row per calibrated axis, in mm / mrad, the gauge axes marked unobservable
    page = (out / "report.html").read_text()
    rows = re.findall(r"<tr( class=\"weak\")?><td>([\w.]+)</td><td>([+-][\d.]+) (mm|mrad)</td>", page)
    assert [r[1] for r in rows] == doc["covariance"]["names"]
    weak = {r[1] for r in rows if r[0]}
    assert weak == {n for d in doc["unobservable"] for n, c in d["components"].items() if abs(c) > 0.1}
    assert float(rows[0][2]) == pytest.approx(doc["parameters"]["chest_camera_joint"]["estimate"]["x"] * 1000,
                                              abs=1e-3) and rows[0][3] == "mm"
    # shrinkage: the data determine chest x almost entirely; joint 6 (in the gauge) barely
    assert doc["parameters"]["chest_camera_joint"]["shrinkage"]["x"] > 0.9
    assert doc["parameters"]["joint6"]["shrinkage"] < 0.5
    n = len(doc["covariance"]["names"])
    cov = np.array(doc["covariance"]["matrix"])
    assert cov.shape == (n, n) and np.allclose(cov, cov.T)
    rows = (out / "objects.csv").read_text().splitlines()
    assert rows[0] == "scene,landmark,label,x,y,z,sigma,views_chest,views_arm"
    assert len(rows) - 1 == doc["data"]["landmarks"]
    # no temp folders left beside the result
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]


def test_console_script_entry_point(scenario_data):
    """The installed `fgcalib` command (not just main()) works and reports bad input with exit 2."""
    exe = Path(sys.executable).with_name("fgcalib")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "fg_calib.cli"]
    res = subprocess.run(cmd + ["run", str(scenario_data / "nope.yaml")], capture_output=True, text=True)
    assert res.returncode == 2
    assert res.stderr.strip().startswith("error:") and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_tf_source_gives_the_joint_states_result(scenario_data, calibrated):
    """kinematics.source: tf recovers the angles from /tf (published from the nominal URDF at the
    reported angles), so the calibration is the same as from /joint_states."""
    _, doc, _ = calibrated
    bags = sorted(p.name for p in (scenario_data / "scenes").glob("*.bag"))[:8]
    tf_doc = run_cli(with_bags(scenario_data, bags, "train_tf", kinematics={"source": "tf"}), "--no-report")
    for name, p in doc["parameters"].items():
        q = tf_doc["parameters"][name]
        if p["kind"] == "angle":
            assert q["estimate"] == pytest.approx(p["estimate"], abs=1e-7)
        else:
            for axis in p["free"]:
                assert q["estimate"][axis] == pytest.approx(p["estimate"][axis], abs=1e-7)


def test_inspect_demo_config(capsys):
    assert main(["inspect", str(ROOT / "configs" / "demo.yaml"), "--json"]) == 0
    import json

    out = json.loads(capsys.readouterr().out)
    assert out["data"]["landmarks"] == 50 and out["data"]["scenes"] == 11
    assert all(r["consistent"] for r in out["tf"] if r["joint"])  # the sim publishes the nominal URDF
    unobs = out["observability"]["unobservable"]
    assert len(unobs) == 1 and unobs[0]["note"].startswith("structural")
    assert not out["problems"]
    # the terminal view: one row per bag, one row per /tf edge over all bags; --strict passes a clean config
    assert main(["inspect", str(ROOT / "configs" / "demo.yaml"), "--strict"]) == 0
    text = capsys.readouterr().err  # the human report goes to stderr, so --json keeps stdout clean
    assert "11 bag(s)" in text and "over 11 bag(s)" in text and "no problems found" in text
    assert all(text.count(f"scene_{i:03d}.bag") == 1 for i in range(11))
    assert text.count("link1 -> link2") == 1 and "DEVIATES" not in text


def test_same_inputs_give_the_same_outputs(tmp_path):
    """Determinism: two runs on the demo write identical files (timings aside)."""
    demo = ROOT / "configs" / "demo.yaml"
    outs = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        assert main(["run", str(demo), "--out", str(out), "--quiet", "--no-report"]) == 0
        outs.append(out)
    for name in ("calibrated.urdf", "objects.csv"):
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes()
    docs = [yaml.safe_load((o / "calibration.yaml").read_text()) for o in outs]
    for d in docs:
        d.pop("timings_s")
        d["solver"].pop("time_s")
    assert docs[0] == docs[1]


def test_min_score_drops_low_confidence_detections(tmp_path):
    """vision_msgs carry scores; the simulator scores false positives 0.3–0.6 and real ones 0.6–0.99."""
    sim = simulate(make_scenario(tmp_path, "scored", scenes={"sample": dict(
        yaml.safe_load(DEMO_SCENARIO.read_text())["scenes"]["sample"], count=4)},
        output={"storage": "mcap", "detection_msg": "vision_msgs"}))
    truth_fp = yaml.safe_load((sim / "truth.yaml").read_text())
    cfg = with_bags(sim, [p.name for p in (sim / "scenes").iterdir()], "scored",
                    association={"min_score": 0.6})
    doc = run_cli(cfg, "--no-report")
    dropped = {k: v for k, v in doc["data"]["dropped"].items() if "score below 0.6" in k}
    assert dropped and sum(dropped.values()) > 0
    # with the false positives gone before tracking, no flicker tracks are left to drop
    assert not any("fewer than" in k for k in doc["data"]["dropped"])
    assert truth_fp["detector"]["false_positive"] > 0


def test_inspect_flags_a_parameter_no_camera_can_see(tmp_path, capsys):
    demo = ROOT / "configs" / "demo.yaml"
    data = yaml.safe_load(demo.read_text())
    data["robot"]["urdf"] = str((demo.parent / data["robot"]["urdf"]).resolve())
    data["bags"] = [{"path": str((demo.parent / "../data/demo/sim/scenes/scene_00[0-3].bag").resolve())}]
    data["parameters"].append({"joint": "chest_camera_left_joint", "offset": "origin", "free": ["y"]})
    path = tmp_path / "offchain.yaml"
    path.write_text(yaml.safe_dump(data))
    assert main(["inspect", str(path), "--json"]) == 0
    import json

    out = json.loads(capsys.readouterr().out)
    assert out["observability"]["no_effect"] == ["chest_camera_left_joint"]
    assert any("chest_camera_left_joint" in p and "no camera's chain" in p for p in out["problems"])
    # --strict turns the problem into exit 2 and one error: line naming it (after the full report)
    assert main(["inspect", str(path), "--strict"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert [line for line in err if line.startswith("error:")] == err[-1:]
    assert err[-1].startswith(f"error: {path}: parameter chest_camera_left_joint") and "Traceback" not in err
    assert any(line.startswith("problem: parameter chest_camera_left_joint") for line in err)


def test_three_cameras_calibrate_jointly(tmp_path):
    """A third camera (a side stand, added by the scenario's mount) joins the same landmarks: its 6-DoF
    mount is recovered with the rest, and it shrinks nothing else's observability."""
    sc = yaml.safe_load(DEMO_SCENARIO.read_text())
    side = {"name": "side", "frame": "side_camera_link", "topic": "/yolo_side_detection", "fov": [1.9, 1.1],
            "range": [0.3, 2.5], "rate": 15,
            "mount": {"parent": "robot_base_link", "xyz": [0.4, 1.0, 0.6], "rpy": [0.0, 0.6, -1.5708]}}
    truth = {"joint": "side_camera_link_joint", "offset": "origin",
             "value": {"x": -0.01, "y": 0.012, "z": 0.006, "roll": 0.01, "pitch": -0.01, "yaw": 0.015}}
    free = {"joint": "side_camera_link_joint", "offset": "origin", "free": list(AXES)}
    sim = simulate(make_scenario(tmp_path, "three", cameras=sc["cameras"] + [side], truth=sc["truth"] + [truth],
                                 calibrate=sc["calibrate"] + [free], scenes={"sample": dict(sc["scenes"]["sample"],
                                                                                            count=8)}))
    doc = run_cli(sim / "config.yaml", "--no-report")
    assert set(doc["data"]["detections"]) == {"chest", "arm", "side"}
    assert [set(n for n, c in d["components"].items() if abs(c) > 0.1) for d in doc["unobservable"]] == \
        [{"joint6.angle", "arm_camera_joint.roll", "arm_camera_joint.y"}]
    truth_doc = yaml.safe_load((sim / "truth.yaml").read_text())["parameters"]
    checked = observable_vs_truth(doc, truth_doc)
    assert {n for n, *_ in checked} >= {f"side_camera_link_joint.{a}" for a in AXES}
    for name, est, tru, sig in checked:
        assert abs(est - tru) < 3 * sig, f"{name}: {est:.5f} vs truth {tru:.5f} (sigma {sig:.5f})"


def test_residual_breakdown_names_a_corrupted_view():
    """One view moved by 15 cm (a detector glitch): beyond the rejection threshold after the first solve,
    it is left out (re-associated under the solved model, it matches nothing) and calibration.yaml's
    data.dropped names it (scene, camera, label), the calibration stays good, and the per-camera
    whitened RMS combine to the variance factor."""
    from dataclasses import replace

    cfg = config.load(ROOT / "configs" / "demo.yaml")
    prep = pipeline.prepare(cfg)
    lm = prep.assoc.landmarks[7]
    bad = lm.views[0]
    views = list(prep.data.views)
    views[bad] = replace(views[bad], z=views[bad].z + np.array([0.0, 0.15, 0.0]))
    prep = replace(prep, data=replace(prep.data, views=views))
    run = pipeline.calibrate(prep)
    doc = calibration_file.document(run)
    res = doc["residuals"]
    view = views[bad]
    rejected = [k for k in doc["data"]["dropped"] if k.startswith("view unmatched after the re-association")]
    assert len(rejected) == 1
    assert f"scene {view.scene}, {prep.data.cameras[view.camera].name} camera, {view.label}" in rejected[0]
    assert res["worst_views"][0]["whitened_norm"] < 5
    assert res["downweighted"]["count"] <= 0.1 * res["downweighted"]["of"]
    assert np.median(run.cross_after) < 0.005  # the kernel kept the glitch from bending the solution
    n = {c: v["observations"] for c, v in res["per_camera"].items()}
    assert sum(n.values()) == len(run.problem.observations) and set(n) == {"chest", "arm"}
    combined = sum(v["observations"] * v["whitened_rms"] ** 2 for v in res["per_camera"].values()) / sum(n.values())
    assert combined == pytest.approx(res["variance_factor"], rel=1e-9)


def test_inspect_result_dir(calibrated, capsys):
    """`fgcalib inspect RESULT_DIR`: the estimates table, the unobservable direction with its fix, the
    strongest correlations and the per-camera residuals; --json gives calibration.yaml's content."""
    import json

    cfg_path, doc, _ = calibrated
    out = config.load(cfg_path).output.dir
    capsys.readouterr()
    assert main(["inspect", str(out)]) == 0
    text = capsys.readouterr().err
    assert "calibration of" in text and "chest_camera_joint" in text and "strongest correlations:" in text
    assert doc["unobservable"][0]["direction"] in text and doc["unobservable"][0]["suggestion"] in text
    assert "residual RMS per camera: chest" in text and "robust kernel down-weighted" in text
    assert "along the ray" in text and "across" in text
    est = f"{doc['parameters']['joint4']['estimate']:+.5f}"
    assert est in text
    assert main(["inspect", str(out), "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["parameters"]["joint4"] == pytest.approx(doc["parameters"]["joint4"])
    assert again["residuals"]["per_camera"].keys() == doc["residuals"]["per_camera"].keys()


def test_per_camera_noise_reweights_that_camera():
    """Doubling the arm camera's noise (its own noise: keys) halves the square-root information of every
    arm view and leaves the chest views' untouched, and the solve uses it."""
    from dataclasses import replace

    from fg_calib.graph import build_problem

    cfg = config.load(ROOT / "configs" / "demo.yaml")
    prep = pipeline.prepare(cfg)
    n = cfg.noise
    noisy = replace(n, sigma_lateral=2 * n.sigma_lateral, range_a=2 * n.range_a, range_b=2 * n.range_b,
                    view_sigma=2 * n.view_sigma)
    cfg2 = replace(cfg, cameras=tuple(replace(c, noise=noisy) if c.name == "arm" else c for c in cfg.cameras))
    prep2 = replace(prep, cfg=cfg2)
    a = build_problem(cfg, prep.tree, prep.data, prep.assoc, prep.specs)
    b = build_problem(cfg2, prep.tree, prep.data, prep.assoc, prep.specs)
    for (_, v), ia, ib in zip(a.observations, a.noise_sqrt_info, b.noise_sqrt_info):
        scale = 0.5 if prep.data.cameras[prep.data.views[v].camera].name == "arm" else 1.0
        np.testing.assert_allclose(ib, scale * ia, rtol=1e-12)
    base = calibration_file.document(pipeline.calibrate(prep))
    doc = calibration_file.document(pipeline.calibrate(prep2))
    # the arm's views now claim more noise than they show: the fit's variance factor drops
    assert doc["residuals"]["variance_factor"] < 0.8 * base["residuals"]["variance_factor"]
