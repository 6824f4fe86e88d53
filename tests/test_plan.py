"""fgcalib plan: feasibility, the information per pose against central differences, greedy against the
exhaustive optimum and against random poses, --from with a reset mount, the CLI and its bad input."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from fg_calib import config, plan, plancheck, se3
from fg_calib.cli import main
from fg_calib.graph.factors import view_covariance
from fg_calib.robot import Offsets
from fg_calib.sim import load_scenario

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "demo.yaml"
SCENARIO = ROOT / "data" / "demo" / "scenario.yaml"


@pytest.fixture(scope="module")
def demo() -> tuple[config.Config, object, object]:
    cfg = config.load(CONFIG)
    sc = load_scenario(SCENARIO)
    return cfg, sc, plan.scenario_model(sc)


@pytest.fixture(scope="module")
def setup(demo) -> plan.Setup:
    cfg, sc, model = demo
    return plan.prepare(cfg, sc, plan.sample_around(sc, model, 60, 1, 0.3), 6)


def test_information_per_pose_matches_central_differences(demo, setup):
    """One candidate's information = Σ over its landmarks of the Schur complement of JᵀJ, J the whitened
    prediction z(θ, L) = p − ρ·p/‖p‖, p = base_T_c(q; θ)⁻¹·L, differentiated numerically (tree.fk)."""
    cfg, sc, _model = demo
    k = 0
    cand = setup.candidates[setup.feasible[k]]
    tree = setup.tree
    problem = setup.views.problem
    lms = sorted({problem.observations[r][0] for f in setup.views.groups[k] for r in problem.segment_rows[f]})
    assert lms
    n = max(1, round(sc.cameras[0].rate * sc.scenes.duration))

    def predict(theta: np.ndarray, point: np.ndarray, frame: str, radius: float) -> np.ndarray:
        origin, angle, col = {}, {}, 0
        for a in setup.axes:
            joint, ax = a.name.rsplit(".", 1)
            v = theta[col]
            col += 1
            if ax == "angle":
                angle[joint] = v
                continue
            d = origin.get(joint, np.eye(4))
            step = (se3.transform(translation=v * np.eye(3)["xyz".index(ax)]) if ax in "xyz" else
                    se3.transform(rotation=se3.rot_axis(np.eye(3)[("roll", "pitch", "yaw").index(ax)], v)))
            origin[joint] = d @ step
        p = se3.apply(se3.inverse(tree.fk(frame, cand.q, Offsets(origin, angle))), point[None])[0]
        return p - radius * p / np.linalg.norm(p)

    total = np.zeros((len(setup.axes),) * 2)
    h = 1e-6
    for lm in lms:
        point = problem.landmark_positions(problem.initial)[lm]
        rho = problem.fixed_radius[setup.views.labels[lm]]
        zero = np.zeros(len(setup.axes))
        rows = []
        for cam in cfg.cameras:
            z0 = predict(zero, point, cam.frame, rho)
            w = np.linalg.cholesky(np.linalg.inv(view_covariance(cfg.noise, z0, n))).T
            jt = np.column_stack([(predict(h * e, point, cam.frame, rho) - predict(-h * e, point, cam.frame, rho))
                                  / (2 * h) for e in np.eye(len(setup.axes))])
            jl = np.column_stack([(predict(zero, point + h * e, cam.frame, rho)
                                   - predict(zero, point - h * e, cam.frame, rho)) / (2 * h) for e in np.eye(3)])
            rows.append(w @ np.hstack([jt, jl]))
        j = np.vstack(rows)
        full = j.T @ j
        m = len(setup.axes)
        total += full[:m, :m] - full[:m, m:] @ np.linalg.solve(full[m:, m:], full[m:, :m])
    got = setup.infos[k] / setup.views.weight
    scale = np.array([a.prior_sigma for a in setup.axes])
    err = np.abs(scale[:, None] * (got - total) * scale[None, :]).max()
    assert err <= 1e-5 * np.abs(scale[:, None] * total * scale[None, :]).max()


def test_a_plan_never_holds_an_infeasible_pose(demo):
    cfg, sc, model = demo
    raw = plan.sample_candidates(model, 400, 3)  # uniform in the limits: most are infeasible
    # a pose the information would love if it were allowed: the best named pose pushed past a limit
    lo, hi = model.limits["joint2"]
    raw += [("past_limit", dict(sc.poses["low"], joint2=lo - 0.05)), ("low", dict(sc.poses["low"]))]
    raw = [(n, {j: q.get(j, 0.0) for j in model.actuated}) for n, q in raw]
    result = plan.make_plan(cfg, sc, raw, 4)
    assert all(result.candidates[i].problem is None for i in result.chosen)
    assert "past_limit" not in [result.candidates[i].name for i in result.chosen]
    assert any(c.problem and "outside its limits" in c.problem for c in result.candidates)
    grid = plan.region_grid(sc)[0]
    for i in result.chosen:  # re-checked from scratch: limits, clearance, every camera sees the region
        c = result.candidates[i]
        assert plan.check(sc, model, c.name, c.q, grid).problem is None


def test_greedy_near_the_exhaustive_optimum_and_better_than_random(setup):
    small = setup.infos[:14]
    base = setup.score(setup.h0)
    chosen, _ = plan.greedy(small, setup.h0, 3, setup.score)
    greedy_score = setup.score(setup.h0 + sum(small[i] for i in chosen))
    _best, best_score = plan.exhaustive(small, setup.h0, 3, setup.score)
    assert greedy_score <= best_score + 1e-9
    assert greedy_score - base >= 0.95 * (best_score - base)
    planned, _ = plan.greedy(setup.infos, setup.h0, 6, setup.score)
    err = setup.error_mm(planned)
    rng = np.random.default_rng(0)
    random = [setup.error_mm(rng.choice(len(setup.infos), 6, replace=False).tolist()) for _ in range(30)]
    assert sum(err < r for r in random) >= 27


def test_lazy_greedy_equals_plain_greedy(setup):
    chosen, gains = plan.greedy(setup.infos, setup.h0, 5, setup.score)
    h, plain = setup.h0.copy(), []
    for _ in range(5):
        rest = [i for i in range(len(setup.infos)) if i not in plain]
        best = max(rest, key=lambda i: setup.score(h + setup.infos[i]))
        plain.append(best)
        h = h + setup.infos[best]
    assert chosen == plain
    assert all(g > 0 for g in gains)


def test_from_a_result_with_a_reset_mount_informs_that_mount(demo, setup, tmp_path):
    """An earlier result knows everything to 1 mm / 1 mrad; the arm camera mount was bumped (--reset):
    the planned poses shrink its sigma most."""
    cfg, sc, model = demo
    names = [a.name for a in setup.axes]
    cov = np.diag([1e-6] * len(names))  # (1 mm)², (1 mrad)²
    (tmp_path / "calibration.yaml").write_text(yaml.safe_dump(
        {"robot": {}, "parameters": {}, "covariance": {"names": names, "matrix": cov.tolist()}}))
    raw = plan.sample_around(sc, model, 60, 1, 0.3)
    result = plan.make_plan(cfg, sc, raw, 3, result=tmp_path, reset=["arm_camera_joint"])
    ratio = result.sigma_after / result.sigma_before
    mount = [i for i, n in enumerate(names) if n.startswith("arm_camera_joint.") and n != "arm_camera_joint.roll"]
    others = [i for i, n in enumerate(names) if not n.startswith("arm_camera_joint.")]
    assert ratio[mount].max() < ratio[others].min()
    assert result.sigma_before[mount].min() > 0.04  # reset: back at its prior


def test_cli_plans_the_demo_and_simulate_takes_the_plan_back(tmp_path, capsys):
    out = tmp_path / "plan.yaml"
    assert main(["plan", str(CONFIG), "--scenario", str(SCENARIO), "--sample", "40", "--around", "--add", "3",
                 "--out", str(out)]) == 0
    doc = yaml.safe_load(out.read_text())
    assert doc["format"] == plan.FORMAT and len(doc["poses"]) == 3
    assert [p["rank"] for p in doc["poses"]] == [1, 2, 3]
    assert set(doc["poses"][0]["joints"]) == set(doc["joints"])
    assert all(r["after"] < r["before"] for r in doc["sigma"].values())
    assert doc["predicted_error_mm"]["after"] < doc["predicted_error_mm"]["before"]
    assert any(u["structural"] and "no pose can fix it" in u["fix"] for u in doc["unobservable"])
    assert "self-collision not checked" in doc["plan"]["self_collision"]
    printed = capsys.readouterr().err
    assert "poses to record" in printed and "still unobservable" in printed
    sim = tmp_path / "sim"
    assert main(["simulate", str(SCENARIO), "--poses", str(out), "--out", str(sim), "--quiet"]) == 0
    truth = yaml.safe_load((sim / "truth.yaml").read_text())
    assert len(list((sim / "scenes").glob("*.bag"))) == 3, truth.keys()


@pytest.mark.parametrize("case", ["unknown_joint", "too_many", "missing", "not_a_list", "bad_parameter"])
def test_bad_input_exits_2_with_one_error_line(case, tmp_path, capsys):
    cands = tmp_path / "c.yaml"
    args = ["plan", str(CONFIG), "--scenario", str(SCENARIO), "--candidates", str(cands), "--add", "2",
            "--out", str(tmp_path / "p.yaml")]
    if case == "unknown_joint":
        cands.write_text(yaml.safe_dump([{"joint1": 0.1, "jiont2": 0.2}, "above"]))
    elif case == "too_many":
        cands.write_text(yaml.safe_dump(["above", "low"]))
        args[-3] = "5"
    elif case == "not_a_list":
        cands.write_text("just text\n")
    elif case == "bad_parameter":
        cands.write_text(yaml.safe_dump(["above", "low", "from_left"]))
        args += ["--criterion", "A", "--parameters", "chest_camera_jiont"]
    code = main(args)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("error:"), err
    assert {"unknown_joint": "'jiont2'", "too_many": "only 2 of 2", "missing": "does not exist",
            "not_a_list": "expected a non-empty list", "bad_parameter": "did you mean"}[case] in err[0]
    assert not (tmp_path / "p.yaml").exists()


def test_criteria_a_and_error_pick_what_they_minimise(setup):
    chest = [i for i, a in enumerate(setup.axes) if a.name.startswith("chest_camera_joint.")]
    score_a = plan.make_score("A", np.array([a.prior_sigma for a in setup.axes]), np.eye(len(setup.axes)),
                              chest, setup.metric)
    a_pick, _ = plan.greedy(setup.infos, setup.h0, 1, score_a, lazy=False)
    d_pick, _ = plan.greedy(setup.infos, setup.h0, 1, setup.score)

    def chest_var(pick: list[int]) -> float:
        cov = np.linalg.inv(setup.h0 + sum(setup.infos[i] for i in pick))
        return float(np.trace(cov[np.ix_(chest, chest)]))

    assert chest_var(a_pick) <= chest_var(d_pick) + 1e-15
    assert chest_var(a_pick) == pytest.approx(min(chest_var([i]) for i in range(len(setup.infos))))
    assert math.isfinite(chest_var(a_pick))
    # the error criterion: its first pick has the smallest predicted error of all single poses
    score_e = plan.make_score("error", np.ones(len(setup.axes)), np.eye(len(setup.axes)), [], setup.metric)
    e_pick, _ = plan.greedy(setup.infos, setup.h0, 1, score_e, lazy=False)
    assert setup.error_mm(e_pick) == pytest.approx(min(setup.error_mm([i]) for i in range(len(setup.infos))))


@pytest.fixture(scope="module")
def simulated(demo, setup, tmp_path_factory) -> dict[str, list[plancheck.Trial]]:
    """The planned 6 poses recorded with the simulator at 8 seeds and calibrated (`simulate --poses` +
    `run`'s stages), and at the first 3 seeds a random feasible set of 6 and a thesis group (A, B, C)."""
    cfg, sc, model = demo
    chosen, _ = plan.greedy(setup.infos, setup.h0, 6, setup.score)
    q = [setup.candidates[setup.feasible[i]].q for i in range(len(setup.infos))]
    rng = np.random.default_rng(0)
    grid = plan.region_grid(sc)[0]
    specs = [plancheck.TrialSpec(100 + d, "planned", tuple(q[i] for i in chosen)) for d in range(8)]
    for d, group in enumerate("ABC"):
        specs.append(plancheck.TrialSpec(100 + d, "random",
                                         tuple(q[i] for i in plancheck.random_feasible(setup, range(len(q)), 6, rng))))
        thesis = plancheck.group_poses(sc, model, grid, [group], 6, rng)
        specs.append(plancheck.TrialSpec(100 + d, "thesis", tuple(thesis)))
    shared = plancheck.Shared(SCENARIO, tmp_path_factory.mktemp("trials"), tuple(a.name for a in setup.axes))
    out: dict[str, list[plancheck.Trial]] = {"planned": [], "random": [], "thesis": []}
    for spec in specs:
        trial = plancheck.trial_task(shared, spec)
        assert trial.failed is None, trial.failed
        out[spec.label].append(trial)
    return out


def test_planned_poses_beat_random_ones_and_a_thesis_group_in_simulation(demo, setup, simulated):
    """bench/plan.py does 30 draws (paired by seed); here 3: the planned set's held-out error (the
    estimate against the truth over an independent workspace) is below a thesis group's in every draw
    (4-9x apart in the bench) and below the random sets' median."""
    cfg, sc, model = demo
    metric = plancheck.held_out_metric(cfg, sc, model, [a.name for a in setup.axes], n=100)
    err = {k: [plancheck.held_out_error_mm(t.error, metric) for t in v[:3]] for k, v in simulated.items()}
    assert all(p < g for p, g in zip(err["planned"], err["thesis"])), err
    assert np.median(err["planned"]) < np.median(err["random"]), err


def test_the_plans_sigma_matches_the_simulated_spread(setup, simulated):
    """8 simulated noise draws of the planned poses: their spread along the directions the data decide,
    whitened by the plan's posterior covariance, is 1 if the predicted sigma is right. Whitened, the
    p ≈ 14 directions are independent under the prediction, so the pooled ratio's sampling sd is
    1/sqrt(2·p·7) ≈ 0.07: the issue's ±20 % band is ~2.8 sd wide (bench/plan.py, 100 draws: 1.0-1.1).
    Per axis, 8 draws would give a relative sd of 1/sqrt(14) ≈ 0.27 each: the bench prints those."""
    chosen, _ = plan.greedy(setup.infos, setup.h0, 6, setup.score)
    h = sum((setup.infos[i] for i in chosen), np.zeros_like(setup.h0))
    stat = plancheck.whitened_spread(simulated["planned"], setup.h0, h)
    assert stat.directions >= 12 and stat.sd < 0.08
    within = 1.2  # the spread agrees with the plan's sigma within 20 % either way
    assert stat.ratio <= within and stat.ratio * within >= 1.0, stat


@pytest.mark.parametrize("mount", ["chest_camera_joint", "arm_camera_joint"])
def test_cli_from_a_result_with_one_mount_freed_picks_poses_for_that_mount(mount, setup, tmp_path):
    """`fgcalib plan --from RESULT --reset MOUNT`: every axis known to 1 mm / 1 mrad except the bumped
    mount's (back at its prior): the plan's poses shrink that mount's sigma most (its observable axes:
    the arm mount's roll is the structural direction with joint6 and stays at its prior)."""
    names = [a.name for a in setup.axes]
    cov = np.diag([1e-6] * len(names)).tolist()
    (tmp_path / "calibration.yaml").write_text(yaml.safe_dump(
        {"robot": {}, "parameters": {}, "covariance": {"names": names, "matrix": cov}}))
    out = tmp_path / "plan.yaml"
    assert main(["plan", str(CONFIG), "--scenario", str(SCENARIO), "--sample", "40", "--around", "--add", "3",
                 "--from", str(tmp_path), "--reset", mount, "--out", str(out), "--quiet"]) == 0
    doc = yaml.safe_load(out.read_text())
    assert doc["plan"]["from"] == str(tmp_path)
    ratio = {n: s["after"] / s["before"] for n, s in doc["sigma"].items()}
    freed = [n for n in ratio if n.startswith(mount + ".") and n != "arm_camera_joint.roll"]
    others = [n for n in ratio if not n.startswith(mount + ".")]
    assert freed and all(doc["sigma"][n]["before"] > 0.04 for n in freed)  # reset to the prior
    assert max(ratio[n] for n in freed) < 0.3 < min(ratio[n] for n in others), ratio
