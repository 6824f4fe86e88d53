"""Observability analysis against known answers (docs/model.md, 'Observability')."""

import numpy as np
import pytest

from fg_calib import analysis, se3
from fg_calib.robot import KinematicTree, Offsets
from fg_calib.solve import solve
from tests.synth import ARM, DEMO_URDF, THESIS_PARAMETERS, looking_poses, make_config, synth_problem, table_objects


@pytest.fixture(scope="module")
def tree():
    return KinematicTree.load(DEMO_URDF)


def _analyse(tree, cfg, scenes, truth=Offsets(), rng=None):
    problem, _ = synth_problem(tree, cfg, scenes, truth, rng)
    return problem, analysis.observability(problem, problem.initial, tree=tree)


def _null_basis(obs):
    return [np.array([d.components.get(a.name, 0.0) for a in obs.axes]) for d in obs.unobservable]


def test_single_pose_makes_joint_offsets_unobservable(tree):
    rng = np.random.default_rng(0)
    cfg = make_config([{"joints": ARM, "offset": "angle"}, {"joint": "arm_camera_joint", "offset": "origin"}])
    pose = looking_poses(tree, 1, rng)
    _, obs = _analyse(tree, cfg, [(pose, table_objects(rng, 6))])
    assert len(obs.unobservable) == 6
    null = np.array(_null_basis(obs))  # (6, 12)
    names = [a.name for a in obs.axes]
    joint_cols = [names.index(f"{j}.angle") for j in ARM]
    # every joint-offset direction lies in the null space's span: its projection there has rank 6
    assert np.linalg.matrix_rank(null[:, joint_cols], tol=1e-6) == 6
    assert not obs.weak  # nothing else is reported
    # the other six eigenvalues are well away from zero
    assert obs.eigenvalues[6] > 1e3 * max(obs.eigenvalues[5], 1e-12)


def test_static_arm_with_two_free_mounts_has_translation_gauge(tree):
    rng = np.random.default_rng(1)
    cfg = make_config([{"joint": "chest_camera_joint", "offset": "origin", "free": ["x", "y", "z"]},
                       {"joint": "arm_camera_joint", "offset": "origin", "free": ["x", "y", "z"]}])
    pose = looking_poses(tree, 1, rng)
    scenes = [(pose, table_objects(rng, 5)) for _ in range(3)]  # the arm never moves
    _, obs = _analyse(tree, cfg, scenes)
    assert len(obs.unobservable) == 3
    null = np.array(_null_basis(obs))
    names = [a.name for a in obs.axes]
    chest = [names.index(f"chest_camera_joint.{a}") for a in "xyz"]
    arm = [names.index(f"arm_camera_joint.{a}") for a in "xyz"]
    assert np.linalg.matrix_rank(null[:, chest], tol=1e-6) == 3
    assert np.linalg.matrix_rank(null[:, arm], tol=1e-6) == 3
    # with the arm moving between poses the gauge disappears
    scenes = [(looking_poses(tree, 3, rng), table_objects(rng, 5)) for _ in range(3)]
    assert not _analyse(tree, cfg, scenes)[1].unobservable


