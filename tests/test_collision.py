"""Self-collision (fg_calib.collision, fgcalib plan): the bounding volumes never miss an overlap of the
real shapes, adjacent and allowed pairs are skipped, a known folded pose of a small arm collides, meshes
are bounded by their oriented box, and a plan never holds a colliding pose (the demo robot with a
camera stand post and a sphere on link4, so that its pose 'above' collides)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from fg_calib import collision, config, plan, se3
from fg_calib.cli import main
from fg_calib.errors import RobotError
from fg_calib.robot import KinematicTree
from fg_calib.sim import load_scenario

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "demo.yaml"
SCENARIO = ROOT / "data" / "demo" / "scenario.yaml"

ARM = """<?xml version="1.0"?>
<robot name="folding_arm">
  <link name="base_link">
    <collision><origin xyz="0 0 0.1"/><geometry><box size="0.4 0.4 0.2"/></geometry></collision>
  </link>
  <link name="link1">
    <collision><origin xyz="0.25 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.03" length="0.5"/></geometry></collision>
  </link>
  <link name="link2">
    <collision><origin xyz="0.2 0 0"/><geometry>{link2}</geometry></collision>
  </link>
  <joint name="joint1" type="revolute"><parent link="base_link"/><child link="link1"/>
    <origin xyz="0 0 0.2"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="joint2" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="0.5 0 0"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
</robot>
"""
LINK2_BOX = '<box size="0.4 0.04 0.04"/>'


def arm(tmp_path: Path, link2: str = LINK2_BOX, allowed: tuple[tuple[str, str], ...] = ()
        ) -> tuple[KinematicTree, collision.Checker]:
    path = tmp_path / "arm.urdf"
    path.write_text(ARM.format(link2=link2))
    tree = KinematicTree.load(path)
    return tree, collision.checker(path, {j.child: j.parent for j in tree.joints.values()}, allowed)


def poses(tree: KinematicTree, q: dict[str, float]) -> dict[str, np.ndarray]:
    return {link: tree.fk(link, q) for link in tree.links}


def test_a_folded_pose_collides_and_adjacent_links_are_skipped(tmp_path):
    tree, check = arm(tmp_path)
    # link1's capsule sinks into the base box at every pose (joint1 sits on the box's top): adjacent, skipped
    assert check.pairs == [("base_link", "link2")] and check.excluded == 2
    assert check.collision(poses(tree, {"joint1": 0.0, "joint2": 0.0})) is None
    # link2 folded back under link1 reaches (0.16, 0, -0.01) m, inside the base box
    assert check.collision(poses(tree, {"joint1": 0.0, "joint2": 2.6})) == ("base_link", "link2")
    assert check.collision(poses(tree, {"joint1": 0.0, "joint2": -2.6})) is None  # folded up: clear
    assert "self-collision checked" in check.note() and "1 link pairs tested" in check.note()
    _tree, allowed = arm(tmp_path, allowed=(("link2", "base_link"),))
    assert allowed.pairs == [] and allowed.collision(poses(tree, {"joint1": 0.0, "joint2": 2.6})) is None
    with pytest.raises(RobotError, match="'lnk2' is not a link"):
        arm(tmp_path, allowed=(("lnk2", "base_link"),))


def test_a_mesh_is_bounded_by_its_oriented_box_and_an_unreadable_one_is_named(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    mesh = trimesh.creation.box(extents=(0.2, 0.02, 0.02))  # half the link2 box, scaled by 2 below
    mesh.apply_transform(se3.transform(rotation=se3.rot_axis(np.array([0.0, 0.0, 1.0]), 0.3)))
    mesh.export(tmp_path / "link2.stl")
    tree, check = arm(tmp_path, '<mesh filename="link2.stl" scale="2 2 2"/>')
    box = check.shapes["link2"][0]
    assert box.kind == "box" and box.source == "mesh link2.stl"
    assert np.allclose(sorted(box.size), sorted([0.2, 0.02, 0.02]), atol=1e-9)
    inside = se3.apply(se3.inverse(box.origin), np.array(mesh.vertices) * 2 + [0.2, 0.0, 0.0])
    assert (np.abs(inside) <= box.size + 1e-9).all()
    assert check.collision(poses(tree, {"joint1": 0.0, "joint2": 2.6})) == ("base_link", "link2")
    _tree, missing = arm(tmp_path, '<mesh filename="package://nowhere/link2.dae"/>')
    assert "link2" not in missing.shapes and "NOT checked" in missing.note() and "link2.dae" in missing.note()


def _inside(kind: str, t: np.ndarray, size: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Points (n, 3) inside the REAL shape (a cylinder, not its capsule)."""
    local = se3.apply(se3.inverse(t), p)
    if kind == "sphere":
        return np.linalg.norm(local, axis=1) <= size[0]
    if kind == "capsule":  # the cylinder it stands for
        return (np.linalg.norm(local[:, :2], axis=1) <= size[0]) & (np.abs(local[:, 2]) <= size[1])
    return (np.abs(local) <= size).all(axis=1)


