"""What every experiment shares: its options and errors, its input (config or scenario), the data read
once (``Loaded``), the ground truth of simulated data and the simulated grasp success, and the free axes
as calibration.yaml names them."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fg_calib import baseline, config, pipeline, se3, sweep
from fg_calib.association import Association, associate, camera_centres
from fg_calib.config import Config, ObjectsConfig, read_yaml
from fg_calib.errors import ExperimentError
from fg_calib.graph import ParamSpec, parameter_specs
from fg_calib.observations import DataError, Dataset, Scene, load_dataset
from fg_calib.robot import KinematicTree, Offsets
from fg_calib.schema import load_yaml

DEFAULT_OFFSETS = (0.0, 0.02, 0.035, 0.05)  # m, the thesis's Exp. 1
GRASP_TOLERANCE = 0.01  # m: a grasp "succeeds" when the estimated centre is this close to the truth
TRUTH_MATCH = 0.06  # m: a landmark farther than this from every true object is not an object (skipped)
NO_TRUTH_NOTE = "grasp success skipped: no truth.yaml beside the config or its URDF (simulated data only)"


@dataclass(frozen=True)
class Options:
    offsets: tuple[float, ...] = DEFAULT_OFFSETS
    shift: float = 0.03  # m or rad
    link: str = "chest_camera_joint"
    axis: str = "y"
    engine: sweep.Engine = sweep.Engine()  # where the independent solves run (serial by default)


def parse_offsets(text: str | None) -> tuple[float, ...]:
    if text is None:
        return DEFAULT_OFFSETS
    try:
        values = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ExperimentError(f"--offsets {text!r}: expected comma-separated metres, e.g. 0,0.02,0.035,0.05") from None
    if not values or any(not math.isfinite(v) or v < 0 for v in values):
        raise ExperimentError(f"--offsets {text!r}: give at least one offset, each >= 0 (m)")
    return values


# -- inputs --------------------------------------------------------------------------------------

def input_kind(path: Path) -> str:
    """'config' (has bags:) or 'scenario' (has calibrate:/scenes:, for fgcalib simulate)."""
    raw = read_yaml(path, ExperimentError, "config or scenario file")
    if isinstance(raw, dict) and "bags" in raw:
        return "config"
    if isinstance(raw, dict) and ("calibrate" in raw or "scenes" in raw):
        return "scenario"
    raise ExperimentError(f"{path} is neither a calibration config (with 'bags:') nor a simulation scenario "
                          "(with 'calibrate:' and 'scenes:')")


def absolute_scenario(raw: dict[str, Any], source: Path) -> dict[str, Any]:
    """The scenario with its URDF path absolute, so the copy can live in another folder."""
    out = dict(raw)
    robot = dict(out.get("robot") or {})
    if "urdf" in robot:
        robot["urdf"] = str((source.parent / str(robot["urdf"])).resolve())
    out["robot"] = robot
    return out


def simulate(raw: dict[str, Any], path: Path, out: Path) -> Path:
    """Write the scenario ``raw`` to ``path``, simulate it into ``out``; its config."""
    from fg_calib import sim

    path.write_text(yaml.safe_dump(raw, sort_keys=False), encoding="utf-8")
    sim.simulate(path, out)
    return out / "config.yaml"


# -- ground truth (simulated data) ----------------------------------------------------------------

@dataclass(frozen=True)
class Truth:
    """Ground truth of simulated data (truth.yaml of fgcalib simulate)."""

    path: Path
    parameters: dict[str, Any]  # calibration.yaml naming
    scenes: tuple[tuple[Path, float, float, np.ndarray], ...]  # (bag, start, end, object centres (k, 3))

    def centres(self, scene: Scene) -> np.ndarray | None:
        bag = scene.bag.resolve()
        for b, start, end, c in self.scenes:
            if b == bag and start - 1.0 <= scene.start and scene.end <= end + 1.0:
                return c
        return None

    def axis_values(self, specs: Sequence[ParamSpec]) -> dict[str, float]:
        out = {}
        for s in specs:
            t = self.parameters.get(s.name)
            if not isinstance(t, dict):
                continue
            for a in s.free:
                out[f"{s.joint}.{a}"] = float(t["estimate"][a] if s.kind == "origin" else t["estimate"])
        return out


def find_truth(cfg: Config) -> Truth | None:
    """truth.yaml beside the config or its URDF, if it describes exactly the config's bags."""
    here = [cfg.source.parent] if cfg.source is not None else []
    bags = {p.resolve() for p, _ in cfg.bag_paths()}
    for folder in dict.fromkeys(here + [cfg.robot.urdf.parent]):
        path = folder / "truth.yaml"
        if not path.is_file():
            continue
        try:
            doc = load_yaml(path)
            scenes = tuple((Path(path.parent / s["bag"]).resolve(), float(s["start"]), float(s["end"]),
                            np.array([o["centre"] for o in s["objects"]], dtype=np.float64).reshape(-1, 3))
                           for s in doc["scenes"])
            params = dict(doc["parameters"])
        except (yaml.YAMLError, KeyError, TypeError, ValueError):
            continue  # not a truth file of ours: no grasp numbers, nothing else depends on it
        if bags <= {s[0] for s in scenes}:
            return Truth(path, params, scenes)
    return None


