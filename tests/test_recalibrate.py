"""fgcalib recalibrate (hold / --keep-covariance / --check) and run --incremental, end to end through
the CLI on simulated data (fg_calib.sim) with known ground truth; plus the joint prior's Jacobian.

Scenarios: the demo robot and truth (data/demo/scenario.yaml), made small (1 s per pose, 10 Hz).
* A: 16 scenes x 3 poses, the robot as calibrated first (the "earlier" result);
* B: 10 new scenes after the chest camera mount moved +0.03 m in y (the thesis's Exp. 4);
* C: 8 new scenes of the unchanged robot.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import gtsam
import numpy as np
import pytest
import yaml

from fg_calib import report, se3
from fg_calib.cli import main
from fg_calib.config import AXES
from fg_calib.graph import keys
from fg_calib.graph.params import ParamSpec
from fg_calib.graph.priors import gaussian_prior_factor
from fg_calib.recalibrate import compose
from fg_calib.robot import KinematicTree, Offsets
from tests.helpers import analytic_jacobian, numeric_jacobian

ROOT = Path(__file__).resolve().parents[1]
DEMO_SCENARIO = ROOT / "data" / "demo" / "scenario.yaml"
DEMO_URDF = ROOT / "data" / "demo" / "robot.urdf"
SHIFT = 0.03  # m, chest camera mount, +y


def _scenario(tmp: Path, name: str, seed: int, scenes: int, poses: int, chest_dy: float = 0.0) -> Path:
    sc = yaml.safe_load(DEMO_SCENARIO.read_text())
    sc["robot"]["urdf"] = str(DEMO_URDF)
    sc["seed"] = seed
    sc["scenes"]["sample"]["count"] = scenes
    sc["scenes"]["sample"]["poses"] = [poses, poses]
    sc["scenes"]["duration"] = 1.0
    for cam in sc["cameras"]:
        cam["rate"] = 10
    chest = next(t for t in sc["truth"] if t.get("joint") == "chest_camera_joint")
    chest["value"]["y"] += chest_dy  # every other true offset stays as it was
    sc["output"]["dir"] = str(tmp / name)
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(sc))
    assert main(["simulate", str(path), "--quiet"]) == 0
    return tmp / name


def _config(sim_dir: Path, name: str = "config", **changes) -> Path:
    """The simulator's config.yaml, with section overrides, saved beside it."""
    cfg = yaml.safe_load((sim_dir / "config.yaml").read_text())
    for key, value in changes.items():
        cfg[key] = dict(cfg.get(key, {}), **value) if isinstance(value, dict) else value
    path = sim_dir / f"{name}.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _load(out: Path) -> dict:
    return yaml.safe_load((out / "calibration.yaml").read_text())


def _flat(params: dict) -> dict[str, float]:
    """Parameter estimates as {joint.axis: value} over the free axes."""
    out = {}
    for name, p in params.items():
        if p["kind"] == "origin":
            for a in p["free"]:
                out[f"{name}.{a}"] = p["estimate"][a]
        else:
            out[name] = p["estimate"]
    return out


def _sigmas(params: dict) -> dict[str, float]:
    out = {}
    for name, p in params.items():
        if p["kind"] == "origin":
            for a in p["free"]:
                out[f"{name}.{a}"] = p["sigma"][a]
        else:
            out[f"{name}.angle"] = p["sigma"]
    return out


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("recal")
    a = _scenario(tmp, "A", seed=1, scenes=16, poses=3)
    b = _scenario(tmp, "B", seed=2, scenes=10, poses=2, chest_dy=SHIFT)
    c = _scenario(tmp, "C", seed=3, scenes=8, poses=2)
    # a tight tolerance, so that the batch solution is converged well below the 1e-6 the ISAM2 test asks
    # (the default 1e-10 relative *error* decrease stops LM with Huber weights at ~1e-5 relative in the
    # parameters, a 1e-4-sigma difference that does not matter statistically but would blur that test)
    cfg_a = _config(a, "tight", solver={"relative_tolerance": 1e-15, "max_iterations": 500})
    out_a = tmp / "out_A"
    assert main(["run", str(cfg_a), "--out", str(out_a), "--no-report", "--quiet"]) == 0
    return {"tmp": tmp, "A": a, "B": b, "C": c, "cfg_a": cfg_a, "out_a": out_a}