def test_chest_rotation_and_joint1_offset_share_one_direction(tmp_path, tree):
    """Rotating the world about joint 1's axis is invisible when the chest camera sits on that axis
    with free rotations and joint 1 has an angle offset."""
    text = DEMO_URDF.read_text().replace('<origin xyz="-0.2 0.0 0.0" rpy="0.0 0.0 0.0"/>',
                                         '<origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>')
    urdf = tmp_path / "on_axis.urdf"
    urdf.write_text(text)
    on_axis = KinematicTree.load(urdf)
    rng = np.random.default_rng(2)
    cfg = make_config([{"joint": "chest_camera_joint", "offset": "origin", "free": ["roll", "pitch", "yaw"]},
                       {"joint": "joint1", "offset": "angle"}], urdf=urdf)
    scenes = [(looking_poses(on_axis, 3, rng), table_objects(rng, 5)) for _ in range(4)]
    _, obs = _analyse(on_axis, cfg, scenes)
    assert len(obs.unobservable) == 1
    d = obs.unobservable[0].components
    # rotating the world by ε about base z: the arm follows with δ1 = ε, and the chest mount turns by
    # ε about base z expressed in the chest frame (R_cᵀ·z; the mount's tangent is on the right)
    z_in_chest = on_axis.fk("chest_camera_link", {})[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    expected = np.concatenate([z_in_chest, [1.0]])
    expected /= np.linalg.norm(expected)
    got = np.array([d.get(f"chest_camera_joint.{a}", 0.0) for a in ("roll", "pitch", "yaw")] +
                   [d.get("joint1.angle", 0.0)])
    assert abs(abs(got @ expected) - 1.0) < 1e-6


def test_thesis_parameter_set_has_one_gauge_and_honest_sigmas(tree):
    """The thesis's 15 parameters over varied poses: exactly one unobservable direction (joint 6's
    offset against the arm camera's rotation about joint 6's axis); along observable directions the
    posterior sigmas match the Monte-Carlo spread of the estimates over 30 noise draws within 25%."""
    rng = np.random.default_rng(3)
    cfg = make_config(THESIS_PARAMETERS)
    scenes = [(looking_poses(tree, 3, rng), table_objects(rng, 5)) for _ in range(6)]
    truth = Offsets(origin={"chest_camera_joint": se3.transform(translation=np.array([0.01, -0.01, 0.005])),
                            "arm_camera_joint": se3.xyz_rpy_to_matrix([0.005, 0.004, -0.006], [0.01, -0.02, 0.015])},
                    angle=dict(zip(ARM, [0.01, -0.012, 0.008, 0.015, -0.01, 0.02])))
    problem, obs = _analyse(tree, cfg, scenes, truth)
    assert len(obs.unobservable) == 1
    d = obs.unobservable[0].components
    big = {n for n, c in d.items() if abs(c) > 0.2}
    assert "joint6.angle" in big
    # joint 6 turns about end_link's x axis = the arm camera's x axis (mount rpy 0): roll absorbs it
    assert "arm_camera_joint.roll" in big
    assert all(n.startswith(("joint6", "arm_camera_joint")) for n, c in d.items() if abs(c) > 0.05)
    assert obs.unobservable[0].note.startswith("structural") and obs.unobservable[0].kind == "structural"
    assert obs.unobservable[0].suggestion.startswith("lock joint6.angle")

    # Monte Carlo: 30 noise draws, each solved from zero
    estimates, post, info = [], None, None
    for draw in range(30):
        prob, specs = synth_problem(tree, cfg, scenes, truth, np.random.default_rng(100 + draw))
        res = solve(prob.graph, prob.initial, cfg.solver)
        estimates.append(np.concatenate([s.local(res.values) for s in specs]))
        if post is None:
            post = analysis.posterior(prob, res.values)
            info = analysis.schur_information(prob, res.values, obs.axes)[0]
    # compare along the observable eigen-directions of the data (prior-scaled coordinates), where the
    # spread of a MAP estimate equals its posterior sigma (for information ≫ prior: w > 10)
    d_prior = np.array([a.prior_sigma for a in obs.axes])
    scaled = np.array(estimates) / d_prior
    cov_s = post.covariance / np.outer(d_prior, d_prior)
    w, v = np.linalg.eigh(d_prior[:, None] * info * d_prior[None, :])
    ratios = []
    for k in np.flatnonzero(w > 10.0):
        spread = np.std(scaled @ v[:, k], ddof=1)
        ratios.append(spread / np.sqrt(v[:, k] @ cov_s @ v[:, k]))
    ratios = np.array(ratios)
    print("MC spread / posterior sigma along observable directions:", np.round(ratios, 2))
    assert len(ratios) == 14  # 15 axes, one gauge
    # 30 draws estimate a sigma to about ±13% (1σ); 25% is the tolerance
    assert np.all(np.abs(ratios - 1.0) < 0.25)


def test_joint_on_no_camera_chain_is_reported(tree):
    rng = np.random.default_rng(4)
    cfg = make_config([{"joint": "chest_camera_joint", "offset": "origin", "free": ["x", "y", "z"]},
                       {"joint": "chest_camera_left_joint", "offset": "origin", "free": ["y"]}])
    scenes = [(looking_poses(tree, 2, rng), table_objects(rng, 5))]
    _, obs = _analyse(tree, cfg, scenes)
    assert obs.no_effect == ["chest_camera_left_joint"]
    assert len(obs.unobservable) == 1
    assert obs.unobservable[0].components == {"chest_camera_left_joint.y": 1.0}
    assert "affects no camera" in obs.unobservable[0].note and obs.unobservable[0].kind == "no_effect"


def test_chest_off_joint1_axis_needs_free_translation_for_the_gauge(tree):
    """The demo's chest camera stands 0.2 m behind joint 1's axis: turning the world about that axis
    also moves the camera, so with rotations only the data see it (no null direction); with the
    6-DoF mount free the gauge returns, now with the translation it implies."""
    rng = np.random.default_rng(2)
    scenes = [(looking_poses(tree, 3, rng), table_objects(rng, 5)) for _ in range(4)]
    rot_only = make_config([{"joint": "chest_camera_joint", "offset": "origin", "free": ["roll", "pitch", "yaw"]},
                            {"joint": "joint1", "offset": "angle"}])
    _, obs = _analyse(tree, rot_only, scenes)
    assert not obs.unobservable and obs.eigenvalues[0] > 10.0
    full = make_config([{"joint": "chest_camera_joint", "offset": "origin"}, {"joint": "joint1", "offset": "angle"}])
    _, obs = _analyse(tree, full, scenes)
    assert len(obs.unobservable) == 1
    d = obs.unobservable[0].components
    # rotating by ε about base z moves the chest (at x = −0.2) by −0.2·ε along base y = chest y;
    # components are in prior-sigma units (0.05 m, 0.3927 rad)
    ratio = (d["chest_camera_joint.y"] * 0.05) / (d["joint1.angle"] * 0.3927)
    assert ratio == pytest.approx(-0.2, rel=1e-4)
