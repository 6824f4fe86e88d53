"""Plain-file datasets with 2-D pixel observations (docs/config.md, "Plain-file datasets"): a monocular wrist
camera's image points of a known board on the table, written as a YAML samples file and as CSV (intrinsics from
the config), calibrated through ``fgcalib run`` (joint offsets within 3 sigma of the truth the file was made
with); and bad input (a NaN pixel) as one error line naming the file and the entry."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from fg_calib import cli, se3
from fg_calib.camera_model import optical_rotation, project
from fg_calib.robot import KinematicTree
from tests.test_sim_targets import ABOVE, BOARD_POINTS

ROOT = Path(__file__).resolve().parents[1]
URDF = ROOT / "data" / "demo" / "robot.urdf"
ARM = [f"joint{i}" for i in range(1, 7)]
DELTA = dict(zip(ARM, [0.01, -0.015, 0.012, -0.01, 0.015, -0.012]))  # rad; real = reported + delta
THETA = np.array([500.0, 500.0, 320.0, 240.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # fx fy cx cy (px), no distortion
BOARD = se3.xyz_rpy_to_matrix(np.array([0.38, 0.0, 0.0]), np.array([0.0, 0.0, 0.3]))
SIGMA = 0.3  # px


def samples(n: int = 40, seed: int = 3) -> list[dict]:
    """Samples of the reported joints and the board points' noisy pixels under the true joints."""
    tree = KinematicTree.load(URDF, "robot_base_link")
    rng = np.random.default_rng(seed)
    pts = se3.apply(BOARD, np.array([p["xyz"] for p in BOARD_POINTS], dtype=np.float64))
    out: list[dict] = []
    while len(out) < n:
        reported = {j: ABOVE[j] + float(rng.uniform(-0.3, 0.3)) for j in ARM}
        true = {j: reported[j] + DELTA[j] for j in ARM}
        local = se3.apply(se3.inverse(tree.fk("arm_camera_link", true)), pts) @ optical_rotation("", False).T
        uv = project(local, THETA, "plumb_bob")[0] + SIGMA * rng.standard_normal((len(pts), 2))
        seen = (local[:, 2] > 0.1) & (uv[:, 0] > 0) & (uv[:, 0] < 639) & (uv[:, 1] > 0) & (uv[:, 1] < 479)
        if seen.sum() < 4:
            continue
        out.append({"id": f"s{len(out)}", "joints": reported, "observations": [
            {"topic": "/arm", "label": p["label"], "pixel": [float(u), float(v)]}
            for p, (u, v), ok in zip(BOARD_POINTS, uv, seen) if ok]})
    return out


def config(tmp_path: Path, dataset: Path) -> Path:
    doc = {"robot": {"urdf": str(URDF), "base_frame": "robot_base_link"},
           "bags": [{"path": str(dataset), "scene_gap": None}],
           "cameras": [{"name": "arm", "frame": "arm_camera_link", "topic": "/arm", "observation": "pixel",
                        "intrinsics": {"fx": 500.0, "fy": 500.0, "cx": 320.0, "cy": 240.0, "optical": False},
                        "noise": {"pixel_sigma": SIGMA, "pixel_view_sigma": 0.0}}],
           "parameters": [{"joints": ARM, "offset": "angle"}],
           "landmarks": [{"name": "board", "kind": "fixed", "xyz": [0.38, 0.0, 0.0], "rpy": [0.0, 0.0, 0.3],
                          "points": BOARD_POINTS}]}
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def write_csv(path: Path, rows: list[dict]) -> None:
    lines = ["id," + ",".join(ARM) + ",topic,label,u,v"]
    for s in rows:
        q = ",".join(repr(s["joints"][j]) for j in ARM)
        lines += [f"{s['id']},{q},{o['topic']},{o['label']},{o['pixel'][0]!r},{o['pixel'][1]!r}"
                  for o in s["observations"]]
    path.write_text("\n".join(lines) + "\n")


def test_pixel_samples_calibrate_the_arm(tmp_path):
    rows = samples()
    (tmp_path / "samples.yaml").write_text(yaml.safe_dump({"samples": rows}))
    write_csv(tmp_path / "samples.csv", rows)
    docs = []
    for name in ("samples.yaml", "samples.csv"):
        out = tmp_path / f"out_{name}"
        cfg = config(tmp_path, tmp_path / name)
        assert cli.main(["run", str(cfg), "--out", str(out), "--no-check", "--no-report", "--quiet"]) == 0
        docs.append(yaml.safe_load((out / "calibration.yaml").read_text()))
    for doc in docs:
        assert doc["data"]["target_observations"] == sum(len(s["observations"]) for s in rows)
        assert doc["residuals"]["targets"]["board"]["unit"] == "px"
        for j in ARM:
            est, sigma = doc["parameters"][j]["estimate"], doc["parameters"][j]["sigma"]
            assert abs(est - DELTA[j]) <= 3 * sigma + 1e-9 and sigma < 0.003, (j, est, sigma)
    assert all(abs(docs[0]["parameters"][j]["estimate"] - docs[1]["parameters"][j]["estimate"]) < 1e-9 for j in ARM)


def test_nan_pixel_is_one_error_line(tmp_path, capsys):
    rows = samples(6)
    rows[2]["observations"][1]["pixel"][0] = float("nan")
    (tmp_path / "samples.yaml").write_text(yaml.safe_dump({"samples": rows}))
    assert cli.main(["run", str(config(tmp_path, tmp_path / "samples.yaml")), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "samples.yaml" in err[0], err
    assert "samples[2] (id 's2').observations[1]: pixel[0] is nan, not a finite number" in err[0], err
    write_csv(tmp_path / "samples.csv", rows)
    assert cli.main(["run", str(config(tmp_path, tmp_path / "samples.csv")), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "samples.csv: line " in err[0] and "u is nan, not a finite number" in err[0], err


def test_a_point_on_a_pixel_camera_is_refused(tmp_path, capsys):
    rows = samples(6)
    rows[1]["observations"][0] = {"topic": "/arm", "label": "b0", "point": [0.0, 0.0, 0.5]}
    (tmp_path / "samples.yaml").write_text(yaml.safe_dump({"samples": rows}))
    assert cli.main(["run", str(config(tmp_path, tmp_path / "samples.yaml")), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is a point, but the camera of that topic reads pixels" in err[0], err
