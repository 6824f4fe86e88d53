"""fg_calib.sim: scenario -> bags + truth. Small scenarios written to tmp_path; each runs in well under 1 s."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml
import yourdfpy

from fg_calib import config, se3
from fg_calib.bags import DetectionArray, JointState, TfEdge, read_bag
from fg_calib.observations import split_scenes
from fg_calib.sim import CameraSpec, SimError, load_scenario, simulate
from fg_calib.sim.plan import in_view, point_in_view
from tests.helpers import observable_vs_truth

ROOT = Path(__file__).resolve().parents[1]
DEMO_URDF = ROOT / "data" / "demo" / "robot.urdf"
ARM = [f"joint{i}" for i in range(1, 7)]
TOPICS = ["/chest", "/arm"]
ABOVE = {"joint1": 0.04, "joint2": -1.29, "joint3": 0.45, "joint4": 0.10, "joint5": 1.40, "joint6": 0.95}
LEFT = {"joint1": 0.80, "joint2": -0.55, "joint3": 0.65, "joint4": -0.53, "joint5": 1.06, "joint6": 1.10}

BASE = {
    "robot": {"urdf": str(DEMO_URDF), "base_frame": "robot_base_link"},
    "cameras": [
        {"name": "chest", "frame": "chest_camera_link", "topic": "/chest", "fov": [1.9, 1.1],
         "range": [0.3, 2.5], "rate": 10},
        {"name": "arm", "frame": "arm_camera_link", "topic": "/arm", "fov": [1.5, 1.0],
         "range": [0.1, 1.5], "rate": 10},
    ],
    "truth": [
        {"joint": "chest_camera_joint", "offset": "origin", "value": {"x": 0.01, "y": -0.02, "z": 0.015}},
        {"joints": ARM, "offset": "angle", "value": [0.01, -0.02, 0.015, -0.01, 0.02, -0.015]},
        {"joint": "arm_camera_joint", "offset": "origin", "random": {"translation": 0.01, "rotation": 0.03}},
    ],
    "calibrate": [
        {"joint": "chest_camera_joint", "offset": "origin", "free": ["x", "y", "z"]},
        {"joints": ARM, "offset": "angle"},
        {"joint": "arm_camera_joint", "offset": "origin"},
    ],
    "poses": {"above": ABOVE, "left": LEFT},
    "scenes": {
        "explicit": [{"group": "A", "poses": ["above", "left"]}, {"group": "B", "poses": ["left"]}],
        "duration": 0.6, "move_time": 0.4, "settle": 0.1, "min_visible": 1, "max_tries": 50,
    },
    "objects": {
        "classes": {"apple": {"radius": 0.035, "count": [2, 3]}, "orange": {"radius": 0.04, "count": 1}},
        "region": {"x": [0.25, 0.5], "y": [-0.25, 0.25]},
    },
    "noise": {"stereo": {"sigma_lateral": 0.003, "range_a": 0.002, "range_b": 0.004},
              "view_sigma": 0.002, "joint_sigma": 0.0001},
    "detector": {"surface": True, "drop": 0.05, "label_flip": 0.05, "false_positive": 0.05},
    "joint_rate": 20,
    "seed": 11,
    "output": {"storage": "ros1"},
}


def scenario(tmp_path: Path, name: str = "scenario.yaml", **changes) -> Path:
    """Write BASE with top-level sections replaced (dict values are merged one level deep)."""
    data = copy.deepcopy(BASE)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def records(bag: Path, joint_topic: str | None = "/joint_states") -> list:
    return list(read_bag(bag, joint_topic=joint_topic, tf=True, detection_topics=TOPICS))


def load_urdf(path: Path) -> yourdfpy.URDF:
    return yourdfpy.URDF.load(str(path), load_meshes=False, build_scene_graph=True,
                              filename_handler=yourdfpy.filename_handler_null)


# -- determinism -------------------------------------------------------------------------------

@pytest.mark.parametrize("storage", ["ros1", "sqlite3", "mcap"])
def test_same_seed_gives_identical_bytes(tmp_path, storage):
    path = scenario(tmp_path, output={"storage": storage})
    a = simulate(path, tmp_path / "a")
    b = simulate(path, tmp_path / "b")
    fa, fb = files(a.out), files(b.out)
    assert set(fa) == set(fb)
    assert any(k.startswith("scenes/") for k in fa) and "truth.yaml" in fa
    for key in fa:
        assert fa[key] == fb[key], key
    # another seed changes the data
    c = simulate(scenario(tmp_path, "other.yaml", seed=12, output={"storage": storage}), tmp_path / "c")
    assert files(c.out)["truth.yaml"] != fa["truth.yaml"]


# -- noise-free mode: the bags hold exactly the truth -------------------------------------------

def test_noise_free_detections_and_tf_are_exact(tmp_path):
    path = scenario(tmp_path, noise="none",
                    detector={"drop": 0.0, "label_flip": 0.0, "false_positive": 0.0})
    res = simulate(path, tmp_path / "out")
    truth = yaml.safe_load(res.truth.read_text())
    nominal = load_urdf(res.out / "nominal.urdf")
    real = load_urdf(res.out / "truth.urdf")
    assert (res.out / "nominal.urdf").read_bytes() == DEMO_URDF.read_bytes()
    # an independent truth model: nominal FK at reported + δ, then the camera-mount Δ (last joint)
    params = truth["parameters"]
    delta = {j: params[j]["estimate"] for j in ARM}

    def mount(j):
        e = params[j]["estimate"]
        return se3.xyz_rpy_to_matrix([e["x"], e["y"], e["z"]], [e["roll"], e["pitch"], e["yaw"]])

    mounts = {"chest_camera_link": mount("chest_camera_joint"), "arm_camera_link": mount("arm_camera_joint")}
    frames = {"/chest": "chest_camera_link", "/arm": "arm_camera_link"}
    fixed = {(j.parent, j.child): j.origin for j in nominal.robot.joints if j.type == "fixed"}
    n_det = {"/chest": 0, "/arm": 0}
    n_tf = 0
    for scene in truth["scenes"]:
        recs = records(res.out / scene["bag"])
        joints = [r for r in recs if isinstance(r, JointState)]
        stamps = np.array([j.stamp for j in joints])
        centres = np.array([o["centre"] for o in scene["objects"]])
        radii = np.array([o["radius"] for o in scene["objects"]])
        labels = [o["label"] for o in scene["objects"]]
        static = [r for r in recs if isinstance(r, TfEdge) and r.static]
        assert {(e.parent, e.child) for e in static} == set(fixed)
        for e in static:
            np.testing.assert_allclose(e.transform, fixed[(e.parent, e.child)], atol=1e-12)
        for rec in recs:
            if isinstance(rec, TfEdge) and not rec.static:
                js = joints[int(np.argmin(np.abs(stamps - rec.stamp)))]
                assert js.stamp == rec.stamp
                nominal.update_cfg(dict(zip(js.names, js.positions)))
                np.testing.assert_allclose(rec.transform, nominal.get_transform(rec.child, rec.parent),
                                           atol=1e-9, rtol=0)
                n_tf += 1
            if isinstance(rec, DetectionArray) and len(rec.labels):
                js = joints[int(np.argmin(np.abs(stamps - rec.stamp)))]
                q = dict(zip(js.names, js.positions))
                frame = frames[rec.topic]
                assert rec.frame == frame
                real.update_cfg(q)
                cam = real.get_transform(frame, "robot_base_link")
                nominal.update_cfg({j: q[j] + delta[j] for j in ARM})
                cam_independent = nominal.get_transform(frame, "robot_base_link") @ mounts[frame]
                np.testing.assert_allclose(cam, cam_independent, atol=1e-12)
                p = se3.apply(se3.inverse(cam), centres)
                expected = p - radii[:, None] * p / np.linalg.norm(p, axis=1)[:, None]
                for label, z in zip(rec.labels, rec.positions):
                    d = np.linalg.norm(expected - z, axis=1)
                    k = int(np.argmin(d))
                    assert d[k] < 1e-9, (rec.topic, rec.stamp, d[k])
                    assert label == labels[k]
                n_det[rec.topic] += len(rec.labels)
    assert n_det["/chest"] > 20 and n_det["/arm"] > 20 and n_tf > 50
    assert res.detections == {"chest": n_det["/chest"], "arm": n_det["/arm"]}


def test_arm_camera_is_blind_while_the_arm_moves(tmp_path):
    res = simulate(scenario(tmp_path, detector={"drop": 0.0, "false_positive": 0.0}), tmp_path / "out")
    truth = yaml.safe_load(res.truth.read_text())
    scene = truth["scenes"][0]
    settle = BASE["scenes"]["settle"]
    blind = (scene["poses"][0]["end"] - settle, scene["poses"][1]["start"] + settle)  # the move, and settling
    arm = [r for r in records(res.out / scene["bag"]) if isinstance(r, DetectionArray) and r.topic == "/arm"]
    chest = [r for r in records(res.out / scene["bag"]) if isinstance(r, DetectionArray) and r.topic == "/chest"]
    moving = [r for r in arm if blind[0] < r.stamp < blind[1]]
    assert len(moving) >= 5 and all(len(r.labels) == 0 for r in moving)  # published, but empty
    assert all(len(r.labels) for r in arm if not blind[0] < r.stamp < blind[1])  # sees objects when still
    gap = (scene["poses"][0]["end"], scene["poses"][1]["start"])
    assert any(len(r.labels) for r in chest if gap[0] < r.stamp < gap[1])  # the chest camera keeps seeing


# -- message types and storages ----------------------------------------------------------------

def _content(recs: list, names: dict | None = None) -> list:
    """`names`: each topic's class id -> label map (ROS 1 vision_msgs carry ids; the config maps them)."""
    names = names or {}
    out = []
    for r in recs:
        if isinstance(r, JointState):
            out.append(("js", round(r.stamp, 6), r.names, r.positions.tolist()))
        elif isinstance(r, TfEdge):
            out.append(("tf", round(r.stamp, 6), r.parent, r.child, r.static, np.round(r.transform, 12).tolist()))
        else:
            labels = tuple(names.get(r.topic, {}).get(label, label) for label in r.labels)
            out.append(("det", round(r.stamp, 6), r.topic, labels, r.positions.tolist()))
    return sorted(out, key=repr)


