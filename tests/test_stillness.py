"""Still segments under encoder jitter (fg_calib.stillness): one view per object and hold while the arm
is still, real moves split, the measured jitter reported. Small simulated scenes; under ~15 s."""

from __future__ import annotations

import copy
import dataclasses
import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml

from fg_calib import config
from fg_calib.console import joint_jitter_line
from fg_calib.observations import Dataset, load_dataset
from fg_calib.robot import KinematicTree
from fg_calib.sim import simulate
from fg_calib.stillness import Jitter, analyse, pieces, quantisation_step, segments
from tests.test_sim import ABOVE, BASE, LEFT

TICK = 2 * math.pi / 4096  # a 4096-tick encoder
RIGHT = {"joint1": -0.86, "joint2": -0.70, "joint3": 0.49, "joint4": 0.36, "joint5": 1.28, "joint6": -0.88}


def _nudged(pose: dict[str, float], joint: str, by: float) -> dict[str, float]:
    return {**pose, joint: pose[joint] + by}


def _simulate(tmp_path: Path, sigma: float, step: float, move: float) -> tuple[config.Config, int, list[int]]:
    """Simulate six scenes (the last one a hold, a move of ``move`` rad on joint2, a hold) with the given
    joint jitter and encoder step; (the config, the false positives written, poses per scene)."""
    data = copy.deepcopy(BASE)
    data["poses"] = {"above": ABOVE, "left": LEFT, "right": RIGHT, "nudged": _nudged(ABOVE, "joint2", move)}
    data["scenes"] = {**data["scenes"], "duration": 1.5, "move_time": 0.6,
                      "explicit": [{"poses": ["above", "left"]}, {"poses": ["left", "right"]},
                                   {"poses": ["right", "above"]}, {"poses": ["above", "right", "left"]},
                                   {"poses": ["left"]}, {"poses": ["above", "nudged"]}]}
    data["noise"] = {**data["noise"], "joint_sigma": sigma, "joint_step": step}
    path = tmp_path / f"scenario_{sigma:g}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    res = simulate(path, tmp_path / f"sim_{sigma:g}")
    poses = [len(s["poses"]) for s in data["scenes"]["explicit"]]
    return config.load(res.config), sum(res.false_positives.values()), poses


def _load(cfg: config.Config, stillness: str = "auto") -> Dataset:
    cfg = dataclasses.replace(cfg, kinematics=dataclasses.replace(cfg.kinematics, stillness=stillness))
    return load_dataset(cfg, KinematicTree.load(cfg.robot.urdf, cfg.robot.base_frame))


def _flicker(ds: Dataset) -> int:
    return sum(n for reason, n in ds.dropped.items() if "flicker" in reason)


def _check_one_view_per_hold(ds: Dataset, poses: list[int]) -> None:
    arm = next(i for i, c in enumerate(ds.cameras) if c.joints)
    for scene, n_poses in enumerate(poses):
        mine = [v for v in ds.views if v.scene == scene and v.camera == arm]
        assert len({v.segment for v in mine}) == n_poses, f"scene {scene}: segments with views"
        for seg in {v.segment for v in mine}:  # one track per object: no two views of one object
            z = np.array([v.z for v in mine if v.segment == seg])
            d = np.linalg.norm(z[:, None] - z[None], axis=2) + np.eye(len(z))
            assert d.min() > 0.05, f"scene {scene} segment {seg}: one object twice"
    chest = [v for v in ds.views if not ds.cameras[v.camera].joints]
    assert {v.segment for v in chest} == {0}


@pytest.mark.parametrize("sigma, move", [(5e-4, 2e-3), (1.5e-3, 5e-3)])
def test_one_view_per_hold_under_quantised_jitter(tmp_path, sigma, move):
    """Encoder jitter (quantised at 4096 ticks) does not fragment a hold; the smallest move the data can
    tell from the jitter (module docstring of stillness: max(floor, step) and K_SIGMA standard errors of
    the two holds' means; 1.5 s holds at 20 Hz) still splits; the jitter is measured within 20 %."""
    cfg, false_positives, poses = _simulate(tmp_path, sigma, TICK, move)
    ds = _load(cfg)
    _check_one_view_per_hold(ds, poses)
    assert _flicker(ds) <= false_positives + 0.01 * len(ds.views)
    for joint, jit in ds.joint_jitter.items():
        assert jit.step == pytest.approx(TICK, rel=1e-9), joint
        assert jit.sigma == pytest.approx(sigma, rel=0.2), joint