def test_bounding_volumes_never_miss_an_overlap_of_the_real_shapes():
    """Random pairs of spheres, cylinders and boxes: whenever sampled points of one real shape lie inside
    the other, the test says they collide; pairs whose bounding spheres are apart never collide."""
    rng = np.random.default_rng(0)
    kinds = ("sphere", "capsule", "box")
    hits = misses_apart = 0
    for _ in range(600):
        shapes = []
        for _k in range(2):
            kind = kinds[rng.integers(3)]
            size = {"sphere": rng.uniform(0.02, 0.1, 1), "capsule": rng.uniform(0.02, 0.1, 2),
                    "box": rng.uniform(0.01, 0.1, 3)}[kind]
            t = se3.transform(rotation=_random_rotation(rng), translation=rng.uniform(-0.12, 0.12, 3))
            shapes.append((collision.Shape("l", kind, np.eye(4), size, kind), t))  # type: ignore[arg-type]
        (sa, ta), (sb, tb) = shapes
        pts = se3.apply(ta, rng.uniform(-1, 1, (4000, 3)) * collision.box_of(sa.kind, sa.size))
        real = pts[_inside(sa.kind, ta, sa.size, pts) & _inside(sb.kind, tb, sb.size, pts)]
        said = collision.overlap(sa, ta, sb, tb)
        if len(real):
            hits += 1
            assert said, (sa, ta, sb, tb)
        reach = [float(np.linalg.norm(collision.box_of(s.kind, s.size))) for s in (sa, sb)]
        if np.linalg.norm(ta[:3, 3] - tb[:3, 3]) > sum(reach):
            misses_apart += 1
            assert not said
    assert hits > 100 and misses_apart > 50  # both branches exercised


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def test_exact_pair_tests_on_known_distances():
    def at(x: float, rot: np.ndarray | None = None) -> np.ndarray:
        return se3.transform(rotation=np.eye(3) if rot is None else rot, translation=np.array([x, 0.0, 0.0]))

    ball = collision.Shape("a", "sphere", np.eye(4), np.array([0.05]), "sphere")
    cube = collision.Shape("b", "box", np.eye(4), np.array([0.05, 0.05, 0.05]), "box")
    assert collision.overlap(ball, at(0.0), ball, at(0.0999))
    assert not collision.overlap(ball, at(0.0), ball, at(0.1001))
    assert collision.overlap(ball, at(0.0), ball, at(0.11), padding=0.011)
    assert collision.overlap(ball, at(0.0), cube, at(0.0999)) and not collision.overlap(ball, at(0.0), cube, at(0.1001))
    # a box turned 45° about z reaches sqrt(2)·0.05 along x: the separating-axis test is exact there
    turn = se3.rot_axis(np.array([0.0, 0.0, 1.0]), math.pi / 4)
    gap = 0.05 + math.sqrt(2) * 0.05
    assert collision.overlap(cube, at(0.0), cube, at(gap - 1e-4, turn))
    assert not collision.overlap(cube, at(0.0), cube, at(gap + 1e-4, turn))
    assert collision.segment_distance(np.zeros(3), np.array([1.0, 0, 0]), np.array([0.5, 1, 1]),
                                      np.array([0.5, -1, 1])) == pytest.approx(1.0)


