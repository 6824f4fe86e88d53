"""Persistent detector failures (the simulator's detector.phantoms, twins, bumps, camera_bias, joint_lag),
each against the clean run of the same seed: it costs at most 10 % of held-out accuracy, and what was
rejected is named in calibration.yaml.

Held-out accuracy as in test_run: the median cross-camera distance on 4 held-out scenes of the clean
simulation (the same truth), evaluated with the calibrated URDF. The failures' own random stream leaves
the other detections those of the clean run, so a case differs from clean only by its failure.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from fg_calib import calibration_file, config, pipeline
from fg_calib.association import cross_camera_distances
from fg_calib.cli import main
from fg_calib.errors import SimError
from fg_calib.experiment.common import find_truth, landmark_centres
from fg_calib.robot import NO_OFFSETS, KinematicTree
from fg_calib.sim import load_scenario

ROOT = Path(__file__).resolve().parents[1]
BAGS = [f"scene_{i:03d}.bag" for i in range(12)]
TRAIN, HELD = BAGS[:8], BAGS[8:]
MAX_COST = 0.10

CASES = {
    # a reflection only one camera sees, persistently: no partner in the other camera
    "phantom, one camera": ({"phantoms": [{"scene": 2, "cameras": ["chest"]}, {"scene": 5, "cameras": ["arm"]}]},
                            {}),
    # both cameras see "an apple", 4 cm apart: within the gate, a wrong cross-camera association
    "phantom, two cameras": ({"phantoms": [{"scene": 3, "cameras": ["chest", "arm"], "separation": 0.04}]}, {}),
    # in every calibration scene: under the nominal model (2 cm off) some are swapped, which the views
    # beyond the rejection threshold reveal; associating again under the first solve recovers them
    "twins 3 cm apart": ({"twins": [{"scene": s, "distance": 0.03} for s in range(8)]}, {}),
    "bumped object": ({"bumps": [{"scene": 2, "distance": 0.05, "pose": 0}]}, {}),
    "biased camera": ({"camera_bias": [{"scene": 3, "camera": "chest", "bias": 0.02}]}, {}),
    # settle 0: the arm camera reports from the first frame of a hold, where the late joint states still move
    "joint states 100 ms late": ({"joint_lag": 0.1}, {"settle": 0.0}),
}


def scenario(tmp: Path, name: str, detector: dict, scenes: dict) -> Path:
    sc = yaml.safe_load((ROOT / "data" / "demo" / "scenario.yaml").read_text())
    sc["robot"]["urdf"] = str(ROOT / "data" / "demo" / "robot.urdf")
    sc["scenes"]["sample"]["count"] = 12
    sc["scenes"]["duration"] = 1.5
    sc["scenes"].update(scenes)
    sc["detector"].update(detector)
    sc["output"]["dir"] = str(tmp / name)
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(sc))
    return path


def simulate(tmp: Path, name: str, detector: dict, scenes: dict) -> Path:
    assert main(["simulate", str(scenario(tmp, name, detector, scenes)), "--quiet"]) == 0
    return tmp / name


def bag_config(sim: Path, bags: list[str], name: str, method: str | None = None) -> config.Config:
    cfg = yaml.safe_load((sim / "config.yaml").read_text())
    cfg["bags"] = [b for b in cfg["bags"] if Path(b["path"]).name in bags]
    if method is not None:
        cfg.setdefault("association", {})["method"] = method
    cfg["output"] = {"dir": f"out_{name}"}
    path = sim / f"{name}.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return config.load(path)


class Bench:
    """The clean simulations (one per scenes: override), their held-out scenes and accuracy."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.clean: dict[str, tuple[Path, float, pipeline.Prepared, dict[str, float]]] = {}

    def held_out(self, scenes: dict) -> tuple[Path, float, pipeline.Prepared, dict[str, float]]:
        """(clean simulation, its held-out accuracy, the held-out scenes, the classes' radii)."""
        key = yaml.safe_dump(scenes)
        if key not in self.clean:
            sim = simulate(self.tmp, f"clean{len(self.clean)}", {}, scenes)
            held = pipeline.prepare(bag_config(sim, HELD, "held"))
            truth = yaml.safe_load((sim / "truth.yaml").read_text())
            radius = {o["label"]: o["radius"] for s in truth["scenes"] for o in s["objects"]}
            run, _ = self.calibrate(sim)
            self.clean[key] = (sim, self.median(run, held, radius), held, radius)
        return self.clean[key]

    def median(self, run, held: pipeline.Prepared, radius: dict[str, float]) -> float:
        urdf = self.tmp / "calibrated.urdf"
        urdf.write_bytes(run.prepared.tree.calibrated_urdf(run.offsets))
        tree = KinematicTree.load(urdf)
        return float(np.median(cross_camera_distances(held.data, held.assoc, tree, NO_OFFSETS, radius)))

    @staticmethod
    def calibrate(sim: Path, method: str | None = None):
        run = pipeline.calibrate(pipeline.prepare(bag_config(sim, TRAIN, "train", method)))
        return run, calibration_file.document(run)


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    return Bench(tmp_path_factory.mktemp("outliers"))


def dropped(doc: dict) -> dict[str, int]:
    return doc["data"]["dropped"]


