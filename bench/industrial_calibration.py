"""Real data: industrial_calibration's 205 target-pose measurements (configs/industrial_calibration.yaml)
through fg_calib's pipeline. Prints the in-sample and 5-fold held-out position / orientation differences
(both fold layouts), the nominal- vs calibrated-DH comparison for the DH rows of joint 1 (upstream's code)
and joint 2 (its README), and the unobservable directions. Needs ../shared (skips otherwise).

    PYTHONPATH=. python bench/industrial_calibration.py
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from fg_calib import config, pipeline, pose_check
from fg_calib.config import ParameterConfig

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "industrial_calibration.yaml"
DATA = ROOT.parent / "shared" / "data" / "external" / "industrial_calibration_kinematic" / "measurements.yaml"
CAMERA = ParameterConfig(("metrology_camera_joint",), "origin", ("x", "y", "z", "roll", "pitch", "yaw"), 0.5, 0.5)
# DH offsets as origin offsets (docs/model.md, "Pose observations"), upstream's prior 0.005 (m, rad)
ROW1 = (ParameterConfig(("j1",), "origin", ("z", "yaw"), 0.005, 0.005),  # d1, theta1
        ParameterConfig(("j2",), "origin", ("y", "pitch"), 0.005, 0.005))  # a1, alpha1 (pitch up to the d1 gauge)
ROW2 = (ParameterConfig(("j2",), "origin", ("z", "yaw"), 0.005, 0.005),  # d2, theta2
        ParameterConfig(("flange",), "origin", ("x", "roll"), 0.005, 0.005))  # a2, alpha2


def stats(pos: np.ndarray, ang: np.ndarray) -> str:
    return (f"position mean {pos.mean() * 1e3:.3f} mm (std {pos.std() * 1e3:.3f}), orientation mean "
            f"{np.degrees(ang.mean()):.4f} deg (std {np.degrees(ang.std()):.4f})")


def main() -> int:
    if not DATA.is_file():
        print(f"skipped: {DATA} is absent")
        return 0
    base = config.load(CONFIG)
    for name, params in (("nominal DH (camera + target)", (CAMERA,)),
                         ("DH row 1 free (upstream's code)", (CAMERA, *ROW1)),
                         ("DH row 2 free (the config; upstream's README)", (CAMERA, *ROW2))):
        cfg = dataclasses.replace(base, parameters=params)
        t0 = time.perf_counter()
        run = pipeline.calibrate(pipeline.prepare(cfg))
        views, pos, ang = pose_check.in_sample(run.prepared)
        print(f"== {name}: {run.solution.status} in {run.solution.iterations} iterations, "
              f"{time.perf_counter() - t0:.2f} s; variance factor {run.posterior.variance_factor:.2f}")
        print(f"   in-sample ({len(views)} poses): {stats(pos, ang)}")
        for layout in pose_check.FOLD_LAYOUTS:
            cv = pose_check.cross_validate(run.prepared, layout)
            print(f"   5-fold held-out, {layout}: {stats(cv.position, cv.orientation)} ({cv.time_s:.2f} s)")
        sigma = dict(zip([a.name for a in run.posterior.axes], run.posterior.sigma))
        free = {n: (float(e), float(sigma[n])) for spec in run.prepared.specs
                for n, e in zip(spec.axis_names, spec.local(run.solution.values))
                if spec.joint not in ("metrology_camera_joint", "target_joint")}
        if free:
            print("   DH offsets (estimate, sigma; prior 0.005): "
                  + ", ".join(f"{n} {e:+.2e} ({s:.1e})" for n, (e, s) in free.items()))
        for d in run.observability.unobservable:
            print(f"   unobservable: {d.text}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
