"""Still segments under encoder jitter (issue 8, item 3): the demo scenario simulated with joint jitter
(white, and rounded like a 4096-tick encoder), read with ``kinematics.stillness: fixed`` (the rule before)
and ``auto``. Prints per case and rule: views, the arm camera's segments with views against the holds,
tracks dropped as flicker against the false positives written, frames dropped as moving, and the
measured jitter against the truth. With ``--solve`` also the run's held-out cross-camera distance.
It asserts nothing (tests/test_stillness.py holds the assertions).

    python bench/jitter.py [--sigmas 0.0005 0.0015] [--solve]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fg_calib import config  # noqa: E402
from fg_calib.observations import load_dataset  # noqa: E402
from fg_calib.robot import KinematicTree  # noqa: E402
from fg_calib.sim import simulate  # noqa: E402

TICK = 2 * math.pi / 4096


def _scenario(folder: Path, sigma: float, step: float) -> Path:
    data = yaml.safe_load((ROOT / "data" / "demo" / "scenario.yaml").read_text())
    data["robot"]["urdf"] = str(ROOT / "data" / "demo" / data["robot"]["urdf"])
    data["noise"]["joint_sigma"], data["noise"]["joint_step"] = sigma, step
    path = folder / f"scenario_{sigma:g}_{step:.3g}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _held_out(config_path: Path, rule: str, out: Path) -> str:
    """Calibrate through the CLI with ``kinematics.stillness: rule``; the self-check's reading."""
    data = yaml.safe_load(config_path.read_text())
    data.setdefault("kinematics", {})["stillness"] = rule
    path = config_path.with_name(f"config_{rule}.yaml")
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    subprocess.run([sys.executable, "-m", "fg_calib.cli", "run", str(path), "--out", str(out), "--quiet"],
                   check=True, cwd=ROOT, capture_output=True)
    doc = yaml.safe_load((out / "calibration.yaml").read_text())
    return str(doc.get("self_check", {}).get("reading", "no self-check"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sigmas", type=float, nargs="+", default=[1e-4, 5e-4, 1.5e-3])
    ap.add_argument("--solve", action="store_true", help="also calibrate and print the held-out reading")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for sigma in args.sigmas:
            for step in (0.0, TICK):
                res = simulate(_scenario(folder, sigma, step), folder / f"sim_{sigma:g}_{step:.3g}")
                holds = res.poses
                base = config.load(res.config)
                tree = KinematicTree.load(base.robot.urdf, base.robot.base_frame)
                for rule in ("fixed", "auto"):
                    cfg = dataclasses.replace(base, kinematics=dataclasses.replace(base.kinematics, stillness=rule))
                    ds = load_dataset(cfg, tree)
                    arm = [i for i, c in enumerate(ds.cameras) if c.joints]
                    segs = {(v.scene, v.camera, v.segment) for v in ds.views if v.camera in arm}
                    flicker = sum(n for r, n in ds.dropped.items() if "flicker" in r)
                    moving = sum(n for r, n in ds.dropped.items() if "joints moved" in r)
                    jit = np.array([j.sigma for j in ds.joint_jitter.values()])
                    fp = sum(res.false_positives.values())
                    line = (f"jitter {sigma:.1e} step {step:.2e} {rule:5s}: views {len(ds.views):4d}, arm segments "
                            f"{len(segs):3d} / {holds} holds, flicker {flicker:3d} / {fp} "
                            f"false positives, moving frames {moving:4d}, measured jitter {jit.min():.2e}.."
                            f"{jit.max():.2e}")
                    if args.solve:
                        line += "; " + _held_out(res.config, rule, folder / f"out_{sigma:g}_{step:.3g}_{rule}")
                    print(line, flush=True)


if __name__ == "__main__":
    main()
