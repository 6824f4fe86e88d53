"""What the stages hand on: the prepared data of a run, and a solved and analysed run.

Kept apart from pipeline.py so that the export stage (report.py) can read a run without importing
the pipeline that makes it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fg_calib import analysis
from fg_calib.association import Association
from fg_calib.config import Config
from fg_calib.graph import ParamSpec, Problem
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
    extra: dict[str, Any] = field(default_factory=dict)  # recorded into calibration.yaml (e.g. parent result)
