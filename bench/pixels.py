"""Monocular cameras (issue 10, 2-D pixel observations) over several seeds: the demo's robot with a monocular
stand and wrist camera (tests/test_monocular.py's scenario), or a mixed rig (stereo stand, monocular wrist).

Per seed it simulates 12 scenes to calibrate and 6 held out (same truth), calibrates (no self-check, no report)
and prints: landmarks and 2-D views dropped, the variance factor, the worst observable estimate in σ of its
truth, the pixel residual RMS per camera, the refined focal lengths against the truth (``--focal-error PX``:
the config gives fx = fy = truth + PX and refines them) and the held-out median ray distance against the floor
(the truth URDF on the same held-out views) and the nominal. It asserts nothing.

    python bench/pixels.py [--seeds 2025 7 11] [--mixed] [--focal-error 7.3]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fg_calib import calibration_file, config, pipeline  # noqa: E402
from fg_calib.association import cross_camera_distances  # noqa: E402
from fg_calib.robot import NO_OFFSETS, KinematicTree  # noqa: E402
from tests.helpers import observable_vs_truth  # noqa: E402
from tests.test_monocular import MONO, scenario  # noqa: E402

TRUE_F = 320.0 / np.tan(0.6)  # the scenario's focal length: the 1.2 rad fov over 640 px


def one(tmp: Path, seed: int, cams: tuple[str, ...], focal_error: float | None) -> None:
    train = scenario(tmp, f"train{seed}", seed, 12, cams)
    raw = yaml.safe_load((train / "config.yaml").read_text())
    if focal_error is not None:
        f = float(TRUE_F + focal_error)
        for c in raw["cameras"]:
            if "intrinsics" in c:
                c["intrinsics"] = {"fx": f, "fy": f, "cx": 319.5, "cy": 239.5, "distortion": MONO["distortion"],
                                   "optical": c["intrinsics"]["optical"], "free": ["fx", "fy"]}
    (train / "bench.yaml").write_text(yaml.safe_dump(raw))
    cfg = config.load(train / "bench.yaml")
    run = pipeline.calibrate(pipeline.prepare(cfg))
    doc = calibration_file.document(run)
    truth = yaml.safe_load((train / "truth.yaml").read_text())["parameters"]
    rows = observable_vs_truth(doc, truth)
    worst = max(abs(e - t) / s for _, e, t, s in rows)
    px = {k: round(v["rms_px"], 3) for k, v in doc["residuals"].get("pixels", {}).items()}
    focal = {k: {n: f"{r['estimate'] - TRUE_F:+.2f} ± {r['sigma']:.2f}" for n, r in v["refined"].items()}
             for k, v in doc.get("intrinsics", {}).items() if "refined" in v}
    held_sim = scenario(tmp, f"held{seed}", seed + 1000, 6, cams)
    held_cfg = config.load(held_sim / "config.yaml")
    true_tree = KinematicTree.load(held_sim / "truth.urdf", held_cfg.robot.base_frame)
    held = pipeline.prepare(held_cfg, model=true_tree)
    radius = {o["label"]: o["radius"] for s in yaml.safe_load((held_sim / "truth.yaml").read_text())["scenes"]
              for o in s["objects"]}
    (tmp / "calibrated.urdf").write_bytes(run.prepared.tree.calibrated_urdf(run.offsets))

    def median(tree: KinematicTree) -> float:
        return float(np.median(cross_camera_distances(held.data, held.assoc, tree, NO_OFFSETS, radius)))

    ours, floor, nominal = median(KinematicTree.load(tmp / "calibrated.urdf")), median(true_tree), median(held.tree)
    print(f"seed {seed}: {len(run.prepared.assoc.landmarks)} landmarks, {len(run.problem.pixels)} pixel + "
          f"{len(run.problem.observations)} 3-D observations; variance factor {run.posterior.variance_factor:.3f}; "
          f"worst estimate {worst:.2f} σ of {len(rows)} axes; pixel RMS {px}; focal − truth (px) {focal}; held-out "
          f"median {ours * 1000:.3f} mm vs floor {floor * 1000:.3f} mm ({ours / floor:.3f} x), nominal "
          f"{nominal * 1000:.2f} mm")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[2025, 7, 11])
    ap.add_argument("--mixed", action="store_true", help="a stereo stand camera, a monocular wrist camera")
    ap.add_argument("--focal-error", type=float, default=None, help="px: give fx, fy this far off and refine them")
    args = ap.parse_args()
    cams = ("arm",) if args.mixed else ("chest", "arm")
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            one(Path(tmp), seed, cams, args.focal_error)


if __name__ == "__main__":
    main()
