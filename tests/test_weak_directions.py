"""Weak directions (docs/model.md, "Observability"): a rig whose data leave one combination mostly to
the prior, without making it null.

The rig: a stand camera on the base, and a head camera on pan → pan → tilt, the two pan axes parallel
and 3 cm apart. Turning the first pan by ε and the second by −ε leaves the camera's orientation alone
and moves it by 3 cm·ε, which the head camera's mount translation absorbs exactly when the second pan
and the tilt never move; the poses move them a little (±0.2 rad), so the data see the combination
only weakly.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from fg_calib import analysis, se3
from fg_calib.cli import main
from fg_calib.graph import build_problem, parameter_specs
from fg_calib.observations import view_point_base
from fg_calib.robot import KinematicTree, Offsets
from tests.synth import make_config, synth_dataset
from tests.test_sim import scenario

URDF = """<robot name="pan_pan">
<link name="base_link"/><link name="stand_camera_link"/><link name="pan1_link"/><link name="pan2_link"/>
<link name="tilt_link"/><link name="head_camera_link"/>
<joint name="stand_camera_joint" type="fixed"><parent link="base_link"/><child link="stand_camera_link"/>
  <origin xyz="0.0 0.8 1.1" rpy="0 0.36 -0.85"/></joint>
<joint name="pan1" type="revolute"><parent link="base_link"/><child link="pan1_link"/>
  <origin xyz="0 0 1.2" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
<joint name="pan2" type="revolute"><parent link="pan1_link"/><child link="pan2_link"/>
  <origin xyz="0.03 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
<joint name="tilt" type="revolute"><parent link="pan2_link"/><child link="tilt_link"/>
  <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
<joint name="head_camera_joint" type="fixed"><parent link="tilt_link"/><child link="head_camera_link"/>
  <origin xyz="0.05 0 0.05" rpy="0 0 0"/></joint>