@pytest.mark.parametrize("method", ["predicted", "fixed"])
@pytest.mark.parametrize("case", list(CASES))
def test_persistent_failure_costs_at_most_ten_percent(bench, case, method):
    """Both association methods (docs/model.md): the default re-associates under the predicted
    uncertainty, ``fixed`` gates under the nominal model and takes one second look."""
    detector, scenes = CASES[case]
    clean_sim, clean, held, radius = bench.held_out(scenes)
    name = case.replace(" ", "_").replace(",", "")
    sim = bench.tmp / name
    if not sim.exists():  # one simulation for both methods
        simulate(bench.tmp, name, detector, scenes)
    run, doc = bench.calibrate(sim, method)
    acc = bench.median(run, held, radius)
    print(f"\n{case} ({method}): held-out {clean * 1000:.2f} mm clean -> {acc * 1000:.2f} mm "
          f"({(acc / clean - 1) * 100:+.1f} %); dropped {dropped(doc)}")
    assert acc <= (1 + MAX_COST) * clean
    names = " | ".join(dropped(doc))
    if case == "phantom, one camera":
        _, clean_doc = bench.calibrate(clean_sim, method)
        key = "objects seen by one camera only"
        assert dropped(doc)[key] == dropped(clean_doc)[key] + 2
    elif case == "phantom, two cameras":
        assert "scene 3, chest camera, apple" in names
        if method == "fixed":
            assert "view rejected after the solve" in names
    elif case == "twins 3 cm apart":
        assert_no_swap(run)
        if method == "fixed":
            assert "re-associated under the first solve's calibration" in names
        _, clean_doc = bench.calibrate(clean_sim, method)
        assert doc["data"]["landmarks"] == clean_doc["data"]["landmarks"] + 8  # every twin a landmark
    elif case == "bumped object":
        assert "chest: scene 2, apple moved" in names and "during a still segment (track split at the jump)" in names
    elif case == "biased camera":
        rejected = [k for k in dropped(doc) if k.startswith("view rejected") and "scene 3, chest camera" in k]
        # fixed: most of the scene's chest views down-weighted, then rejected by name beyond 5 σ; predicted
        # rejects beyond its χ² bound (5.09 σ), which keeps the views just inside it
        assert len(rejected) >= (3 if method == "fixed" else 1)
        assert any(w["scene"] == 3 for w in doc["residuals"]["worst_views"])
    elif case == "joint states 100 ms late":
        _, clean_doc = bench.calibrate(clean_sim, method)
        late = [n for k, n in dropped(doc).items() if "detections while the joints moved" in k]
        assert late and late[0] > 10 * sum(n for k, n in dropped(clean_doc).items() if "while the joints moved" in k)


def assert_no_swap(run) -> None:
    """Every landmark lies on a true object (within 1 cm under the calibration), each on its own: no
    merge, no swap."""
    prep = run.prepared
    truth = find_truth(prep.cfg)
    assert truth is not None
    centres = landmark_centres(prep.data, prep.assoc, prep.tree, run.offsets, run.radii)
    for scene in prep.data.scenes:
        true = truth.centres(scene)
        assert true is not None
        mine = [i for i, lm in enumerate(prep.assoc.landmarks) if lm.scene == scene.index]
        nearest = [int(np.argmin(np.linalg.norm(true - centres[i], axis=1))) for i in mine]
        error = [float(np.min(np.linalg.norm(true - centres[i], axis=1))) for i in mine]
        assert len(set(nearest)) == len(nearest)
        assert max(error) < 0.01


def test_defaults_leave_the_demo_dataset_unchanged():
    det = load_scenario(ROOT / "data" / "demo" / "scenario.yaml").detector
    assert not det.persistent and det.joint_lag == 0.0


@pytest.mark.parametrize("detector, message", [
    ({"phantoms": [{"scene": 12, "cameras": ["chest"]}]}, "detector.phantoms[0].scene: scene 12 does not exist"),
    ({"phantoms": [{"scene": 0, "cameras": ["chets"]}]}, "no camera 'chets' (did you mean 'chest'?)"),
    ({"camera_bias": [{"scene": 0, "camera": "wrist"}]}, "detector.camera_bias[0].camera: no camera 'wrist'"),
    ({"joint_lag": -0.1}, "detector.joint_lag: expected a time >= 0 s"),
    ({"bumps": [{"scene": 0, "distance": -1}]}, "detector.bumps[0].distance: expected a distance >= 0"),
])
def test_bad_failure_keys_are_named(tmp_path, detector, message):
    with pytest.raises(SimError, match=message.replace("[", r"\[").replace("]", r"\]").replace("(", r"\(")
                       .replace(")", r"\)").replace("?", r"\?")):
        load_scenario(scenario(tmp_path, "bad", detector, {}))


def test_the_terminal_names_what_was_rejected(tmp_path, capsys):
    """Through the CLI: the run's summary lists the split track and the rejected views by scene and camera."""
    detector = {"bumps": [{"scene": 2}], "camera_bias": [{"scene": 3, "camera": "chest"}]}
    sim = simulate(tmp_path, "both", detector, {})
    cfg = bag_config(sim, TRAIN, "train")
    capsys.readouterr()
    assert main(["run", str(cfg.source), "--out", str(tmp_path / "out")]) == 0
    out = " ".join(capsys.readouterr().err.split())  # the summary is on stderr
    assert "chest: scene 2, apple moved" in out
    assert "view rejected after the solve" in out and "scene 3, chest camera" in out
    doc = yaml.safe_load((tmp_path / "out" / "calibration.yaml").read_text())
    assert any("scene 3, chest camera" in k for k in doc["data"]["dropped"])
