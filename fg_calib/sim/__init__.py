"""Scenario -> bags + ground truth (``fgcalib simulate SCENARIO.yaml``).

A scenario names a robot (URDF), its cameras, the *true* errors of the real robot against the
nominal URDF (in the calibration's own parameterisation), the scenes (arm poses and objects on a
table), the sensor noise and the detector's failure modes. :func:`simulate` writes what a real robot
would record (``/tf_static`` from the nominal URDF, ``/joint_states`` and ``/tf`` at the *reported*
joint angles, detections of the true object points seen through the *true* kinematics) plus the
ground truth (``truth.yaml``, ``truth.urdf``) and a ready-to-run ``config.yaml`` in the pinned schema.

Truth model (the same parameterisation as the calibration, docs/model.md, "Calibration parameters"):
* origin offset Δ_j: real origin_j = nominal origin_j · Δ_j, Δ from (x, y, z) and URDF rpy;
* angle offset δ_j: real angle = reported angle + δ_j, so the encoders report q_true − δ_j (+ noise).

Everything random comes from one ``np.random.default_rng(seed)`` drawn in a fixed order (truth
offsets, then the scene plans, then each scene's noise), so the same scenario and seed give
byte-identical bags and truth files. Lengths in metres, angles in radians, times in seconds.

Timeline of a scene: the arm holds each pose for ``duration`` and moves (smoothstep, ``move_time``)
to the next; a camera whose chain moves reports empty arrays while moving and for ``settle`` around
each move, a still camera (the chest) keeps detecting. Not modelled: occlusion (every object in a
camera's field of view and range is visible), lens distortion, latency between the cameras
(``detector.joint_lag`` delays the joint states; the persistent failures are in ``detector``, docs/config.md).

Modules: :mod:`~fg_calib.sim.scenario` (schema and loader), :mod:`~fg_calib.sim.model` (truth model),
:mod:`~fg_calib.sim.plan` (scene planning and schedule), :mod:`~fg_calib.sim.render` (bag rendering),
:mod:`~fg_calib.sim.outputs` (truth.yaml, config.yaml, URDFs and :func:`simulate`).
"""

from fg_calib.sim.model import scenario_tree
from fg_calib.sim.outputs import SimResult, simulate
from fg_calib.sim.plan import Progress
from fg_calib.sim.scenario import (
    CameraNoiseSpec,
    CameraSpec,
    DetectorSpec,
    GroupSpec,
    MountSpec,
    NoiseSpec,
    ObjectClassSpec,
    ObjectsSpec,
    OriginValue,
    OutputSpec,
    Pose,
    RandomOrigin,
    RegionSpec,
    RobotSpec,
    SampleSpec,
    Scenario,
    SceneSpec,
    ScenesSpec,
    SimError,
    StereoSpec,
    TruthEntry,
    load_scenario,
    parse_scenario,
)

__all__ = [
    "CameraNoiseSpec",
    "CameraSpec",
    "DetectorSpec",
    "GroupSpec",
    "MountSpec",
    "NoiseSpec",
    "ObjectClassSpec",
    "ObjectsSpec",
    "OriginValue",
    "OutputSpec",
    "Pose",
    "Progress",
    "RandomOrigin",
    "RegionSpec",
    "RobotSpec",
    "SampleSpec",
    "Scenario",
    "SceneSpec",
    "ScenesSpec",
    "SimError",
    "SimResult",
    "StereoSpec",
    "TruthEntry",
    "load_scenario",
    "parse_scenario",
    "scenario_tree",
    "simulate",
]