# -- the thesis's Exp. 4 ---------------------------------------------------------------------------

def test_exp4_recalibrating_the_moved_link_recovers_the_shift(world, capsys):
    tmp, out_a = world["tmp"], world["out_a"]
    earlier = _load(out_a)
    out = tmp / "out_B_hold"
    assert main(["recalibrate", str(world["B"] / "config.yaml"), "--from", str(out_a),
                 "--free", "chest_camera_joint", "--out", str(out), "--quiet"]) == 0
    doc = _load(out)
    assert doc["mode"] == "hold" and doc["freed"] == ["chest_camera_joint"]
    assert doc["parent"]["result"] == str(out_a) and len(doc["parent"]["sha256"]) == 64
    chest = doc["parameters"]["chest_camera_joint"]
    assert chest["held"] is False
    # recovered shift = total estimate minus the earlier estimate (what Exp. 4 measures)
    shift = {a: chest["estimate"][a] - earlier["parameters"]["chest_camera_joint"]["estimate"][a] for a in "xyz"}
    assert abs(shift["y"] - SHIFT) < 1e-3, shift
    assert abs(shift["x"]) < 2e-3 and abs(shift["z"]) < 2e-3, shift  # no spurious change (~3 sigma)
    assert chest["change"]["y"] == pytest.approx(shift["y"], abs=1e-12)  # no rotation on this mount
    # every other parameter is held at exactly its earlier estimate, with its earlier sigma
    for name, p in doc["parameters"].items():
        if name != "chest_camera_joint":
            assert p["held"] is True
            assert p["estimate"] == earlier["parameters"][name]["estimate"]
            assert p["sigma"] == earlier["parameters"][name]["sigma"]
    # report.html flags the held axes (the three freed chest axes carry no flag)
    page = (out / "report.html").read_text()
    assert page.count("<td>held</td>") == 12 and "<td>chest_camera_joint.y</td>" in page
    # the propagated sigma includes the held parameters' uncertainty, so it exceeds the conditional one
    assert chest["sigma"]["y"] > chest["sigma_given_held"]["y"] > 0
    cov = np.array(doc["covariance"]["matrix"])
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    # calibrated.urdf is the ORIGINAL URDF with the total offsets: its FK equals the totals' FK
    nominal = KinematicTree.load(world["B"] / "nominal.urdf")
    calibrated = KinematicTree.load(out / "calibrated.urdf")
    totals = _offsets(doc["parameters"])
    q = {f"joint{i}": 0.1 * i for i in range(1, 7)}
    for frame in ("chest_camera_link", "arm_camera_link"):
        # up to the locked axes' ~1e-12 (the locked prior's), which calibrated.urdf writes as exactly 0
        assert np.allclose(calibrated.fk(frame, q), nominal.fk(frame, q, totals), atol=1e-10)

    # contrast: a full recalibration on the same new data spreads the change over many links
    full = tmp / "out_B_full"
    assert main(["run", str(world["B"] / "config.yaml"), "--out", str(full), "--no-report", "--quiet"]) == 0
    e, f, h = _flat(earlier["parameters"]), _flat(_load(full)["parameters"]), _flat(doc["parameters"])
    truth_b = yaml.safe_load((world["B"] / "truth.yaml").read_text())["parameters"]
    truth_a = yaml.safe_load((world["A"] / "truth.yaml").read_text())["parameters"]
    with capsys.disabled():
        print(f"\nExp. 4 (chest camera mount moved +{SHIFT} m in y), change vs the earlier estimate:")
        print(f"  {'parameter':26s} {'recalibrate':>12s} {'full run':>10s} {'truth':>8s}")
        for k in e:
            joint, _, axis = k.partition(".")
            ta, tb = truth_a[joint]["estimate"], truth_b[joint]["estimate"]
            dt = (tb[axis] - ta[axis]) if axis else (tb - ta)
            print(f"  {k:26s} {h[k] - e[k]:+12.5f} {f[k] - e[k]:+10.5f} {dt:+8.3f}")
        others = max(abs(f[k] - e[k]) for k in e if not k.startswith("chest_camera_joint"))
        print(f"  recalibrate: chest y shift error {1000 * (shift['y'] - SHIFT):+.2f} mm "
              f"(sigma {1000 * chest['sigma']['y']:.2f} mm, {1000 * chest['sigma_given_held']['y']:.2f} mm given "
              f"the held ones); full run: chest y error "
              f"{1000 * (f['chest_camera_joint.y'] - e['chest_camera_joint.y'] - SHIFT):+.2f} mm, "
              f"other parameters moved by up to {others:.4f}")


