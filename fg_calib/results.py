"""What the stages hand on: the prepared data of a run, a solved and analysed run, and its self-check.

Kept apart from pipeline.py so that the export stage (calibration_file.py, report.py) can read a run
without importing the pipeline that makes it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from fg_calib import analysis
from fg_calib.association import Association
from fg_calib.config import Config
from fg_calib.graph import ParamSpec, Problem
from fg_calib.noise_model import NoiseEstimate
from fg_calib.observations import Dataset
from fg_calib.robot import KinematicTree, Offsets
from fg_calib.solve import SolveResult


@dataclass
class Prepared:
    cfg: Config
    tree: KinematicTree
    specs: list[ParamSpec]
    data: Dataset
    assoc: Association
    timings: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class HeldParameters:
    """Hold mode's record (recalibrate package doc): the run estimates only the freed parameters, as
    corrections on the earlier calibration; everything else keeps the earlier result's entry."""

    specs: tuple[ParamSpec, ...]  # every configured parameter, in config order
    earlier: dict[str, dict[str, Any]]  # the earlier calibration.yaml's entries of the held parameters
    change: Offsets  # the freed parameters' correction (the run's offsets are the totals)
    covariance_names: tuple[str, ...]  # every parameter axis in config order, then the radii
    covariance: np.ndarray  # freed axes with the held ones' earlier covariance propagated; held blocks: earlier

    @property
    def held(self) -> tuple[str, ...]:
        """Names of the parameters kept at their earlier estimate (config order)."""
        return tuple(self.earlier)


@dataclass(frozen=True)
class Recalibration:
    """How a ``fgcalib recalibrate`` run came about, recorded into its calibration.yaml."""

    mode: Literal["hold", "keep_covariance"]
    freed: tuple[str, ...]  # the --free joints
    parent: dict[str, Any]  # the earlier result: path, sha256 of its calibration.yaml, fg_calib version
    hold: HeldParameters | None = None  # hold mode only


@dataclass(frozen=True)
class Figure:
    """Median and 90th percentile of per-landmark cross-camera distances (m)."""

    median: float
    p90: float

    @classmethod
    def of(cls, x: np.ndarray) -> Figure:
        if len(x) == 0:
            return cls(float("nan"), float("nan"))
        return cls(float(np.median(x)), float(np.percentile(x, 90)))


@dataclass(frozen=True)
class SceneCheck:
    scene: int  # the scene's index (as in cross_camera.per_scene)
    bag: str
    landmarks: int
    held_out_median: float  # m
    in_sample_median: float
    nominal_median: float


@dataclass(frozen=True)
class SelfCheck:
    """The held-out self-check of a run (selfcheck.py; docs/model.md, "Held-out self-check")."""

    method: Literal["k-fold", "leave-one-scene-out"]
    folds: int
    held_out: Figure  # every landmark under the fold that left its scene out
    in_sample: Figure  # the full solution on its own data
    nominal: Figure  # the nominal URDF
    generalises: bool
    reading: str  # one plain sentence
    outlier_scenes: tuple[int, ...]  # scene indices
    scenes: tuple[SceneCheck, ...]
    held_out_distances: np.ndarray  # per landmark (assoc order), m: each under the fold that left it out
    # candidates after the first: (scene index, held-out median with the scenes named before it left out too)
    rechecked: tuple[tuple[int, float], ...]
    fold_iterations: tuple[int, ...]
    time_s: float


@dataclass(frozen=True)
class MeasureCheck:
    """One measure of the target self-check (heldout.MEASURES: ``point_mm``, ``pixel_px``, ``position_mm``,
    ``orientation_deg``), over the observations of its kind, in its unit."""

    name: str
    unit: str  # mm | px | deg
    held_out: analysis.Stats  # each observation under the fold that left it out
    in_sample: analysis.Stats  # the full solution
    nominal: analysis.Stats  # the nominal URDF (and the landmarks' nominal poses)
    expected_rms: float  # the RMS a held-out observation has if the model is right (noise + covariance)
    overfits: bool  # held-out RMS above selfcheck.GENERALISES_RATIO × in-sample
    fits: bool  # held-out RMS within selfcheck.EXPECTED_RATIO × expected
    outlier_scenes: tuple[int, ...]  # scene indices
    reading: str


@dataclass(frozen=True)
class TargetScene:
    scene: int  # the scene's index
    bag: str
    observations: int
    held_out_median: dict[str, float]  # per measure name, in its unit
    in_sample_median: dict[str, float]
    nominal_median: dict[str, float]


@dataclass(frozen=True)
class TargetCheck:
    """The held-out self-check of the fixed and attached landmarks' observations (selfcheck.check_targets)."""

    method: Literal["k-fold", "leave-one-scene-out", "k-fold-segments"]
    folds: int
    measures: tuple[MeasureCheck, ...]
    generalises: bool
    reading: str  # the measures' readings, "; "-joined
    outlier_scenes: tuple[int, ...]
    scenes: tuple[TargetScene, ...]
    # per observation (Problem.target_observations order), per measure name: the errors held out, in-sample
    # and nominal (NaN for observations of another kind), and the observation's scene index
    held_out_errors: dict[str, np.ndarray]
    in_sample_errors: dict[str, np.ndarray]
    nominal_errors: dict[str, np.ndarray]
    scene_index: np.ndarray
    fold_iterations: tuple[int, ...]
    time_s: float


@dataclass(frozen=True)
class AssociationHistory:
    """How the solve loop reached the run's association (calibration.yaml ``data.association``)."""

    method: str  # association.method: fixed | predicted
    solves: int  # solves of the loop (the χ² or second-look passes included)
    rejected: int  # views rejected by name after the association (beyond the χ² / second-look threshold)
    rounds: int = 0  # predicted: associate -> solve rounds
    landmarks_per_round: tuple[int, ...] = ()  # predicted: landmarks solved in each round
    changed_per_round: tuple[int, ...] = ()  # predicted: landmarks the round's solution re-associated
    second_look: bool = False  # fixed: the second look re-associated under the first solve's calibration


@dataclass
class RunResult:
    prepared: Prepared
    problem: Problem
    solution: SolveResult
    posterior: analysis.Posterior
    observability: analysis.Observability
    offsets: Offsets
    radii: dict[str, float]
    cross_before: np.ndarray  # per landmark, m
    cross_after: np.ndarray
    residual_before: np.ndarray  # per observation, m
    residual_after: np.ndarray
    timings: dict[str, float]
    recalibration: Recalibration | None = None  # set by recalibrate (None: a plain run)
    self_check: SelfCheck | None = None  # set by ``fgcalib run`` (None: skipped, or too few scenes)
    # the association as first made, when the second look (pipeline.solve_with_second_look) changed it:
    # the self-check predicts the scenes as recorded, so a scene whose views were rejected still shows
    recorded: Association | None = None
    noise_estimate: NoiseEstimate | None = None  # set when noise.estimate (pipeline.solve_estimating_noise)
    association: AssociationHistory | None = None  # set by pipeline.calibrate
    # set by ``fgcalib run --pose-folds``: the k-fold held-out check of the pose views, calibration.yaml's
    # ``pose_check`` block (pose_check.block)
    pose_check: dict[str, Any] | None = None
    # set by ``fgcalib run``: the held-out self-check of the fixed and attached landmarks (None: skipped, or
    # the rig has none); calibration.yaml's ``self_check.targets``
    target_check: TargetCheck | None = None
