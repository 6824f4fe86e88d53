"""Real data: industrial_calibration's 205 target-pose measurements (configs/industrial_calibration.yaml).

The Done-when of issue 10 for this rig: through `fgcalib run`, converged with mean position / orientation
differences between measured and predicted target poses <= 0.5 mm / 0.05 deg in-sample and, 5-fold
cross-validated in both fold layouts of ../shared's README (interleaved index mod 5, contiguous blocks),
<= 0.55 mm / 0.055 deg held out; the DH offsets of the positioner's second row gain nothing over the
nominal DH, and the rig's unobservable directions are those derived by hand (docs/model.md, "Pose
observations"). Skips without ../shared.
"""

import dataclasses
from pathlib import Path

import gtsam
import numpy as np
import pytest
import yaml

from fg_calib import analysis, cli, config, pipeline, pose_check, se3
from fg_calib.config import ParameterConfig
from fg_calib.robot import KinematicTree

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "industrial_calibration.yaml"
DATA = ROOT.parent / "shared" / "data" / "external" / "industrial_calibration_kinematic" / "measurements.yaml"
pytestmark = pytest.mark.skipif(not DATA.is_file(), reason="../shared/data/external is absent")
ROW2 = {"j2.z", "j2.yaw", "flange.x", "flange.roll"}  # d2, theta2, a2, alpha2
ROW1 = (ParameterConfig(("j1",), "origin", ("z", "yaw"), 0.005, 0.005),  # d1, theta1
        ParameterConfig(("j2",), "origin", ("y", "pitch"), 0.005, 0.005))  # a1, alpha1


@pytest.fixture(scope="module")
def run():
    return pipeline.calibrate(pipeline.prepare(config.load(CONFIG)))


@pytest.mark.parametrize("layout", pose_check.FOLD_LAYOUTS)
def test_fgcalib_run_fits_and_predicts_held_out_poses(tmp_path, layout):
    out = tmp_path / "out"
    assert cli.main(["run", str(CONFIG), "--out", str(out), "--quiet", "--no-report", "--pose-folds", layout]) == 0
    doc = yaml.safe_load((out / "calibration.yaml").read_text(encoding="utf-8"))
    assert doc["solver"]["status"] == "converged"
    pose = doc["residuals"]["pose"]["metrology"]
    assert pose["observations"] == 205
    assert pose["position_mm"]["after"]["mean"] <= 0.5
    assert pose["orientation_deg"]["after"]["mean"] <= 0.05
    assert pose["position_mm"]["before"]["mean"] > 50.0  # the initial guesses are off by centimetres
    held = doc["pose_check"]
    assert held["layout"] == layout and held["folds"] == 5 and held["views"] == 205
    assert held["position_mm"]["mean"] <= 0.55 and held["orientation_deg"]["mean"] <= 0.055
    assert held["position_mm"]["mean"] >= pose["position_mm"]["after"]["mean"] - 1e-3  # held out is no better
    # the second row's four DH offsets: every one a combination the data cannot determine
    assert len(doc["unobservable"]) == 4


def test_the_fold_layouts():
    """README: interleaved = index mod 5 in file order; contiguous blocks of ~41."""
    assert pose_check.fold_of(12, 5, "interleaved").tolist() == [0, 1, 2, 3, 4, 0, 1, 2, 3, 4, 0, 1]
    blocks = pose_check.fold_of(205, 5, "blocks")
    assert np.bincount(blocks).tolist() == [41] * 5 and np.all(np.diff(blocks) >= 0)


def test_the_second_dh_row_gains_nothing_and_is_named_unobservable(run):
    """d2, theta2 sit right before joint 2's motion and commute with it, a2, alpha2 after it: all four move
    into the target's mount. The analysis names a 4-dimensional null space inside exactly those axes, the
    prior holds them at zero, and the fit equals the nominal-DH fit."""
    axes = [a.name for a in run.posterior.axes]
    for d in run.observability.unobservable:
        inside = sum(v * v for k, v in d.components.items() if k in ROW2)
        assert inside > 0.999, d.components
    assert len(run.observability.unobservable) == 4
    # structural: at any joint positions (analysis.absorbed_constants), so no recording can fix them
    assert {d.kind for d in run.observability.unobservable} == {"structural"}
    assert all("absorbs" in d.note and "target_joint" in d.note for d in run.observability.unobservable)
    sigma = dict(zip(axes, run.posterior.sigma))
    assert all(sigma[a] == pytest.approx(0.005, rel=1e-3) for a in ROW2)  # the prior's, the data adds nothing
    nominal = dataclasses.replace(run.prepared.cfg, parameters=run.prepared.cfg.parameters[:1])
    _, p0, a0 = pose_check.in_sample(pipeline.prepare(nominal))
    _, p1, a1 = pose_check.in_sample(run.prepared)
    assert abs(p1.mean() - p0.mean()) < 1e-3 * p0.mean() and abs(a1.mean() - a0.mean()) < 1e-3 * a0.mean()