@pytest.mark.parametrize("step", [0.0, TICK])
def test_fixed_tolerance_fragments_the_same_data(tmp_path, step):
    """The rule before `auto` on 5e-4 rad of jitter: holds fragment into more segments than there are holds
    (white jitter), or into pieces too short for a view (quantised: every tick change is a new segment);
    kinematics.stillness: fixed keeps that rule."""
    cfg, _, poses = _simulate(tmp_path, 5e-4, step, 2e-3)
    auto, fixed = _load(cfg), _load(cfg, "fixed")
    arm = next(i for i, c in enumerate(fixed.cameras) if c.joints)
    n_fixed, n_auto = (Counter(v.camera for v in d.views)[arm] for d in (fixed, auto))
    fragments = {(v.scene, v.segment) for v in fixed.views if v.camera == arm}
    assert len(fragments) > 1.5 * sum(poses) or n_fixed < 0.5 * n_auto


def _holds(rng: np.random.Generator, levels: list[float], sigma: float, step: float, rate: float = 20.0,
           hold: float = 1.5) -> tuple[np.ndarray, np.ndarray]:
    """Holds at ``levels`` joined by 0.6 s smoothstep moves, with white jitter, rounded to ``step``."""
    t, v = [], []
    n, m = int(hold * rate), int(0.6 * rate)
    for k, level in enumerate(levels):
        v += [level] * n
        if k + 1 < len(levels):
            u = np.arange(m) / m
            v += list(level + u * u * (3 - 2 * u) * (levels[k + 1] - level))
    t = list(np.arange(len(v)) / rate)
    out = np.array(v) + rng.standard_normal(len(v)) * sigma
    return np.array(t), step * np.round(out / step) if step else out


def _long_pieces(p: np.ndarray, at_least: int = 10) -> int:
    return int(sum(np.sum(p == k) >= at_least for k in np.unique(p[p >= 0])))


def test_pieces_and_jitter_of_one_joint():
    rng = np.random.default_rng(3)
    levels = list(rng.uniform(-1, 1, 12))
    t, v = _holds(rng, levels, 5e-4, TICK)
    piece, jit = analyse(t, v, 1e-3)
    assert _long_pieces(piece) == len(levels)
    assert jit.step == pytest.approx(TICK, rel=1e-9) and jit.sigma == pytest.approx(5e-4, rel=0.2)
    # exactly still positions (a simulated controller): no jitter at all, no step found
    t, v = _holds(rng, levels, 0.0, 0.0)
    piece, jit = analyse(t, v, 1e-3)
    assert _long_pieces(piece) == len(levels) and jit.step == 0.0 and jit.sigma < 1e-5
    # a one-tick toggle (jitter far below the step, the pose near a tick's edge) is no motion
    t = np.arange(200) / 20.0
    v = TICK * (100 + (rng.uniform(size=200) < 0.3))
    assert quantisation_step(v) == pytest.approx(TICK) and _long_pieces(pieces(t, v, 0.0, TICK, 1e-3)) == 1
    # a glitch of one sample (0.05 rad) inside a hold: moving, the hold one piece around it
    t, v = _holds(rng, [0.2], 1e-4, 0.0)
    v[10] += 0.05
    piece = pieces(t, v, 1e-4, 0.0, 1e-3)
    assert piece[10] == -1 and set(piece[:10]) == set(piece[11:]) == {0}
    # a step of 1.5× the floor between two holds splits with little jitter, one of half the floor does not
    for by, expected in [(1.5e-3, 2), (0.5e-3, 1)]:
        t, v = _holds(rng, [0.2, 0.2], 1e-4, 0.0)
        v[len(v) // 2:] += by
        assert _long_pieces(pieces(t, v, 1e-4, 0.0, 1e-3)) == expected, by


def test_segments_from_pieces():
    keys = np.array([[0, 0], [0, 0], [0, -1], [0, -1], [1, 0], [1, 0]])
    stamps = np.array([0.0, 0.0, 0.1, 0.2, 0.3, 0.3])
    assert segments(keys, stamps).tolist() == [0, 0, 1, 2, 3, 3]  # moving frames: a segment each
    assert segments(np.zeros((3, 0), int), np.arange(3.0)).tolist() == [0, 0, 0]  # a camera without joints
    # a glitch: the frame next to it is moving, the hold goes on after it
    assert segments(np.array([[0], [0], [-1], [0], [1]]), np.arange(5.0)).tolist() == [0, 0, 1, 0, 2]


def test_pooled_jitter():
    a, b = Jitter.of(1e-3, TICK, 100), Jitter.of(2e-3, 0.0, 300)
    p = Jitter.pooled([a, b])
    assert p.noise == pytest.approx(math.sqrt((1e-6 * 100 + 4e-6 * 300) / 400)) and p.step == TICK
    assert p.samples == 400 and Jitter.pooled([]).noise == 0.0


def test_terminal_line():
    line = joint_jitter_line({"joint1": 5.1e-4, "joint2": 4.9e-4}, {"joint1": TICK, "joint2": TICK})
    assert line.endswith("joint1 5.10e-04, joint2 4.90e-04; encoder step 1.534e-03")
    assert "joint2 4.90e-04 (step 1.534e-03)" in joint_jitter_line({"joint1": 0.0, "joint2": 4.9e-4},
                                                                    {"joint1": 0.0, "joint2": TICK})
