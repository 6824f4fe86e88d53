"""Bad input for the landmark kinds: config checks (one line naming the key), an attached link the URDF lacks,
a label claimed twice, a landmark label never detected (a warning, not an error); ``run --incremental`` on
landmark rigs (the batch solve's answer)."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from fg_calib import cli, config, se3
from fg_calib.config import ConfigError
from fg_calib.robot import KinematicTree, Offsets
from fg_calib.sim import simulate
from tests.test_sim_targets import STAND, write

ROOT = Path(__file__).resolve().parents[1]
DEMO_URDF = ROOT / "data" / "demo" / "robot.urdf"
LED = {"name": "led", "kind": "attached", "link": "end_link", "labels": ["led"]}


def parse(landmarks, **changes):
    data = {"robot": {"urdf": str(DEMO_URDF)}, "bags": [{"path": "x.bag"}],
            "cameras": [{"name": "chest", "frame": "chest_camera_link", "topic": "/chest"}],
            "parameters": [{"joint": "joint1", "offset": "angle"}], "landmarks": landmarks, **changes}
    return config.parse(data, Path("/tmp/cfg.yaml"))


@pytest.mark.parametrize(("landmarks", "key", "needle"), [
    ([LED, {**LED, "labels": ["other"]}], r"landmarks\[1\]\.name", "already landmarks[0]"),
    ([LED, {**LED, "name": "board", "labels": ["led"]}], r"landmarks\[1\]\.labels\[0\]",
     "label 'led' is already landmark 'led''s"),
    ([{"name": "a", "kind": "fixed", "points": [{"label": "m0"}], "xyz": [0, 0, 0]},
      {"name": "b", "kind": "fixed", "points": [{"label": "m1"}, {"label": "m0", "xyz": [0.1, 0, 0]}],
       "xyz": [0, 0, 0]}], r"landmarks\[1\]\.points\[1\]\.label", "already landmark 'a''s"),
    ([{"name": "apples", "kind": "free", "labels": ["apple"], "free": ["x"]}], r"landmarks\[0\]\.free",
     "a free landmark has no pose axes"),
    ([{**LED, "link": None}], r"landmarks\[0\]\.link", "required for an attached landmark"),
    ([{**LED, "free": ["roll"]}], r"landmarks\[0\]\.free", "no orientation the data can fix"),
    ([{"name": "board", "kind": "fixed", "labels": ["b"], "free": ["x"]}], r"landmarks\[0\]\.free",
     "y, z not free, but no xyz"),
    ([{**LED, "xyz": [0, 0]}], r"landmarks\[0\]\.xyz", "expected 3 numbers"),
    ([{**LED, "labels": []}], r"landmarks\[0\]\.labels", "required"),
    ([{**LED, "kind": "glued"}], r"landmarks\[0\]\.kind", "not one of free, fixed, attached"),
])
def test_config_errors_name_the_key(landmarks, key, needle):
    with pytest.raises(ConfigError, match=key) as err:
        parse(landmarks)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_a_pixel_camera_without_intrinsics_is_refused():
    cams = [{"name": "chest", "frame": "chest_camera_link", "topic": "/chest", "observation": "pixel"}]
    with pytest.raises(ConfigError, match=r"cameras\[0\]\.intrinsics: required for observation: pixel"):
        parse([], cameras=cams)
    assert parse([]).cameras[0].observation == "point"


def test_attached_frame_on_the_robot():
    cfg = parse([{**LED, "xyz": [0.1, 0.0, 0.0], "free": ["x", "y", "z"]}])
    tree = KinematicTree.load(DEMO_URDF).with_landmarks(cfg.landmarks)
    assert tree.joints["led_joint"].parent == "end_link" and "led" in tree.links
    q = {f"joint{i}": 0.2 for i in range(1, 7)}
    assert abs(tree.fk("led", q)[:3, 3] - tree.fk("end_link", q)[:3, :3] @ [0.1, 0, 0]
               - tree.fk("end_link", q)[:3, 3]).max() < 1e-12
    assert tree.with_landmarks(cfg.landmarks) is tree  # idempotent
    moved = Offsets({"led_joint": se3.xyz_rpy_to_matrix(np.array([0.01, 0, 0]), np.zeros(3)),
                     "arm_camera_joint": se3.xyz_rpy_to_matrix(np.array([0.01, 0, 0]), np.zeros(3))})
    urdf = tree.calibrated_urdf(moved)
    assert b"led_joint" not in urdf and urdf != tree.source  # the landmark joint stays out, the mount is patched


def _one_line_error(capsys, argv) -> str:
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


@pytest.fixture(scope="module")
def stand_sim(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("stand")
    rig = copy.deepcopy(STAND)
    rig["scenes"] = {"sample": {"count": 4, "poses": 3, "groups": {"A": {"centre": "above", "spread": 0.3}}},
                     "duration": 0.6, "move_time": 0.4, "settle": 0.1, "min_visible": 0, "max_tries": 400}
    return simulate(write(tmp, rig), tmp / "sim")


def _config_with(sim, tmp_path: Path, landmarks) -> Path:
    doc = yaml.safe_load(sim.config.read_text())
    doc["landmarks"] = landmarks
    doc["robot"]["urdf"] = str(sim.out / "nominal.urdf")
    doc["bags"] = [{**b, "path": str(sim.out / b["path"])} for b in doc["bags"]]
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def test_attached_link_not_in_the_urdf(stand_sim, tmp_path, capsys):
    path = _config_with(stand_sim, tmp_path, [{**LED, "link": "end_lnk"}])
    line = _one_line_error(capsys, ["run", str(path), "--out", str(tmp_path / "out")])
    assert "landmarks[0].link" in line and "no frame 'end_lnk' (did you mean 'end_link'?)" in line


def test_label_in_two_landmarks_is_one_error_line(stand_sim, tmp_path, capsys):
    path = _config_with(stand_sim, tmp_path, [LED, {"name": "spot", "kind": "fixed", "labels": ["led"],
                                                    "xyz": [0.3, 0.0, 0.0]}])
    line = _one_line_error(capsys, ["run", str(path), "--out", str(tmp_path / "out")])
    assert "landmarks[1].labels[0]: label 'led' is already landmark 'led''s" in line


def test_a_label_never_detected_is_a_warning(stand_sim, tmp_path, capsys):
    path = _config_with(stand_sim, tmp_path, [LED, {"name": "ghost", "kind": "fixed", "labels": ["ghost"],
                                                    "xyz": [0.3, 0.0, 0.0]}])
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--out", str(out), "--no-check", "--no-report", "--quiet"]) == 0
    dropped = yaml.safe_load((out / "calibration.yaml").read_text())["data"]["dropped"]
    assert any("landmark ghost (fixed): no view of label 'ghost'" in k for k in dropped), dropped
    capsys.readouterr()
    assert cli.main(["inspect", str(path)]) in (0, 2)  # inspect does not crash on the new kinds
    seen = capsys.readouterr()
    assert "landmark kinds: free 0 (0 observations), fixed 0 (0 observations), attached 1" in seen.out + seen.err


def _flat_params(doc: dict) -> dict[str, tuple[float, float]]:
    out = {}
    for name, p in doc["parameters"].items():
        est, sig = p["estimate"], p["sigma"]
        for axis in est if isinstance(est, dict) else [None]:
            out[f"{name}.{axis}"] = (est[axis], sig[axis]) if axis else (est, sig)
    return out


def _incremental_matches_batch(path: Path, tmp_path: Path) -> dict:
    batch, inc = tmp_path / "batch", tmp_path / "inc"
    assert cli.main(["run", str(path), "--out", str(batch), "--no-check", "--no-report", "--quiet"]) == 0
    assert cli.main(["run", str(path), "--incremental", "--out", str(inc), "--no-check", "--no-report", "--quiet"]) == 0
    b, i = (yaml.safe_load((d / "calibration.yaml").read_text()) for d in (batch, inc))
    assert i["solver"]["method"] == "isam2" and i["solver"]["status"] == "converged"
    assert sum(u["observations"] for u in i["solver"]["updates_per_scene"]) == i["data"]["target_observations"] > 0
    xb, xi = _flat_params(b), _flat_params(i)
    for k, (est, sigma) in xb.items():
        assert abs(xi[k][0] - est) <= 1e-4 * sigma + 1e-15, (k, xi[k][0], est, sigma)
    assert i["residuals"]["variance_factor"] == pytest.approx(b["residuals"]["variance_factor"], rel=1e-6)
    return i


def test_incremental_with_an_attached_landmark(stand_sim, tmp_path):
    """--incremental adds each scene's views of a gripper LED (estimated position) with the scene: the
    answer is the batch solve's."""
    inc = _incremental_matches_batch(_config_with(stand_sim, tmp_path, [{**LED, "xyz": [0.05, 0.03, 0.02],
                                                                          "free": ["x", "y", "z"]}]), tmp_path)
    assert "led_joint" in inc["parameters"]


def test_incremental_with_a_fixed_board_in_pixels(tmp_path):
    """A monocular wrist camera seeing a board of unknown pose: the board's Pose3 variable enters with the
    first scene that sees it, each scene's 2-D views with the scene; the answer is the batch solve's."""
    from tests.test_pixel_targets import monocular
    from tests.test_sim_targets import WRIST

    rig = monocular(WRIST)
    rig["scenes"] = {"sample": {"count": 4, "poses": 3, "groups": {"A": {"centre": "above", "spread": 0.35}}},
                     "duration": 0.6, "move_time": 0.4, "settle": 0.1, "min_visible": 0, "max_tries": 400}
    sim = simulate(write(tmp_path, rig), tmp_path / "sim")
    inc = _incremental_matches_batch(sim.config, tmp_path)
    assert len(inc["solver"]["updates_per_scene"]) == 4 and "board" in inc["fixed_landmarks"]