def test_the_first_dh_row_a1_alpha1_observable_d1_theta1_not(run):
    """Upstream's code frees joint 1's row: d1, theta1 (before joint 1's motion) trade against the camera
    stand, a1, alpha1 (between the axes) are determined by the data."""
    cfg = dataclasses.replace(run.prepared.cfg, parameters=(run.prepared.cfg.parameters[0], *ROW1))
    row1 = pipeline.calibrate(pipeline.prepare(cfg))
    assert len(row1.observability.unobservable) == 2
    for d in row1.observability.unobservable:
        assert sum(v * v for k, v in d.components.items() if k in ("j1.z", "j1.yaw")) > 0.999
        assert d.kind == "structural" and "metrology_camera_joint" in d.note  # the stand carries them
    sigma = dict(zip([a.name for a in row1.posterior.axes], row1.posterior.sigma))
    assert sigma["j2.y"] < 0.05 * 0.005 and sigma["j2.pitch"] < 0.05 * 0.005


def _pose3(t):
    return gtsam.Pose3(np.asarray(t, dtype=np.float64))


def _moved(run, changes):
    """The solution with origin offsets replaced: {joint: new 4x4 Δ}."""
    values = gtsam.Values(run.solution.values)
    for s in run.prepared.specs:
        if s.joint in changes:
            values.update(s.key, _pose3(changes[s.joint]))
    return values


def test_hand_derived_gauges_leave_every_prediction_unchanged(run):
    """The exact (finite) gauges of docs/model.md: moving a Tz·Rz through joint 2's motion into the target
    mount, or the flange's Tx·Rx into it, changes no predicted pose; moving the camera alone does."""
    tree = KinematicTree.load(run.prepared.cfg.robot.urdf, "positioner_base").with_landmarks(
        run.prepared.cfg.landmarks)
    delta = {s.joint: s.value(run.solution.values) for s in run.prepared.specs if s.kind == "origin"}
    mount = tree.joints["target_joint"].origin
    flange_f = tree.joints["flange"].origin @ delta["flange"]
    g = se3.transform(se3.rot_axis(np.array([0.0, 0.0, 1.0]), 2e-3), np.array([0.0, 0.0, 1e-3]))  # Tz·Rz
    h = se3.transform(se3.rot_axis(np.array([1.0, 0.0, 0.0]), 2e-3), np.array([1e-3, 0.0, 0.0]))  # Tx·Rx
    tail = flange_f @ mount
    gauges = {
        "d2, theta2": {"j2": delta["j2"] @ g,
                       "target_joint": se3.inverse(tail) @ se3.inverse(g) @ tail @ delta["target_joint"]},
        "a2, alpha2": {"flange": delta["flange"] @ h,
                       "target_joint": se3.inverse(mount) @ se3.inverse(h) @ mount @ delta["target_joint"]},
    }
    _, pos, ang = analysis.pose_residuals(run.problem, run.solution.values)
    for name, change in gauges.items():
        _, p, a = analysis.pose_residuals(run.problem, _moved(run, change))
        assert np.abs(p - pos).max() < 1e-9 and np.abs(a - ang).max() < 1e-9, name
    camera = {"metrology_camera_joint": delta["metrology_camera_joint"] @ g}
    _, p, _ = analysis.pose_residuals(run.problem, _moved(run, camera))
    assert np.abs(p - pos).max() > 1e-4  # the camera alone is no gauge: the check can fail


def test_the_metrology_noise_estimated_from_the_poses(run):
    """noise.estimate on the 205 real poses (configured 0.3 mm / 0.5 mrad): the sensor's position and
    rotation σ's with standard errors σ/√(2·r) (r ≈ 609 redundant rows each: 1218 = 6·205 − 12 of the 16
    axes and the target's 6 the data determine), the variance factor 1 but for the 4 structural axes its
    dof counts (1218/1214), and the mount's σ's from the estimated noise."""
    cfg = dataclasses.replace(run.prepared.cfg, noise=dataclasses.replace(run.prepared.cfg.noise, estimate=True))
    est_run = pipeline.calibrate(pipeline.prepare(cfg))
    est = est_run.noise_estimate
    assert est is not None and est.converged
    (cam,) = est.cameras
    assert cam.kind == "pose" and cam.views == 205 and cam.redundancy == pytest.approx(1218, abs=0.5)
    sig = cam.sigmas()
    assert 0.2e-3 < sig["pose_position"].value < 0.35e-3 and 0.4e-3 < sig["pose_rotation"].value < 0.7e-3, sig
    for s in sig.values():
        assert s.se == pytest.approx(s.value / np.sqrt(cam.redundancy), rel=0.2)
    assert est_run.posterior.variance_factor == pytest.approx(1218 / 1214, rel=2e-3)
    before = dict(zip([a.name for a in run.posterior.axes], run.posterior.sigma))
    after = dict(zip([a.name for a in est_run.posterior.axes], est_run.posterior.sigma))
    mount = [a for a in before if a.startswith("metrology_camera_joint.")]
    assert all(after[a] != before[a] for a in mount) and all(0.8 < after[a] / before[a] < 1.05 for a in mount)