def test_hold_mode_report_draws_the_correlation_of_calibration_yaml(world, monkeypatch):
    """correlation.png shows the held parameters' correlations too: the matrix calibration.yaml writes,
    not the freed-only posterior of the run (a bug once)."""
    drawn = {}

    def capture(names, matrix, path):
        drawn.update(names=names, matrix=np.array(matrix))

    monkeypatch.setattr(report, "plot_correlation", capture)
    out = world["tmp"] / "out_B_hold_report"
    assert main(["recalibrate", str(world["B"] / "config.yaml"), "--from", str(world["out_a"]),
                 "--free", "chest_camera_joint", "--out", str(out), "--quiet"]) == 0
    corr = _load(out)["correlation"]
    assert drawn["names"] == corr["names"] and len(corr["names"]) > 3  # the held axes are in it
    np.testing.assert_array_equal(drawn["matrix"], np.array(corr["matrix"]))


def _offsets(params: dict) -> Offsets:
    origin, angle = {}, {}
    for p in params.values():
        if p["kind"] == "origin":
            est = p["estimate"]
            origin[p["joint"]] = se3.xyz_rpy_to_matrix([est[a] for a in AXES[:3]], [est[a] for a in AXES[3:]])
        else:
            angle[p["joint"]] = p["estimate"]
    return Offsets(origin, angle)


# -- --check -------------------------------------------------------------------------------------

