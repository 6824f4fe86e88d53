"""``fgcalib experiment``: the thesis's experiments (docs/outputs.md, "fgcalib experiment") reproduced on our product.

* solvers (Exp. 1, solvers.py): our LM / Dogleg / Gauss-Newton next to the thesis's scipy trf / dogbox /
  lm (baseline.py) × surface offsets; cross-camera distance after, time, bounds hit.
* spread (Exp. 2, spread.py): each scene calibrated alone from zero; per-parameter mean/std across scenes
  next to the posterior sigma of the all-scenes solve, with the unobservable directions marked (the
  thesis's large spreads of joint 6 and the arm camera's roll are that gauge, not overfitting).
* groups (Exp. 3, groups.py): cross-camera distance per pose group (the bags' ``group`` tags) before/after.
* perturbation (Exp. 4, perturbation.py): simulate a scenario, calibrate; simulate it again with one
  link's truth shifted (new seed), then recalibrate (a) everything from zero, (b) only the camera mounts
  from zero, (c) only the shifted link from the earlier result (fg_calib.recalibrate, hold mode).
* Exp. 5 (grasping) cannot run in software: when the config's data has a ``truth.yaml`` (beside the
  config or its URDF, as ``fgcalib simulate`` writes it) solvers and groups report a simulated "grasp
  success": the fraction of objects whose mean-of-the-cameras centre is within 1 cm of the true centre
  (common.py, with the inputs, options and data every experiment shares).

Every experiment writes ``experiment.yaml`` (numbers), PNG plots and a README.md table into its folder
(output.py), atomically (export.atomic_dir, driver.py). Lengths in m (tables in mm), angles in rad.

Each experiment's function lives in its module (``fg_calib.experiment.solvers.solvers``); the package
exports what the command needs: :func:`run`, the options and the error class.
"""

from fg_calib.experiment.common import DEFAULT_OFFSETS, ExperimentError, Options, parse_offsets
from fg_calib.experiment.driver import EXPERIMENTS, NAMES, Outcome, run

__all__ = ["DEFAULT_OFFSETS", "EXPERIMENTS", "NAMES", "ExperimentError", "Options", "Outcome", "parse_offsets", "run"]