</robot>
"""
# the three angle offsets and the head camera's 6-DoF mount: besides the weak pan/pan direction, a
# structural gauge (the mount's pitch absorbs the tilt offset, tilt being the first joint above it)
PARAMETERS = [{"joints": ["pan1", "pan2", "tilt"], "offset": "angle"},
              {"joint": "head_camera_joint", "offset": "origin"}]
FRONT = {"pan1": 0.0, "pan2": 0.0, "tilt": 0.6}
SPREAD = {"pan1": 0.5, "pan2": 0.2, "tilt": 0.2}
WEAK = {"pan1.angle", "pan2.angle"}  # the weak direction's main axes (|component| > 0.5)
GAUGE = {"tilt.angle", "head_camera_joint.pitch"}


def _main_axes(d: dict) -> set[str]:
    return {n for n, c in d["components"].items() if abs(c) > 0.5}


@pytest.fixture
def urdf(tmp_path):
    path = tmp_path / "pan_pan.urdf"
    path.write_text(URDF)
    return path


def test_parallel_pans_are_weak_not_null_and_the_effect_is_the_objects_shift(urdf):
    tree = KinematicTree.load(urdf)
    cfg = make_config(PARAMETERS, urdf=urdf,
                      cameras=[{"name": "stand", "frame": "stand_camera_link", "topic": "/s"},
                               {"name": "head", "frame": "head_camera_link", "topic": "/h"}])
    rng = np.random.default_rng(0)
    scenes = []
    for _ in range(4):
        poses = [{j: FRONT[j] + rng.uniform(-SPREAD[j], SPREAD[j]) for j in FRONT} for _ in range(3)]
        objects = np.column_stack([rng.uniform(0.5, 0.9, 5), rng.uniform(-0.3, 0.3, 5), np.full(5, 0.735)])
        scenes.append((poses, objects))
    data, assoc = synth_dataset(tree, cfg, scenes)
    problem = build_problem(cfg, tree, data, assoc, parameter_specs(cfg, tree))
    values = problem.initial
    obs = analysis.observability(problem, values, analysis.posterior(problem, values), tree)

    assert [_main_axes(d.as_dict()) for d in obs.unobservable] == [GAUGE]
    assert obs.unobservable[0].kind == "structural"
    assert len(obs.weak) == 1
    weak = obs.weak[0]
    assert _main_axes(weak.as_dict()) == WEAK and weak.kind == "weak"
    # the data see it (far above rounding), yet leave it mostly to the prior; the former rule
    # (eigenvalue below 1) would not have listed it
    assert weak.eigenvalue > 1.0 and weak.eigenvalue < 24.0  # 24 = 1/0.2² − 1: a σ ratio above 0.2
    assert weak.eigenvalue > 1e6 * obs.eigenvalues[0]
    assert weak.sigma_ratio == pytest.approx(1.0 / np.sqrt(1.0 + weak.eigenvalue), rel=1e-6)
    assert 0.2 < weak.sigma_ratio < 1.0
    print(f"weak: eigenvalue {weak.eigenvalue:.3g}, sigma ratio {weak.sigma_ratio:.3f}, "
          f"effect {weak.effect_mm:.3f} mm, shift {weak.shift_mm:.3f} mm; gauge eigenvalue {obs.eigenvalues[0]:.2e}")

    # the effect by finite differences through the robot model: move the offsets by ±ε·(1σ along the
    # direction) and push each view's measurement through its camera chain
    axes = [a.name for a in obs.axes]
    sigma = np.array([a.prior_sigma for a in obs.axes])

    def estimates(step: np.ndarray) -> np.ndarray:
        x = dict(zip(axes, step))
        xi = np.array([x[f"head_camera_joint.{a}"] for a in ("roll", "pitch", "yaw", "x", "y", "z")])
        angle = float(np.linalg.norm(xi[:3]))
        mount = se3.transform(se3.rot_axis(xi[:3] / angle, angle) if angle else None, xi[3:])
        offsets = Offsets({"head_camera_joint": mount}, {j: x[f"{j}.angle"] for j in ("pan1", "pan2", "tilt")})
        return np.array([view_point_base(data.views[v], data.cameras[data.views[v].camera], tree, offsets, 0.0)
                         for _, v in problem.observations])

    for d in (weak, obs.unobservable[0]):
        vec = np.array([d.components.get(n, 0.0) for n in axes])
        step, eps = sigma * vec * d.sigma_ratio, 1e-6
        moved = (estimates(eps * step) - estimates(-eps * step)) / (2 * eps)
        effect = shift = 0.0
        for lm in {lm for lm, _ in problem.observations}:
            p = moved[[i for i, (m, _) in enumerate(problem.observations) if m == lm]]
            effect = max(effect, max(np.linalg.norm(a - b) for a in p for b in p))
            shift = max(shift, float(np.linalg.norm(p.mean(axis=0))))
        # the same step through the factors' Jacobians: equal to rounding
        landmarks = np.array([lm for lm, _ in problem.observations])
        by_jacobian = analysis.object_effect(analysis.object_jacobians(problem, values, obs.axes), landmarks, step)
        np.testing.assert_allclose(by_jacobian, (1000 * effect, 1000 * shift), rtol=1e-5, atol=1e-6)
        # the direction's own figures use its full eigenvector (components below 1e-3 are not written)
        assert d.effect_mm == pytest.approx(1000 * effect, rel=0.05, abs=1e-6)
        assert d.shift_mm == pytest.approx(1000 * shift, rel=0.05, abs=1e-6)
    assert weak.effect_mm > 0.1 and "harmless" not in weak.effect
    assert obs.unobservable[0].effect_mm < 1e-6 and obs.unobservable[0].effect.startswith("harmless for the objects")


def test_weak_direction_in_calibration_yaml_and_inspect(tmp_path, urdf, capsys):
    """Simulated bags of the rig: run lists the direction in weakly_observable (not unobservable) with
    its sigma ratio and effect, the summary warns about it, and both inspect views print it."""
    path = scenario(
        tmp_path, "pan_pan.yaml",
        robot={"urdf": str(urdf), "base_frame": "base_link"},
        cameras=[{"name": "stand", "frame": "stand_camera_link", "topic": "/chest", "fov": [1.9, 1.1],
                  "range": [0.3, 2.5], "rate": 10},
                 {"name": "head", "frame": "head_camera_link", "topic": "/arm", "fov": [1.5, 1.0],
                  "range": [0.1, 2.0], "rate": 10}],
        truth=[{"joints": ["pan1", "pan2"], "offset": "angle", "value": [0.01, -0.012]},
               {"joint": "head_camera_joint", "offset": "origin",
                "value": {"x": 0.006, "y": -0.005, "z": 0.004, "pitch": 0.01}}],
        calibrate=PARAMETERS,
        poses={"front": FRONT},
        scenes={"explicit": None, "sample": {"count": 4, "poses": 3, "groups": {"A": {"centre": "front",
                                                                                       "spread": SPREAD}}},
                "duration": 0.6, "move_time": 0.4, "settle": 0.1, "min_visible": 2, "max_tries": 2000,
                "clearance": 0.0},
        objects={"classes": {"apple": {"radius": 0.035, "count": [4, 5]}},
                 "region": {"x": [0.5, 0.9], "y": [-0.3, 0.3], "table_height": 0.7}},
        detector={"surface": True}, seed=7)
    sim, res = tmp_path / "sim", tmp_path / "res"
    assert main(["simulate", str(path), "--out", str(sim), "--quiet"]) == 0
    assert main(["run", str(sim / "config.yaml"), "--out", str(res)]) == 0
    summary = capsys.readouterr().err
    doc = yaml.safe_load((res / "calibration.yaml").read_text())
    assert [_main_axes(d) for d in doc["unobservable"]] == [GAUGE]
    assert [_main_axes(d) for d in doc["weakly_observable"]] == [WEAK]
    weak = doc["weakly_observable"][0]
    assert 0.2 < weak["sigma_ratio"] < 1.0 and 1.0 < weak["eigenvalue"] < 24.0
    assert np.isfinite(weak["effect_mm"]) and np.isfinite(weak["shift_mm"]) and weak["effect"]
    assert doc["unobservable"][0]["effect"].startswith("harmless for the objects")
    print(f"run: eigenvalue {weak['eigenvalue']:.3g}, sigma ratio {weak['sigma_ratio']:.3f}, "
          f"effect {weak['effect_mm']:.3f} mm, shift {weak['shift_mm']:.3f} mm")
    line = f"{weak['direction']} (posterior/prior σ {weak['sigma_ratio']:.2f}"
    assert "mostly to the prior" in summary and line in summary

    assert main(["inspect", str(res)]) == 0
    assert f"weak: {line}" in capsys.readouterr().err
    assert main(["inspect", str(sim / "config.yaml")]) == 0
    out = capsys.readouterr().err
    # at the nominal model the numbers differ slightly from the solution's; the same direction is weak
    assert "weak: " in out and "pan1.angle" in out.split("weak: ", 1)[1].splitlines()[0]
    assert "posterior/prior σ" in out