def test_message_types_and_storages_read_back_the_same(tmp_path):
    combos = [("ros1", "thesis", True), ("ros1", "vision_msgs", True), ("ros1", "thesis", False),
              ("sqlite3", "thesis", True), ("sqlite3", "vision_msgs", True),
              ("mcap", "thesis", False), ("mcap", "vision_msgs", True)]
    contents = []
    for i, (storage, msg, header) in enumerate(combos):
        path = scenario(tmp_path, f"s{i}.yaml", output={"storage": storage, "detection_msg": msg, "header": header,
                                                        "thesis_package": "my_yolo"})
        res = simulate(path, tmp_path / f"out{i}")
        assert len(res.bags) == 2
        suffix = ".bag" if storage == "ros1" else ""
        assert [b.name for b in res.bags] == [f"scene_000{suffix}", f"scene_001{suffix}"]
        cfg = config.load(res.config)
        names = {c.topic: c.labels for c in cfg.cameras}
        assert bool(names[cfg.cameras[0].topic]) == (storage == "ros1" and msg == "vision_msgs")
        contents.append([_content(records(b), names) for b in res.bags])
        frames = {r.frame for b in res.bags for r in records(b) if isinstance(r, DetectionArray)}
        assert frames == ({None} if not header and msg == "thesis" else {"chest_camera_link", "arm_camera_link"})
        assert [p.name for p, _ in cfg.bag_paths()] == [b.name for b in res.bags]
    for other in contents[1:]:
        assert other == contents[0]