# -- the data, read once --------------------------------------------------------------------------

@dataclass
class Loaded:
    """A config's data read once; the experiments re-associate it per variant."""

    cfg: Config
    tree: KinematicTree
    specs: list[ParamSpec]
    data: Dataset
    truth: Truth | None

    @property
    def truth_path(self) -> str | None:
        return str(self.truth.path) if self.truth else None


def load(cfg_path: Path) -> Loaded:
    cfg = config.load(cfg_path)
    tree = KinematicTree.load(cfg.robot.urdf, cfg.robot.base_frame)
    specs = parameter_specs(cfg, tree)
    return Loaded(cfg, tree, specs, load_dataset(cfg, tree), find_truth(cfg))


def prepared(base: Loaded, cfg: Config) -> pipeline.Prepared:
    """``pipeline.prepare`` on already-read data (the variant may change objects/solver/parameters)."""
    assoc = associate(base.data, base.tree, cfg.objects.surface_offset, cfg.objects.classes, cfg.association.gate,
                      cfg.association.labels, cfg.landmarks)
    if not assoc.landmarks:
        raise DataError(f"{cfg.source}: no object was seen by two cameras: run 'fgcalib inspect' on it")
    return pipeline.Prepared(cfg, base.tree, parameter_specs(cfg, base.tree), base.data, assoc)


def with_offset(cfg: Config, offset: float) -> Config:
    """One surface offset for every class, as the thesis had (per-class radii are dropped)."""
    return replace(cfg, objects=ObjectsConfig(surface_offset=offset, classes={}))


def scene_subset(assoc: Association, scene: int) -> Association:
    lms = [replace(lm, index=i) for i, lm in enumerate(lm for lm in assoc.landmarks if lm.scene == scene)]
    return Association(lms, assoc.dropped, [t for t in assoc.targets if t.scene == scene])


# -- free axes ------------------------------------------------------------------------------------

def axis_estimates(specs: Sequence[ParamSpec], offsets: Offsets) -> dict[str, float]:
    """Free axes as in calibration.yaml: origin offsets as x, y, z, roll, pitch, yaw of Δ; angles δ."""
    out: dict[str, float] = {}
    for s in specs:
        if s.kind == "origin":
            d = se3.xyz_rpy_dict(offsets.origin[s.joint])
            out.update({f"{s.joint}.{a}": d[a] for a in s.free})
        else:
            out[f"{s.joint}.angle"] = float(offsets.angle[s.joint])
    return out


def axis_bounds(specs: Sequence[ParamSpec]) -> dict[str, float]:
    return {n: float(b) for s in specs for n, b in zip(s.axis_names, s.bound)}


def is_rotation(axis: str) -> bool:
    return axis.rsplit(".", 1)[-1] in ("roll", "pitch", "yaw", "angle")


def at_bound(value: float, bound: float) -> bool:
    return abs(value) >= bound * (1 - baseline.AT_BOUND)


def bounds_state(values: Mapping[str, float], bounds: Mapping[str, float]) -> tuple[str, tuple[str, ...]]:
    """'inside', 'at bound' or 'beyond', and the axes concerned."""
    at = tuple(n for n, v in values.items() if at_bound(v, bounds[n]))
    beyond = tuple(n for n in at if abs(values[n]) > bounds[n] * (1 + 1e-9))
    return ("beyond" if beyond else "at bound" if at else "inside"), (beyond or at)


def largest(values: Mapping[str, float]) -> tuple[float, float]:
    """Max |value| over the translation axes (m) and over the rotation axes and angles (rad)."""
    t = [abs(v) for n, v in values.items() if not is_rotation(n)]
    r = [abs(v) for n, v in values.items() if is_rotation(n)]
    return (max(t, default=0.0), max(r, default=0.0))


# -- simulated grasp success (the thesis's Exp. 5) ---------------------------------------------------

def landmark_centres(data: Dataset, assoc: Association, tree: KinematicTree, offsets: Offsets,
                     radius: Mapping[str, float]) -> np.ndarray:
    """Per landmark, the mean of the cameras' centre estimates (what a grasp would aim at), (n, 3)."""
    out = [np.mean(camera_centres(data, lm, tree, offsets, radius), axis=0) for lm in assoc.landmarks]
    return np.array(out).reshape(-1, 3)


def grasp_success(prep: pipeline.Prepared, truth: Truth | None, offsets: Offsets,
                  radius: Mapping[str, float], mask: np.ndarray | None = None) -> float | None:
    """Fraction of the landmarks (that match a true object) aimed within GRASP_TOLERANCE of it."""
    if truth is None:
        return None
    est = landmark_centres(prep.data, prep.assoc, prep.tree, offsets, radius)
    hits, total = 0, 0
    for i, lm in enumerate(prep.assoc.landmarks):
        if mask is not None and not mask[i]:
            continue
        centres = truth.centres(prep.data.scenes[lm.scene])
        if centres is None or not len(centres):
            continue
        d = float(np.min(np.linalg.norm(centres - est[i], axis=1)))
        if d > TRUTH_MATCH:
            continue
        total += 1
        hits += d <= GRASP_TOLERANCE
    return hits / total if total else None