def test_check_names_the_moved_link_and_passes_the_unchanged_robot(world, capsys):
    tmp, out_a = world["tmp"], world["out_a"]
    out = tmp / "check_B"
    capsys.readouterr()
    assert main(["recalibrate", str(world["B"] / "config.yaml"), "--from", str(out_a), "--check",
                 "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "inconsistent" in printed and "most likely moved: chest_camera_joint" in printed
    check = yaml.safe_load((out / "check.yaml").read_text())
    assert check["test"]["verdict"] == "inconsistent" and check["test"]["p_value"] < 1e-6
    assert check["most_likely_moved"]["joint"] == "chest_camera_joint"
    assert check["most_likely_moved"]["explains_the_data"] is True
    links = {t["joint"]: t for t in check["links"]}
    assert set(links) == {"chest_camera_joint", "arm_camera_joint"} | {f"joint{i}" for i in range(1, 7)}
    assert sum(t["consistent_when_freed"] for t in links.values()) == 1
    assert links["chest_camera_joint"]["change"]["chest_camera_joint"]["y"] == pytest.approx(SHIFT, abs=2e-3)

    assert main(["recalibrate", str(world["C"] / "config.yaml"), "--from", str(out_a), "--check"]) == 0
    same = capsys.readouterr().out
    assert ": consistent" in same and "most likely" not in same
    assert not (world["C"] / "out").exists()  # no --out: printed only
    assert main(["recalibrate", str(world["C"] / "config.yaml"), "--from", str(out_a), "--check",
                 "--out", str(tmp / "check_C"), "--quiet"]) == 0
    ok = yaml.safe_load((tmp / "check_C" / "check.yaml").read_text())["test"]
    with capsys.disabled():
        print(f"\n--check: moved chest (B): p = {check['test']['p_value']:.3g}, "
              f"statistic/dof {check['test']['statistic_per_dof']:.1f}; freeing chest_camera_joint: p = "
              f"{links['chest_camera_joint']['p_value']:.3g}; next best drop "
              f"{sorted(t['drop'] for t in links.values())[-2]:.0f} vs {links['chest_camera_joint']['drop']:.0f}")
        print(f"--check: unchanged robot (C): p = {ok['p_value']:.3g} (plain chi2 as if the earlier estimates "
              f"were exact: {ok['p_value_plain']:.3g}), statistic/dof {ok['statistic_per_dof']:.2f}, "
              f"expected excess {ok['expected_excess']:.1f} on {ok['dof']} dof")
    assert ok["verdict"] == "consistent" and ok["p_value"] > 0.01


# -- --keep-covariance ---------------------------------------------------------------------------

def test_keep_covariance_on_the_same_data_twice_shrinks_every_observable_sigma(world, capsys):
    tmp, out_a = world["tmp"], world["out_a"]
    earlier = _load(out_a)
    out = tmp / "out_AA"
    assert main(["recalibrate", str(world["cfg_a"]), "--from", str(out_a), "--keep-covariance",
                 "--out", str(out), "--no-report", "--quiet"]) == 0
    doc = _load(out)
    assert doc["mode"] == "keep_covariance" and doc["freed"] == []
    s0, s1 = _sigmas(earlier["parameters"]), _sigmas(doc["parameters"])
    e0, e1 = _flat(earlier["parameters"]), _flat(doc["parameters"])
    in_null = {n for d in earlier["unobservable"] for n, c in d["components"].items() if abs(c) >= 0.05}
    ratios = {k: s1[k] / s0[k] for k in s0}
    with capsys.disabled():
        print("\n--keep-covariance, same data twice: sigma ratio (twice / once)")
        print("  " + ", ".join(f"{k} {r:.3f}" for k, r in ratios.items()))
        print(f"  unobservable (not expected to shrink): {sorted(in_null)}")
    observable = [k for k in s0 if k not in in_null]
    assert len(observable) >= 10
    for k in observable:  # smaller (those correlated with a null direction by less than 1/sqrt(2))
        assert ratios[k] < 0.999, (k, ratios[k])
    # data-dominated axes: twice the information, sigma / sqrt(2)
    for k in ["chest_camera_joint.x", "chest_camera_joint.y", "chest_camera_joint.z"] + \
             [f"joint{i}.angle" for i in range(1, 6)]:
        assert ratios[k] == pytest.approx(2**-0.5, abs=0.01), (k, ratios[k])
    for k in in_null:
        if k in ratios:  # the prior decides these: no new information, no shrinking
            assert ratios[k] == pytest.approx(1.0, abs=0.01)
    for k, v in e0.items():  # the same data again moves nothing beyond noise
        name = k if k in s0 else f"{k}.angle"
        assert abs(e1[k] - v) < 0.2 * s0[name]


# -- ISAM2 ---------------------------------------------------------------------------------------

def test_incremental_isam2_matches_batch(world, capsys):
    out = world["tmp"] / "out_A_isam2"
    assert main(["run", str(world["cfg_a"]), "--incremental", "--out", str(out), "--no-report", "--quiet"]) == 0
    batch, inc = _load(world["out_a"]), _load(out)
    assert inc["solver"]["method"] == "isam2" and inc["solver"]["status"] == "converged"
    per_scene = inc["solver"]["updates_per_scene"]
    assert len(per_scene) == inc["data"]["scenes"] >= 10 and all(u["updates"] == 1 for u in per_scene)
    xb, xi = _flat(batch["parameters"]), _flat(inc["parameters"])
    rel = {k: abs(xi[k] - xb[k]) / abs(xb[k]) for k in xb}
    worst = max(rel, key=rel.get)
    with capsys.disabled():
        print(f"\nISAM2 over {len(per_scene)} scenes ({inc['solver']['final_updates']} final updates) vs batch LM: "
              f"max relative difference {rel[worst]:.2e} ({worst})")
    assert rel[worst] < 1e-6
    assert inc["residuals"]["variance_factor"] == pytest.approx(batch["residuals"]["variance_factor"], rel=1e-6)
    assert np.allclose(np.array(inc["covariance"]["matrix"]), np.array(batch["covariance"]["matrix"]), rtol=1e-4,
                       atol=1e-12)


# -- bad input -----------------------------------------------------------------------------------

def _fails(capsys, argv: list[str], *needles: str) -> str:
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def test_bad_inputs_exit_2_with_one_error_line(world, tmp_path, capsys):
    out_a, b = world["out_a"], world["B"]
    out = tmp_path / "never"
    base = ["recalibrate", str(b / "config.yaml"), "--out", str(out)]
    # a result from another robot
    other = tmp_path / "other_robot"
    shutil.copytree(out_a, other)
    doc = _load(other)
    doc["robot"]["name"] = "some_other_arm"
    (other / "calibration.yaml").write_text(yaml.safe_dump(doc))
    _fails(capsys, base + ["--from", str(other), "--free", "chest_camera_joint"], "some_other_arm", "robot")
    # another parameter set (the chest mount frees x, y only; joint6 dropped)
    params = yaml.safe_load((b / "config.yaml").read_text())["parameters"]
    params[0]["free"] = ["x", "y"]
    params[1]["joints"] = params[1]["joints"][:5]
    cfg = _config(b, "fewer", parameters=params)
    _fails(capsys, ["recalibrate", str(cfg), "--from", str(out_a), "--free", "chest_camera_joint", "--out", str(out)],
           "another parameter set", "joint6", "chest_camera_joint frees [x, y]")
    # an unknown joint, a joint without a parameter, no --free at all
    _fails(capsys, base + ["--from", str(out_a), "--free", "chest_camera_jiont"], "did you mean 'chest_camera_joint'")
    _fails(capsys, base + ["--from", str(out_a), "--free", "chest_stand_joint"], "has no configured parameter")
    _fails(capsys, base + ["--from", str(out_a)], "--free")
    # a missing result folder, a folder without calibration.yaml
    _fails(capsys, base + ["--from", str(tmp_path / "nowhere"), "--free", "chest_camera_joint"], "no such folder")
    (tmp_path / "empty").mkdir()
    _fails(capsys, base + ["--from", str(tmp_path / "empty"), "--free", "chest_camera_joint"], "calibration.yaml")
    # writing over the earlier result
    _fails(capsys, ["recalibrate", str(b / "config.yaml"), "--from", str(out_a), "--free", "chest_camera_joint",
                    "--out", str(out_a), "--quiet"], "earlier result")
    assert (out_a / "calibration.yaml").is_file()
    _fails(capsys, base + ["--from", str(out_a), "--check", "--keep-covariance"], "--check")
    # the earlier calibrated.urdf as the robot: the earlier offsets would be applied twice
    cfg = _config(b, "drop_in", robot={"urdf": str(out_a / "calibrated.urdf")})
    _fails(capsys, ["recalibrate", str(cfg), "--from", str(out_a), "--free", "chest_camera_joint", "--out", str(out)],
           "applied twice")
    # nothing associates under the earlier calibration: the run's message (pipeline.prepare), saying so
    cfg = _config(b, "no_gate", association={"gate": 1e-6})
    _fails(capsys, ["recalibrate", str(cfg), "--from", str(out_a), "--free", "chest_camera_joint", "--out", str(out)],
           "no object was seen by two cameras", "under the earlier calibration", "association.gate")
    assert not out.exists()
    assert not list(tmp_path.glob(".never*"))


# -- building blocks -----------------------------------------------------------------------------

def _spec(index: int, joint: str, kind: str, free: tuple[str, ...]) -> ParamSpec:
    key = keys.O(index) if kind == "origin" else keys.A(index)
    rot = np.array([a in ("roll", "pitch", "yaw") for a in free])
    return ParamSpec(index, joint, kind, free, key, joint, np.where(rot, 0.39, 0.05),
                     np.where(rot, 0.39, 0.05), "fixed" if kind == "origin" else "revolute")


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("locked_sigma", [1.0, 1e-7])
def test_gaussian_prior_jacobian(seed, locked_sigma):
    rng = np.random.default_rng(seed)
    specs = [_spec(0, "a", "origin", ("x", "y", "z")), _spec(1, "b", "angle", ("angle",)),
             _spec(2, "c", "origin", AXES), _spec(3, "d", "origin", ("y", "yaw"))]
    n = sum(len(s.free) for s in specs)
    values = gtsam.Values()
    for s in specs:
        if s.kind == "origin":
            values.insert(s.key, gtsam.Pose3.Expmap(np.concatenate([rng.normal(0, 0.2, 3), rng.normal(0, 0.05, 3)])))
        else:
            values.insert(s.key, np.array([rng.normal(0, 0.1)]))
    a = rng.normal(size=(n, n))
    cov = a @ a.T * 1e-4 + np.eye(n) * 1e-5
    f = gaussian_prior_factor(specs, rng.normal(0, 0.05, n), cov, locked_sigma)
    ja, jn = analytic_jacobian(f, values), numeric_jacobian(f, values, eps=1e-7)
    assert ja.shape == jn.shape == (n + 3 + 0 + 0 + 4, 6 + 1 + 6 + 6)
    scale = np.abs(ja).max(axis=1, keepdims=True) + 1e-12  # locked rows are ~1/locked_sigma
    assert np.abs((ja - jn) / scale).max() < 1e-5


def test_gaussian_prior_is_the_mahalanobis_distance():
    spec = _spec(0, "a", "origin", AXES)
    x = np.array([0.01, -0.02, 0.03, 0.004, 0.005, -0.006])
    values = gtsam.Values()
    values.insert(spec.key, gtsam.Pose3.Expmap(x))
    mean = np.zeros(6)
    cov = np.diag([0.01, 0.02, 0.03, 0.001, 0.002, 0.003]) ** 2
    f = gaussian_prior_factor([spec], mean, cov)
    local = x[[3, 4, 5, 0, 1, 2]]  # config axes order: x y z roll pitch yaw
    assert 2 * f.error(values) == pytest.approx(local @ np.linalg.solve(cov, local), rel=1e-9)


def test_compose_is_exact_for_fk():
    """FK of the model with the earlier offsets baked in, plus a change, equals FK with the totals,
    including a joint with both an origin and an angle offset."""
    tree = KinematicTree.load(DEMO_URDF)
    rng = np.random.default_rng(0)

    def pose():
        return se3.xyz_rpy_to_matrix(rng.normal(0, 0.02, 3), rng.normal(0, 0.05, 3))

    parent = Offsets({"arm_camera_joint": pose(), "joint3": pose(), "chest_camera_joint": pose()},
                     {"joint3": 0.03, "joint5": -0.02})
    change = Offsets({"joint3": pose(), "arm_camera_joint": pose()}, {"joint3": -0.01, "joint1": 0.02})
    totals = compose(tree, parent, change)
    baked = tree.with_offsets(parent)
    for _ in range(5):
        q = {f"joint{i}": float(rng.uniform(-1.5, 1.5)) for i in range(1, 7)}
        for frame in ("arm_camera_link", "chest_camera_link"):
            assert np.allclose(baked.fk(frame, q, change), tree.fk(frame, q, totals), atol=1e-12)