@pytest.fixture(scope="module")
def post_scenario(tmp_path_factory) -> tuple[Path, str]:
    """The demo scenario on a URDF with a camera stand post (a cylinder on chest_stand_link) and a sphere
    on link4 sized so that pose 'above' (link4 next to the post) collides and 'from_left' does not."""
    sc = load_scenario(SCENARIO)
    model = plan.scenario_model(sc)
    post = np.array([-0.2, 0.0])  # chest_stand_link in the base frame (data/demo/robot.urdf)
    gap = {name: float(np.linalg.norm(model.true_poses({j: 0.0 for j in model.actuated} | q)["link4"][:2, 3] - post))
           for name, q in sc.poses.items()}
    assert gap["above"] < gap["from_left"] < min(gap["from_right"], gap["low"])  # the premise
    radius = (gap["above"] + gap["from_left"]) / 2.0 - 0.03
    text = (ROOT / "data" / "demo" / "robot.urdf").read_text()
    text = text.replace('<link name="chest_stand_link"/>', '<link name="chest_stand_link"><collision>'
                        '<origin xyz="0 0 0.35"/><geometry><cylinder radius="0.03" length="0.7"/></geometry>'
                        '</collision></link>')
    text = text.replace('<link name="link4"/>', f'<link name="link4"><collision><geometry><sphere radius="{radius}"/>'
                        '</geometry></collision></link>')
    folder = tmp_path_factory.mktemp("post")
    (folder / "robot.urdf").write_text(text)
    data = yaml.safe_load(SCENARIO.read_text())
    data["robot"]["urdf"] = str(folder / "robot.urdf")
    (folder / "scenario.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    return folder / "scenario.yaml", "chest_stand_link,link4"


def test_a_plan_never_holds_a_self_colliding_pose(post_scenario, tmp_path, capsys):
    scenario, pair = post_scenario
    cands = tmp_path / "cands.yaml"
    cands.write_text(yaml.safe_dump(["above", "from_left", "from_right", "low"]))
    out = tmp_path / "plan.yaml"
    args = ["plan", str(CONFIG), "--scenario", str(scenario), "--candidates", str(cands), "--add", "3",
            "--out", str(out)]
    assert main(args) == 0
    doc = yaml.safe_load(out.read_text())
    assert sorted(p["name"] for p in doc["poses"]) == ["from_left", "from_right", "low"]
    assert doc["plan"]["self_collision"].startswith("self-collision checked conservatively")
    assert "self-collision checked" in capsys.readouterr().err
    # four of four needs 'above': refused, and the message names the colliding pair
    args[args.index("3")] = "4"
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "only 3 of 4" in err and "self-collision: links chest_stand_link and link4 collide" in err
    assert main([*args, "--allow-collision", pair]) == 0
    assert "above" in [p["name"] for p in yaml.safe_load(out.read_text())["poses"]]
    assert main([*args, "--allow-collision", "chest_stand_link"]) == 2
    assert "expected two link names" in capsys.readouterr().err


def test_sampled_plans_skip_colliding_candidates(post_scenario):
    scenario, _pair = post_scenario
    cfg = config.load(CONFIG)
    sc = load_scenario(scenario)
    model = plan.scenario_model(sc)
    result = plan.make_plan(cfg, sc, plan.sample_around(sc, model, 40, 2, 0.3), 5)
    hit = [c for c in result.candidates if c.problem and c.problem.startswith("self-collision")]
    assert hit  # the post is in the way of some candidates around 'above'
    check = plan.collision_checker(sc, model)
    for i in result.chosen:
        assert check.collision(model.true_poses(result.candidates[i].q)) is None