def test_single_bag_separates_scenes_by_a_gap(tmp_path):
    res = simulate(scenario(tmp_path, output={"bags": "single", "storage": "mcap", "scene_gap": 0.5}),
                   tmp_path / "out")
    assert [b.name for b in res.bags] == ["all"]
    cfg = config.load(res.config)
    assert cfg.bags[0].path == "scenes/all" and cfg.bags[0].scene_gap == 0.5
    dets = sorted(r.stamp for r in records(res.bags[0]) if isinstance(r, DetectionArray) and len(r.labels))
    assert split_scenes(np.array(dets), 0.5).max() == 1  # two scenes
    truth = yaml.safe_load(res.truth.read_text())
    assert [s["bag"] for s in truth["scenes"]] == ["scenes/all", "scenes/all"]
    assert truth["scenes"][1]["start"] - truth["scenes"][0]["end"] > 0.5


# -- outputs: truth.yaml and config.yaml -------------------------------------------------------

def test_truth_and_config_shapes(tmp_path):
    truth_entries = BASE["truth"] + [
        {"joint": "joint6", "offset": "origin", "value": {"z": 0.002}},  # both kinds on joint6
        {"joint": "chest_camera_left_joint", "offset": "origin", "value": {"y": 0.03}},  # not calibrated
    ]
    res = simulate(scenario(tmp_path, truth=truth_entries), tmp_path / "out")
    truth = yaml.safe_load(res.truth.read_text())
    p = truth["parameters"]
    assert p["chest_camera_joint"] == {"kind": "origin", "estimate": {"x": 0.01, "y": -0.02, "z": 0.015,
                                                                     "roll": 0.0, "pitch": 0.0, "yaw": 0.0}}
    assert p["joint6.angle"] == {"kind": "angle", "estimate": -0.015}
    assert p["joint6"]["kind"] == "origin" and p["joint6"]["estimate"]["z"] == 0.002
    assert p["joint1"] == {"kind": "angle", "estimate": 0.01}
    arm = p["arm_camera_joint"]["estimate"]
    assert all(abs(arm[a]) <= 0.01 for a in "xyz") and all(abs(arm[a]) <= 0.03 for a in ("roll", "pitch", "yaw"))
    assert any(arm[a] != 0 for a in arm)
    assert set(truth["uncalibrated"]) == {"joint6", "chest_camera_left_joint"}
    assert truth["seed"] == 11 and truth["noise"]["view_sigma"] == 0.002
    s0 = truth["scenes"][0]
    assert s0["group"] == "A" and s0["bag"] == "scenes/scene_000.bag" and len(s0["poses"]) == 2
    assert s0["poses"][0]["joints"] == ABOVE
    assert 3 <= len(s0["objects"]) <= 4 and {o["label"] for o in s0["objects"]} <= {"apple", "orange"}
    for o in s0["objects"]:
        assert o["centre"][2] == o["radius"]
    centres = np.array([o["centre"] for o in s0["objects"]])
    d = np.linalg.norm(centres[:, None, :2] - centres[None, :, :2], axis=2)
    assert d[~np.eye(len(centres), dtype=bool)].min() >= 0.12
    cfg = config.load(res.config)
    assert cfg.robot.urdf.name == "nominal.urdf" and cfg.objects.surface_offset == "estimate"
    assert cfg.objects.classes["orange"].radius == 0.04
    assert [b.group for b in cfg.bags] == ["A", "B"]
    assert [(q.joints, q.offset, q.free) for q in cfg.parameters][1] == (tuple(ARM), "angle",
                                                                           config.AXES)
    assert cfg.noise.sigma_lateral == 0.003 and cfg.association.labels == "strict"
    assert cfg.output.dir == (res.out / "out").resolve()


def test_sampled_scenes_respect_limits_and_visibility(tmp_path):
    scenes = {"explicit": None, "sample": {"count": 4, "poses": [1, 2],
                                           "groups": {"A": {"centre": "above", "spread": 0.1},
                                                      "B": {"centre": "left", "spread": {"joint1": 0.2}}}},
              "min_visible": 2}
    res = simulate(scenario(tmp_path, scenes=scenes,
                            objects={"classes": {"apple": {"radius": 0.035, "count": 3}}}), tmp_path / "out")
    truth = yaml.safe_load(res.truth.read_text())
    assert [s["group"] for s in truth["scenes"]] == ["A", "B", "A", "B"]
    for s in truth["scenes"]:
        assert len(s["poses"]) in (1, 2)
        for pose in s["poses"]:
            assert all(abs(v) <= np.pi / 2 for v in pose["joints"].values())
    b = [p["joints"] for s in truth["scenes"] if s["group"] == "B" for p in s["poses"]]
    assert all(q["joint2"] == LEFT["joint2"] for q in b)  # spread only on joint1
    assert config.load(res.config).objects.surface_offset == 0.035
    # every arm pose gives the arm camera at least min_visible objects
    assert res.detections["arm"] > 0


# -- bad scenarios -----------------------------------------------------------------------------

def _nothing_left(tmp_path: Path, out: Path) -> None:
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], list(tmp_path.iterdir())


def test_unknown_frame(tmp_path):
    cams = copy.deepcopy(BASE["cameras"])
    cams[1]["frame"] = "arm_camera_lnk"
    path = scenario(tmp_path, cameras=cams)
    with pytest.raises(SimError) as err:
        simulate(path, tmp_path / "out")
    msg = str(err.value)
    assert str(path) in msg and "cameras[1].frame" in msg and "'arm_camera_link'" in msg
    _nothing_left(tmp_path, tmp_path / "out")


def test_unknown_key_and_joint_with_suggestion(tmp_path):
    cams = copy.deepcopy(BASE["cameras"])
    cams[0]["fvo"] = [1.0, 1.0]
    with pytest.raises(SimError, match=r"cameras\[0\]\.fvo: unknown key \(did you mean 'fov'\?\)"):
        load_scenario(scenario(tmp_path, cameras=cams))
    with pytest.raises(SimError, match=r"scenes\.duraton: unknown key \(did you mean 'duration'\?\)"):
        load_scenario(scenario(tmp_path, scenes={"duraton": 1.0}))
    truth = [{"joint": "joint_2", "offset": "angle", "value": 0.01}]
    with pytest.raises(SimError, match=r"truth\[0\]\.joint: .*no joint 'joint_2' \(did you mean 'joint2'\?\)"):
        simulate(scenario(tmp_path, truth=truth), tmp_path / "out")
    with pytest.raises(SimError, match=r"truth\[0\]\.value\.rol: unknown key \(did you mean 'roll'\?\)"):
        load_scenario(scenario(tmp_path, truth=[{"joint": "joint1", "offset": "origin", "value": {"rol": 1}}]))
    poses = {"above": {**ABOVE, "joint9": 0.0}, "left": LEFT}
    with pytest.raises(SimError, match=r"poses\.above\.joint9: 'joint9' is not an actuated joint"):
        simulate(scenario(tmp_path, poses=poses), tmp_path / "out")
    _nothing_left(tmp_path, tmp_path / "out")


def test_impossible_visibility(tmp_path):
    up = {**ABOVE, "joint5": -1.2}  # the wrist camera looks at the ceiling
    scenes = {"explicit": None, "sample": {"count": 1, "groups": {"A": {"centre": up, "spread": 0.05}}},
              "max_tries": 20}
    path = scenario(tmp_path, scenes=scenes)
    with pytest.raises(SimError) as err:
        simulate(path, tmp_path / "out")
    msg = str(err.value)
    assert str(path) in msg and "impossible visibility" in msg and "scenes.sample.groups.A" in msg
    assert "arm sees 0" in msg and "min_visible" in msg
    _nothing_left(tmp_path, tmp_path / "out")


def test_no_object_seen_by_both_cameras(tmp_path):
    cams = copy.deepcopy(BASE["cameras"])
    cams[0]["fov"] = [0.3, 0.3]  # chest sees a patch around (0.45, 0)
    cams[1]["fov"] = [0.3, 0.3]  # the arm camera, turned left, a patch around (0.33, 0.58)
    poses = {"above": {**ABOVE, "joint1": 1.0}, "left": LEFT}
    path = scenario(tmp_path, cameras=cams, poses=poses,
                    scenes={"explicit": [{"poses": ["above"]}], "max_tries": 40},
                    objects={"classes": {"apple": {"radius": 0.035, "count": 14}},
                             "region": {"x": [0.2, 0.7], "y": [-0.3, 0.7]}, "min_separation": 0.06})
    with pytest.raises(SimError) as err:
        simulate(path, tmp_path / "out")
    msg = str(err.value)
    assert str(path) in msg and "no object is seen by both cameras (chest and arm)" in msg
    assert "scenes.explicit[0].poses[0]" in msg
    _nothing_left(tmp_path, tmp_path / "out")


def test_existing_output_folder_is_never_touched(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(SimError, match="already exists and is not empty"):
        simulate(scenario(tmp_path), out)
    assert files(out) == {"keep.txt": b"mine"}
    empty = tmp_path / "empty"
    empty.mkdir()
    assert simulate(scenario(tmp_path), empty).out == empty and (empty / "truth.yaml").is_file()


def test_demo_scenario_loads():
    sc = load_scenario(ROOT / "data" / "demo" / "scenario.yaml")
    assert [c.frame for c in sc.cameras] == ["chest_camera_link", "arm_camera_link"]
    assert sum(len(p.joints) if p.offset == "angle" else len(p.free) for p in sc.calibrate) == 15
    assert sc.scenes.sample is not None and sc.scenes.sample.count == 11


@pytest.mark.parametrize("forward", ["x", "z"])
def test_field_of_view_conventions(forward):
    cam = CameraSpec("c", "f", "/t", fov=(1.2, 0.6), range=(0.2, 2.0), forward=forward)
    axis = np.array([1.0, 0, 0]) if forward == "x" else np.array([0, 0, 1.0])
    side = np.array([0, 1.0, 0]) if forward == "x" else np.array([1.0, 0, 0])
    up = np.array([0, 0, 1.0]) if forward == "x" else np.array([0, 1.0, 0])
    pts = np.array([axis, -axis, 0.1 * axis, 3 * axis, axis + 0.6 * side, axis + 0.7 * side,
                    axis + 0.3 * up, axis + 0.35 * up])
    assert in_view(cam, pts).tolist() == [True, False, False, False, True, False, True, False]
    rng = np.random.default_rng(0)
    fp = np.array([point_in_view(cam, *rng.random(3)) for _ in range(500)])
    assert in_view(cam, fp).all()


def test_false_positives_lie_in_the_field_of_view(tmp_path):
    path = scenario(tmp_path, noise="none", detector={"drop": 1.0, "label_flip": 0.0, "false_positive": 1.0},
                    objects={"classes": {"apple": {"radius": 0.035, "count": 2}}}, output={"storage": "mcap"})
    res = simulate(path, tmp_path / "out")
    sc = load_scenario(path)
    arrays = [r for b in res.bags for r in records(b) if isinstance(r, DetectionArray)]
    assert res.false_positives == res.detections and res.detections["chest"] > 10
    for r in arrays:
        cam = sc.cameras[TOPICS.index(r.topic)]
        assert len(r.labels) <= 1 and set(r.labels) <= {"apple"}
        if r.labels:
            assert in_view(cam, r.positions).all()


# -- camera mounts the URDF lacks ----------------------------------------------------------------

PANDA = ROOT.parent / "shared" / "robots" / "panda.urdf"
PANDA_ARM = [f"panda_joint{i}" for i in range(1, 8)]
STAND_MOUNT = {"parent": "world", "xyz": [1.2, 0.0, 0.7], "rpy": [0.0, 0.75, 3.14159265]}
WRIST_MOUNT = {"parent": "panda_hand", "xyz": [0.05, 0.0, 0.04], "joint": "wrist_camera_mount"}


def panda_scenario(tmp_path: Path, urdf: Path = PANDA, base_frame: str = "world",
                   flange: str = "panda_hand") -> Path:
    """A Panda URDF (no cameras in it) with a stand camera on ``base_frame`` and a wrist camera on
    ``flange`` added by ``mount:``; also used on the Panda written from its DH table (test_dh)."""
    return scenario(
        tmp_path, "panda.yaml",
        robot={"urdf": str(urdf), "base_frame": base_frame},
        cameras=[{"name": "stand", "frame": "stand_camera_link", "topic": "/chest", "fov": [1.9, 1.1],
                  "range": [0.3, 2.5], "rate": 10, "mount": {**STAND_MOUNT, "parent": base_frame}},
                 {"name": "wrist", "frame": "wrist_camera_link", "topic": "/arm", "fov": [1.5, 1.0],
                  "range": [0.1, 1.5], "rate": 10, "forward": "z", "mount": {**WRIST_MOUNT, "parent": flange}}],
        truth=[{"joint": "stand_camera_link_joint", "offset": "origin", "value": {"x": 0.01, "y": -0.012, "z": 0.008}},
               {"joints": PANDA_ARM, "offset": "angle", "value": [0.01, -0.012, 0.008, 0.015, -0.01, 0.012, 0.02]},
               {"joint": "wrist_camera_mount", "offset": "origin",
                "value": {"x": 0.006, "y": -0.005, "z": 0.004, "roll": 0.02, "pitch": -0.015, "yaw": 0.01}}],
        calibrate=[{"joint": "stand_camera_link_joint", "offset": "origin", "free": ["x", "y", "z"]},
                   {"joints": PANDA_ARM, "offset": "angle"},
                   {"joint": "wrist_camera_mount", "offset": "origin"}],
        poses={"home": dict(zip(PANDA_ARM, [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]))},
        scenes={"explicit": None, "sample": {"count": 8, "poses": [2, 3], "groups": {"A": {"centre": "home",
                                                                                       "spread": 0.3}}},
                "duration": 1.0, "min_visible": 2, "max_tries": 2000},
        objects={"classes": {"apple": {"radius": 0.035, "count": [3, 5]}},
                 "region": {"x": [0.35, 0.65], "y": [-0.25, 0.25]}},
        detector={"surface": True}, seed=7)


def test_camera_mounts_added_to_a_urdf_without_cameras(tmp_path, capsys):
    """Planning on a robot whose URDF has no cameras: the mounts go into nominal.urdf (the input URDF is
    never touched), truth.urdf carries their true errors, and the generated config calibrates them."""
    if not PANDA.is_file():
        pytest.skip("../shared/robots/panda.urdf is absent")
    from fg_calib.cli import main

    before = PANDA.read_bytes()
    out = tmp_path / "out"
    assert main(["simulate", str(panda_scenario(tmp_path)), "--out", str(out), "--quiet"]) == 0
    assert PANDA.read_bytes() == before
    nominal, truth = load_urdf(out / "nominal.urdf"), load_urdf(out / "truth.urdf")
    stand = se3.xyz_rpy_to_matrix(np.array(STAND_MOUNT["xyz"]), np.array(STAND_MOUNT["rpy"]))
    np.testing.assert_allclose(nominal.get_transform("stand_camera_link", "world"), stand, atol=1e-12)
    assert nominal.joint_map["wrist_camera_mount"].parent == "panda_hand"
    true_stand = stand @ se3.xyz_rpy_to_matrix(np.array([0.01, -0.012, 0.008]), np.zeros(3))
    np.testing.assert_allclose(truth.get_transform("stand_camera_link", "world"), true_stand, atol=1e-12)
    # the rest of the Panda is as written: every original joint origin unchanged in nominal.urdf
    original = load_urdf(PANDA)
    for name, joint in original.joint_map.items():
        np.testing.assert_array_equal(nominal.joint_map[name].origin, joint.origin)

    res = tmp_path / "res"
    assert main(["run", str(out / "config.yaml"), "--out", str(res)]) == 0
    capsys.readouterr()
    doc = yaml.safe_load((res / "calibration.yaml").read_text())
    true = yaml.safe_load((out / "truth.yaml").read_text())["parameters"]
    gauge = {"panda_joint7.angle", "wrist_camera_mount.yaw", "wrist_camera_mount.y"}
    assert [{n for n, c in d["components"].items() if abs(c) > 0.1} for d in doc["unobservable"]] == [gauge]
    checked = observable_vs_truth(doc, true)
    assert len(checked) == 16 - len(gauge)
    for name, est, tru, sig in checked:
        assert abs(est - tru) < 3 * sig, f"{name}: {est:.5f} vs truth {tru:.5f} (sigma {sig:.5f})"


def test_bad_camera_mounts(tmp_path):
    cams = copy.deepcopy(BASE["cameras"])
    cams[1]["mount"] = {"parent": "link6"}  # the demo URDF has arm_camera_link already
    with pytest.raises(SimError, match=r"cameras\[1\]\.mount: URDF .* already has a link 'arm_camera_link'"):
        simulate(scenario(tmp_path, cameras=cams), tmp_path / "out")
    cams[1].update(frame="wrist_cam", mount={"parent": "link_6"})
    with pytest.raises(SimError, match=r"cameras\[1\]\.mount: URDF .* has no link 'link_6' to mount 'wrist_cam' on"):
        simulate(scenario(tmp_path, cameras=cams), tmp_path / "out")
    cams[1]["mount"] = {"parent": "link6", "xyz": [0.1, 0.0]}
    with pytest.raises(SimError, match=r"cameras\[1\]\.mount\.xyz: expected 3 finite numbers"):
        load_scenario(scenario(tmp_path, cameras=cams))
    cams[1]["mount"] = {"parent": "link6", "joint": "joint6"}
    with pytest.raises(SimError, match=r"already has a joint 'joint6'"):
        simulate(scenario(tmp_path, cameras=cams), tmp_path / "out")
    _nothing_left(tmp_path, tmp_path / "out")


def test_per_camera_noise(tmp_path):
    """A camera's own noise: only its detections change (same seed, same draws), by its lateral sigma;
    truth.yaml and the generated config.yaml carry it."""
    quiet = {"drop": 0.0, "label_flip": 0.0, "false_positive": 0.0}
    a = simulate(scenario(tmp_path, "a.yaml", noise="none", detector=quiet), tmp_path / "a")
    cams = copy.deepcopy(BASE["cameras"])
    cams[1]["noise"] = {"stereo": {"sigma_lateral": 0.01}}
    b = simulate(scenario(tmp_path, "b.yaml", noise="none", detector=quiet, cameras=cams), tmp_path / "b")
    cfg = yaml.safe_load((b.out / "config.yaml").read_text())
    assert "noise" not in cfg["cameras"][0] and cfg["cameras"][1]["noise"]["sigma_lateral"] == 0.01
    assert config.load(b.out / "config.yaml").cameras[1].noise.sigma_lateral == 0.01
    truth = yaml.safe_load(b.truth.read_text())["noise"]["cameras"]
    assert truth["arm"]["stereo"]["sigma_lateral"] == 0.01 and truth["chest"]["stereo"]["sigma_lateral"] == 0.0
    moved = []
    for bag in sorted((a.out / "scenes").iterdir()):
        ra, rb = records(bag), records(b.out / "scenes" / bag.name)
        for x, y in zip(ra, rb):
            if isinstance(x, DetectionArray):
                if x.topic == "/chest":
                    assert np.array_equal(x.positions, y.positions)
                else:
                    moved += list(np.linalg.norm(np.asarray(y.positions) - np.asarray(x.positions), axis=1))
    # two lateral components of sigma 0.01 each: RMS deviation 0.01·√2, none along the ray
    ratio = np.sqrt(np.mean(np.square(moved))) / (0.01 * np.sqrt(2))
    assert len(moved) > 30 and abs(ratio - 1) < 0.25, (len(moved), ratio)  # 43 detections: ±8% at 1σ
    cams[1]["noise"] = {"view_sigma": -1.0}
    with pytest.raises(SimError, match=r"cameras\[1\]\.noise\.view_sigma: expected a sigma >= 0"):
        load_scenario(scenario(tmp_path, "c.yaml", cameras=cams))


# -- static stereo share and encoder quantisation -------------------------------------------------

def _view_noise(a: Path, b: Path) -> list[np.ndarray]:
    """Per (bag, camera, view, object) the per-frame noise of run ``b`` against the noise-free run ``a``
    of the same draws, expressed in the ray basis: rows (along, across 1, across 2)."""
    truth = yaml.safe_load((a / "truth.yaml").read_text())
    groups: dict[tuple, list[np.ndarray]] = {}
    for scene in truth["scenes"]:
        ends = [p["end"] for p in scene["poses"]]
        for x, y in zip(records(a / scene["bag"]), records(b / scene["bag"])):
            if not isinstance(x, DetectionArray):
                continue
            view = 0 if x.topic == "/chest" else int(np.searchsorted(ends, x.stamp))
            for p, q in zip(np.asarray(x.positions), np.asarray(y.positions)):
                u = p / np.linalg.norm(p)
                e1 = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
                e1 /= np.linalg.norm(e1)
                d = q - p
                groups.setdefault((scene["bag"], x.topic, view, tuple(np.round(p, 9))), []).append(
                    np.array([d @ u, d @ e1, d @ np.cross(u, e1)]))
    return [np.array(g) for g in groups.values()]


def test_static_share_is_drawn_once_per_view_in_the_stereo_shape(tmp_path):
    """noise.static_share: a view's frames share that part of the stereo variance (along the ray with
    sigma_range, across it with sigma_lateral), the rest is per frame; a frame keeps the full variance."""
    quiet = {"drop": 0.0, "label_flip": 0.0, "false_positive": 0.0}
    scenes = {"explicit": [{"poses": ["above", "left"]}] * 8}
    lat, rng = 0.002, 0.01  # range_a only: sigma_range does not depend on r
    share = 0.5

    def run(name: str, s: float, stereo: dict) -> Path:
        noise = {"stereo": stereo, "static_share": s, "view_sigma": 0.0, "joint_sigma": 0.0}
        return simulate(scenario(tmp_path, f"{name}.yaml", noise=noise, detector=quiet, scenes=scenes),
                        tmp_path / name).out

    a, b = run("a", share, {}), run("b", share, {"sigma_lateral": lat, "range_a": rng})
    views = [g for g in _view_noise(a, b) if len(g) >= 3]
    sigma = np.array([rng, lat, lat])
    # view means against their predicted sigma sigma·sqrt(s + (1 − s)/n): along and across the ray
    z = np.array([g.mean(axis=0) / (sigma * np.sqrt(share + (1 - share) / len(g))) for g in views])
    # within a view the frames scatter with the per-frame part only: sigma²·(1 − s)·(n − 1)/n
    w = np.array([((g - g.mean(axis=0)) ** 2).sum(axis=0) / (sigma**2 * (1 - share) * (len(g) - 1))
                  for g in views])
    along, across = np.sqrt(np.mean(z[:, 0] ** 2)), np.sqrt(np.mean(z[:, 1:] ** 2))
    assert len(views) > 40, len(views)
    assert abs(along - 1) < 0.25 and abs(across - 1) < 0.2, (along, across)
    assert abs(np.mean(w[:, 0]) - 1) < 0.2 and abs(np.mean(w[:, 1:]) - 1) < 0.15, w.mean(axis=0)
    # without a static share the view means average down: sqrt(n) times smaller than with s = 0.5
    assert np.sqrt(np.mean([np.mean(g[:, 0]) ** 2 * len(g) for g in views])) / rng > 2.0
    # s = 1: every frame of a view carries the same noise
    for g in _view_noise(run("a1", 1.0, {}), run("c", 1.0, {"sigma_lateral": lat, "range_a": rng})):
        np.testing.assert_allclose(g, g[:1].repeat(len(g), axis=0), atol=1e-12)
    assert yaml.safe_load((b / "truth.yaml").read_text())["noise"]["static_share"] == share
    cams = copy.deepcopy(BASE["cameras"])
    cams[1]["noise"] = {"static_share": 1.5}
    with pytest.raises(SimError, match=r"cameras\[1\]\.noise\.static_share: expected a share in \[0, 1\]"):
        load_scenario(scenario(tmp_path, "d.yaml", cameras=cams))


def test_joint_states_quantised_to_the_encoder_step(tmp_path):
    """noise.joint_step: every reported joint position is a whole number of steps (after the jitter),
    /tf follows the reported positions; zeros for the new keys leave the bytes as without them."""
    step = 2 * np.pi / 4096
    res = simulate(scenario(tmp_path, "q.yaml", noise={"joint_sigma": 5e-4, "joint_step": float(step)}),
                   tmp_path / "q")
    positions = np.array([js.positions for bag in sorted((res.out / "scenes").iterdir())
                          for js in records(bag) if isinstance(js, JointState)])
    ticks = positions / step
    np.testing.assert_allclose(ticks, np.round(ticks), atol=1e-9, rtol=0)
    assert len(np.unique(positions[:, 0])) > 2  # the jitter still moves it by whole ticks
    assert yaml.safe_load(res.truth.read_text())["noise"]["joint_step"] == pytest.approx(step)
    plain = simulate(scenario(tmp_path, "p.yaml"), tmp_path / "p")
    zeros = simulate(scenario(tmp_path, "z.yaml", noise={"joint_step": 0.0, "static_share": 0.0}), tmp_path / "z")
    fp, fz = files(plain.out), files(zeros.out)
    bags = [k for k in fp if k.startswith("scenes/")]
    assert bags and all(fp[k] == fz[k] for k in bags)
    assert fp["truth.yaml"].replace(b"p.yaml", b"z.yaml") == fz["truth.yaml"]


# -- issue 8's scenario families (data/families, used by bench/accuracy.py) --------------------------

FAMILIES = ROOT / "data" / "families"


def test_family_scenarios_load_and_the_ur5e_urdf_is_the_tools_output(tmp_path):
    """Each family's scenario passes the schema (the Panda's only with ../shared); the committed UR5e
    URDF is what urdf-from-dh writes from the committed DH table (bar the hand-added attribution)."""
    from fg_calib.cli import main

    for name in ("omp", "ur5e") + (("panda",) if PANDA.is_file() else ()):
        sc = load_scenario(FAMILIES / name / "scenario.yaml")
        assert sc.noise.static_share == 0.5 and sc.noise.joint_sigma == 5e-4 and sc.robot.urdf.is_file()
        assert (sc.detector.label_flip, sc.detector.false_positive) == (0.05, 0.02)
    out = tmp_path / "ur5e.urdf"
    assert main(["urdf-from-dh", str(FAMILIES / "ur5e" / "ur5e_dh.yaml"), "--out", str(out), "--quiet"]) == 0

    def body(text: str) -> list[str]:
        return [line for line in text.splitlines() if not line.lstrip().startswith("<!--")]

    committed = (FAMILIES / "ur5e" / "ur5e.urdf").read_text()
    assert "universal-robots.com" in committed
    assert body(committed) == body(out.read_text())
