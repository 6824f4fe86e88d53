"""``fgcalib experiment``: the thesis's experiments (THESIS.md, "Experiments") reproduced on our product.

* solvers (Exp. 1): our LM / Dogleg / Gauss-Newton next to the thesis's scipy trf / dogbox / lm
  (baseline.py) × surface offsets; cross-camera distance after, time, bounds hit.
* spread (Exp. 2): each scene calibrated alone from zero; per-parameter mean/std across scenes next
  to the posterior sigma of the all-scenes solve, with the unobservable directions marked (the
  thesis's large spreads of joint 6 and the arm camera's roll are that gauge, not overfitting).
* groups (Exp. 3): cross-camera distance per pose group (the bags' ``group`` tags) before/after.
* perturbation (Exp. 4): simulate a scenario, calibrate; simulate it again with one link's truth
  shifted (new seed), then recalibrate (a) everything from zero, (b) only the camera mounts from
  zero, (c) only the shifted link from the earlier result (fg_calib.recalibrate, hold mode).
* Exp. 5 (grasping) cannot run in software: when the config's data has a ``truth.yaml`` (beside
  the config or its URDF, as ``fgcalib simulate`` writes it) solvers and groups report a simulated
  "grasp success": the fraction of objects whose mean-of-the-cameras centre is within 1 cm of the
  true centre.

Every experiment writes ``experiment.yaml`` (numbers), PNG plots and a README.md table into its
folder, atomically (export.atomic_dir). Lengths in m (tables in mm), angles in rad.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from fg_calib import baseline, config, export, pipeline, se3
from fg_calib.association import Association, associate, class_radius, cross_camera_distances
from fg_calib.config import AXES, Config, ObjectsConfig, read_yaml
from fg_calib.graph import ParamSpec, parameter_specs
from fg_calib.observations import CameraChain, DataError, Dataset, Scene, View, load_dataset, view_point_base
from fg_calib.robot import NO_OFFSETS, KinematicTree, Offsets
from fg_calib.solve import SolveError

EXPERIMENTS = ("solvers", "spread", "groups", "perturbation")
NAMES = EXPERIMENTS + ("all",)
DEFAULT_OFFSETS = (0.0, 0.02, 0.035, 0.05)  # m, the thesis's Exp. 1
OUR_METHODS: dict[str, Literal["levenberg_marquardt", "dogleg", "gauss_newton"]] = {
    "LM": "levenberg_marquardt", "Dogleg": "dogleg", "GN": "gauss_newton"}
GRASP_TOLERANCE = 0.01  # m: a grasp "succeeds" when the estimated centre is this close to the truth
TRUTH_MATCH = 0.06  # m: a landmark farther than this from every true object is not an object (skipped)
UNOBSERVABLE_COMPONENT = 0.3  # an axis with at least this weight in a null direction is marked


class ExperimentError(Exception):
    """An experiment that cannot run on the given input (wrong file kind, bad option)."""


@dataclass(frozen=True)
class Options:
    offsets: tuple[float, ...] = DEFAULT_OFFSETS
    shift: float = 0.03  # m or rad
    link: str = "chest_camera_joint"
    axis: str = "y"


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
            doc = yaml.safe_load(path.read_text(encoding="utf-8"))
            scenes = tuple((Path(path.parent / s["bag"]).resolve(), float(s["start"]), float(s["end"]),
                            np.array([o["centre"] for o in s["objects"]], dtype=np.float64).reshape(-1, 3))
                           for s in doc["scenes"])
            params = dict(doc["parameters"])
        except (yaml.YAMLError, KeyError, TypeError, ValueError):
            continue  # not a truth file of ours: no grasp numbers, nothing else depends on it
        if bags <= {s[0] for s in scenes}:
            return Truth(path, params, scenes)
    return None


@dataclass
class Loaded:
    """A config's data read once; the experiments re-associate it per variant."""

    cfg: Config
    tree: KinematicTree
    specs: list[ParamSpec]
    data: Dataset
    truth: Truth | None


def load(cfg_path: Path) -> Loaded:
    cfg = config.load(cfg_path)
    tree = KinematicTree.load(cfg.robot.urdf, cfg.robot.base_frame)
    specs = parameter_specs(cfg, tree)
    return Loaded(cfg, tree, specs, load_dataset(cfg, tree), find_truth(cfg))


def prepared(base: Loaded, cfg: Config) -> pipeline.Prepared:
    """``pipeline.prepare`` on already-read data (the variant may change objects/solver/parameters)."""
    assoc = associate(base.data, base.tree, cfg.objects.surface_offset, cfg.objects.classes, cfg.association.gate,
                      cfg.association.labels)
    if not assoc.landmarks:
        raise DataError(f"{cfg.source}: no object was seen by two cameras: run 'fgcalib inspect' on it")
    return pipeline.Prepared(cfg, base.tree, parameter_specs(cfg, base.tree), base.data, assoc)


def with_offset(cfg: Config, offset: float) -> Config:
    """One surface offset for every class, as the thesis had (per-class radii are dropped)."""
    return replace(cfg, objects=ObjectsConfig(surface_offset=offset, classes={}))


def scene_subset(assoc: Association, scene: int) -> Association:
    lms = [replace(lm, index=i) for i, lm in enumerate(lm for lm in assoc.landmarks if lm.scene == scene)]
    return Association(lms, assoc.dropped)


def axis_estimates(specs: Sequence[ParamSpec], offsets: Offsets) -> dict[str, float]:
    """Free axes as in calibration.yaml: origin offsets as x, y, z, roll, pitch, yaw of Δ; angles δ."""
    out: dict[str, float] = {}
    for s in specs:
        if s.kind == "origin":
            xyz, rpy = se3.matrix_to_xyz_rpy(offsets.origin[s.joint])
            d = dict(zip(AXES, [*xyz, *rpy]))
            out.update({f"{s.joint}.{a}": float(d[a]) for a in s.free})
        else:
            out[f"{s.joint}.angle"] = float(offsets.angle[s.joint])
    return out


def axis_bounds(specs: Sequence[ParamSpec]) -> dict[str, float]:
    return {n: float(b) for s in specs for n, b in zip(s.axis_names, s.bound)}


def is_rotation(axis: str) -> bool:
    return axis.rsplit(".", 1)[-1] in ("roll", "pitch", "yaw", "angle")


def bounds_state(values: Mapping[str, float], bounds: Mapping[str, float]) -> tuple[str, tuple[str, ...]]:
    """'inside', 'at bound' or 'beyond', and the axes concerned."""
    at = tuple(n for n, v in values.items() if abs(v) >= bounds[n] * (1 - baseline.AT_BOUND))
    beyond = tuple(n for n in at if abs(values[n]) > bounds[n] * (1 + 1e-9))
    return ("beyond" if beyond else "at bound" if at else "inside"), (beyond or at)


def landmark_centres(data: Dataset, assoc: Association, tree: KinematicTree, offsets: Offsets,
                     radius: Mapping[str, float]) -> np.ndarray:
    """Per landmark, the mean of the cameras' centre estimates (what a grasp would aim at), (n, 3)."""
    out = []
    for lm in assoc.landmarks:
        per_cam: dict[int, list[np.ndarray]] = {}
        for v in lm.views:
            view: View = data.views[v]
            cam: CameraChain = data.cameras[view.camera]
            per_cam.setdefault(view.camera, []).append(view_point_base(view, cam, tree, offsets,
                                                                       radius.get(lm.label, 0.0)))
        out.append(np.mean([np.mean(p, axis=0) for p in per_cam.values()], axis=0))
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


def _plain(x: Any) -> Any:
    return export._plain(x)  # noqa: SLF001 - the same numpy -> YAML conversion as calibration.yaml


def _mm(x: float | None) -> str:
    return "—" if x is None or not math.isfinite(x) else f"{x * 1000:.2f}"


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{100 * x:.0f}%"


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def _print_table(console: Any, title: str, header: Sequence[str], rows: Sequence[Sequence[str]]) -> None:
    if console is None:
        return
    from rich.table import Table

    t = Table(title=title)
    for i, h in enumerate(header):
        t.add_column(h, justify="left" if i == 0 else "right")
    for r in rows:
        t.add_row(*r)
    console.print(t)


# -- Exp. 1: solvers ------------------------------------------------------------------------------

@dataclass(frozen=True)
class SolverRow:
    solver: str  # LM | Dogleg | GN (ours) | trf | dogbox | lm (the thesis's)
    formulation: str  # factor graph | thesis (scipy)
    offset: float  # m
    landmarks: int
    median_before: float  # m, cross-camera distance (the row's own surface offset)
    mean_before: float
    median_after: float
    mean_after: float
    time_s: float  # the solve alone (ours: the GTSAM iterations; thesis: least_squares)
    evaluations: int  # iterations (ours) or residual evaluations nfev (scipy)
    status: str
    bounds: str  # inside | at bound | beyond
    bound_axes: tuple[str, ...]
    largest_translation: float  # m, max |estimate| over translation axes
    largest_rotation: float  # rad, over rotation axes and angle offsets
    grasp_before: float | None
    grasp_after: float | None
    estimates: dict[str, float]
    after: tuple[float, ...] = field(default=(), repr=False)  # per landmark (for the plot only)

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        del d["after"]
        return d


@dataclass(frozen=True)
class SolversResult:
    config: str
    offsets: tuple[float, ...]
    rows: tuple[SolverRow, ...]
    before: dict[float, tuple[float, ...]]  # offset -> per-landmark distance before (plot)
    truth: str | None
    notes: tuple[str, ...]


def _largest(values: Mapping[str, float]) -> tuple[float, float]:
    t = [abs(v) for n, v in values.items() if not is_rotation(n)]
    r = [abs(v) for n, v in values.items() if is_rotation(n)]
    return (max(t, default=0.0), max(r, default=0.0))


def _row(solver: str, formulation: str, offset: float, prep: pipeline.Prepared, truth: Truth | None,
         before: np.ndarray, offsets: Offsets | None, time_s: float, evaluations: int, status: str,
         values: Mapping[str, float]) -> SolverRow:
    radius = {lm.label: offset for lm in prep.assoc.landmarks}
    after = (cross_camera_distances(prep.data, prep.assoc, prep.tree, offsets, radius) if offsets is not None
             else np.full(len(before), np.nan))
    state, axes = bounds_state(values, axis_bounds(prep.specs)) if values else ("—", ())
    lt, lr = _largest(values)
    g0 = grasp_success(prep, truth, NO_OFFSETS, radius)
    g1 = grasp_success(prep, truth, offsets, radius) if offsets is not None else None
    return SolverRow(solver, formulation, offset, len(prep.assoc.landmarks), float(np.median(before)),
                     float(np.mean(before)), float(np.median(after)), float(np.mean(after)), time_s, evaluations,
                     status, state, axes, lt, lr, g0, g1, dict(values), tuple(map(float, after)))


def solvers(base: Loaded, offsets: Sequence[float]) -> SolversResult:
    rows: list[SolverRow] = []
    before_all: dict[float, tuple[float, ...]] = {}
    for off in offsets:
        cfg0 = with_offset(base.cfg, off)
        prep = prepared(base, cfg0)
        radius = {lm.label: off for lm in prep.assoc.landmarks}
        before = cross_camera_distances(prep.data, prep.assoc, prep.tree, NO_OFFSETS, radius)
        before_all[off] = tuple(map(float, before))
        for name, method in OUR_METHODS.items():
            p = replace(prep, cfg=replace(cfg0, solver=replace(cfg0.solver, method=method)))
            try:
                run = pipeline.calibrate(p)
            except SolveError as err:
                rows.append(_row(name, "factor graph", off, p, base.truth, before, None, float("nan"), 0,
                                 f"failed: {' '.join(str(err).split())[:80]}", {}))
                continue
            rows.append(_row(name, "factor graph", off, p, base.truth, before, run.offsets, run.solution.time_s,
                             run.solution.iterations, run.solution.status, axis_estimates(p.specs, run.offsets)))
        for scipy_method in baseline.METHODS:
            res = baseline.calibrate(cfg0, prep.tree, prep.data, prep.assoc, scipy_method, radius)
            status = "converged" if res.success else ("max_nfev" if res.status == 0 else res.message)
            rows.append(_row(scipy_method, "thesis (scipy)", off, prep, base.truth, before,
                             res.offsets if res.status != -2 else None, res.time_s, res.nfev, status,
                             res.axis_values() if res.status != -2 else {}))
    notes = ["each row uses one surface offset for every class (the thesis's setup), also in its distances",
             "time_s is the solve alone: our GTSAM iterations (not the covariance), or scipy's least_squares",
             "evaluations: iterations for ours, residual evaluations (nfev, 2-point Jacobians) for scipy",
             "bounds: the config's priors bounds; lm (unbounded) can leave them; ours have a soft barrier"]
    if base.truth is None:
        notes.append("grasp success skipped: no truth.yaml beside the config or its URDF (simulated data only)")
    return SolversResult(str(base.cfg.source), tuple(offsets), tuple(rows), before_all,
                         str(base.truth.path) if base.truth else None, tuple(notes))


def _solver_table(res: SolversResult, full: bool = False) -> tuple[list[str], list[list[str]]]:
    """``full``: with the axes at/beyond the bounds named (README); the console table stays narrow."""
    header = ["solver", "offset mm", "before", "after", "mean after", "time s", "evals", "status", "bounds",
              "max|t| mm", "max|rot|"]
    if res.truth:
        header += ["grasp before", "grasp after"]
    rows = []
    for r in res.rows:
        bounds = r.bounds if not r.bound_axes else (
            f"{r.bounds}: {', '.join(r.bound_axes)}" if full else f"{r.bounds} ({len(r.bound_axes)})")
        row = [f"{'ours' if r.formulation == 'factor graph' else 'thesis'} {r.solver}", f"{r.offset * 1000:g}",
               _mm(r.median_before), _mm(r.median_after), _mm(r.mean_after), f"{r.time_s:.3f}", str(r.evaluations),
               "ok" if r.status == "converged" else r.status, bounds,
               f"{r.largest_translation * 1000:.1f}", f"{r.largest_rotation:.3f}"]
        if res.truth:
            row += [_pct(r.grasp_before), _pct(r.grasp_after)]
        rows.append(row)
    return header, rows


def write_solvers(res: SolversResult, out: Path) -> None:
    export.write_yaml(out / "experiment.yaml", {
        "experiment": "solvers (THESIS.md Exp. 1)", "config": res.config, "offsets": list(res.offsets),
        "truth": res.truth, "units": "m, rad, s; distances per landmark between the cameras' estimates",
        "notes": list(res.notes), "rows": [r.as_dict() for r in res.rows]})
    plt = _plt()
    fig, axes = plt.subplots(1, len(res.offsets), figsize=(3.6 * len(res.offsets), 3.6), sharey=True, squeeze=False)
    for ax, off in zip(axes[0], res.offsets):
        mine = [r for r in res.rows if r.offset == off]
        data = [np.array(res.before[off]) * 1000] + [np.array(r.after) * 1000 for r in mine]
        labels = ["before"] + [r.solver for r in mine]
        colors = ["#f4a582"] + ["#92c5de" if r.formulation == "factor graph" else "#a6dba0" for r in mine]
        bp = ax.boxplot(data, patch_artist=True)
        for patch, c in zip(bp["boxes"], colors):
            patch.set_facecolor(c)
        ax.set_xticks(range(1, len(labels) + 1), labels, rotation=45, fontsize=8)
        ax.set_title(f"offset {off * 1000:g} mm", fontsize=9)
    axes[0][0].set_ylabel("cross-camera distance (mm)")
    fig.suptitle("before (orange), ours (blue), thesis scipy (green)", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "solvers.png", dpi=90)
    plt.close(fig)
    header, rows = _solver_table(res, full=True)
    (out / "README.md").write_text(
        "# Exp. 1: solvers × surface offsets\n\n"
        f"Config: `{res.config}`. Cross-camera distances in mm (median before/after, mean after, over landmarks); "
        "`solvers.png` has the boxplots.\n\n"
        + _md_table(header, rows) + "\n" + "".join(f"* {n}\n" for n in res.notes), encoding="utf-8")


# -- Exp. 2: spread across scenes ---------------------------------------------------------------

@dataclass(frozen=True)
class SpreadRow:
    axis: str
    mean: float  # over the scenes, each calibrated alone from zero (ours)
    std: float  # sample std (ddof 1)
    scene_sigma: float  # median over the scenes of each one's posterior sigma (what the spread should be)
    thesis_mean: float  # the same with the thesis's trf
    thesis_std: float
    thesis_at_bound: int  # scenes whose trf estimate sits at the bound (the bound, not the data, limits the spread)
    all_scenes: float  # estimate from all scenes at once (ours)
    posterior_sigma: float  # its posterior sigma
    prior_sigma: float
    unobservable: bool  # in a null direction of the all-scenes data (weight >= UNOBSERVABLE_COMPONENT)
    component: float  # its largest |weight| in a null direction
    weak: bool  # in a weakly determined direction
    truth: float | None
    per_scene: tuple[float, ...]
    per_scene_thesis: tuple[float, ...]


@dataclass(frozen=True)
class SpreadResult:
    config: str
    scenes: tuple[int, ...]
    rows: tuple[SpreadRow, ...]
    unobservable: tuple[str, ...]  # direction texts
    notes: tuple[str, ...]


def _std(x: Sequence[float]) -> float:
    return float(np.std(x, ddof=1)) if len(x) > 1 else float("nan")


def spread(base: Loaded) -> SpreadResult:
    prep = prepared(base, base.cfg)
    run = pipeline.calibrate(prep)
    names = [a.name for a in run.posterior.axes if not a.name.startswith("radius.")]
    sigma = dict(zip([a.name for a in run.posterior.axes], run.posterior.sigma))
    prior = {a.name: a.prior_sigma for a in run.posterior.axes}
    weight: dict[str, float] = {}
    for d in run.observability.unobservable:
        for n, c in d.components.items():
            weight[n] = max(weight.get(n, 0.0), abs(c))
    weak = {n for d in run.observability.weak for n, c in d.components.items() if abs(c) >= UNOBSERVABLE_COMPONENT}
    all_est = axis_estimates(prep.specs, run.offsets)
    scenes = sorted({lm.scene for lm in prep.assoc.landmarks})
    ours: list[dict[str, float]] = []
    scene_sigma: list[dict[str, float]] = []
    thesis: list[dict[str, float]] = []
    for s in scenes:
        sub = replace(prep, assoc=scene_subset(prep.assoc, s), timings={})
        one = pipeline.calibrate(sub)
        ours.append(axis_estimates(prep.specs, one.offsets))
        scene_sigma.append(dict(zip([a.name for a in one.posterior.axes], map(float, one.posterior.sigma))))
        thesis.append(baseline.calibrate(prep.cfg, prep.tree, prep.data, sub.assoc, "trf").axis_values())
    truth = base.truth.axis_values(prep.specs) if base.truth else {}
    bounds = axis_bounds(prep.specs)
    rows = []
    for n in names:
        x = [e[n] for e in ours]
        y = [e[n] for e in thesis]
        at_bound = sum(abs(v) >= bounds[n] * (1 - baseline.AT_BOUND) for v in y)
        rows.append(SpreadRow(n, float(np.mean(x)), _std(x), float(np.median([e[n] for e in scene_sigma])),
                              float(np.mean(y)), _std(y), at_bound, all_est[n], float(sigma[n]),
                              float(prior[n]), weight.get(n, 0.0) >= UNOBSERVABLE_COMPONENT, weight.get(n, 0.0),
                              n in weak, truth.get(n), tuple(x), tuple(y)))
    notes = ("per-scene calibrations start from zero with the config's priors (ours) or its bounds (thesis trf)",
             "std is the sample std (ddof 1) over the scenes; scene σ the median of the per-scene posterior "
             "sigmas: std ≈ scene σ means the spread is the noise the error bars already promise",
             "trf at bound: scenes whose thesis estimate sits on the configured bound (there the bound, not "
             "the data, limits the thesis's spread)",
             "unobservable: the axis has weight >= 0.3 in a null direction of the all-scenes data; there the "
             "prior decides the estimate, so a large per-scene spread is that gauge, not overfitting")
    return SpreadResult(str(base.cfg.source), tuple(prep.data.scenes[s].index for s in scenes), tuple(rows),
                        tuple(d.text for d in run.observability.unobservable), notes)


def _fmt_axis(name: str, v: float | None) -> str:
    if v is None or not math.isfinite(v):
        return "—"
    return f"{v:+.4f}" if is_rotation(name) else f"{v * 1000:+.2f}"


def _spread_table(res: SpreadResult) -> tuple[list[str], list[list[str]]]:
    header = ["axis (mm | rad)", "mean", "std", "scene σ", "trf mean", "trf std", "trf at bound", "all scenes",
              "post. σ", "truth", "observable"]
    rows = []
    for r in res.rows:
        def f(v: float | None, signed: bool = True, axis: str = r.axis) -> str:
            text = _fmt_axis(axis, v)
            return text if signed else text.lstrip("+")

        obs = (f"NO ({r.component:.2f})" if r.unobservable else "weak" if r.weak else "yes")
        rows.append([r.axis, f(r.mean), f(r.std, False), f(r.scene_sigma, False), f(r.thesis_mean),
                     f(r.thesis_std, False), f"{r.thesis_at_bound}/{len(r.per_scene_thesis)}", f(r.all_scenes),
                     f(r.posterior_sigma, False), f(r.truth), obs])
    return header, rows


def write_spread(res: SpreadResult, out: Path) -> None:
    export.write_yaml(out / "experiment.yaml", {
        "experiment": "spread across scenes (THESIS.md Exp. 2)", "config": res.config, "scenes": list(res.scenes),
        "unobservable": list(res.unobservable), "notes": list(res.notes), "units": "m, rad",
        "rows": [asdict(r) for r in res.rows]})
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 0.32 * len(res.rows) + 1.5), squeeze=False)
    for ax, rot in zip(axes[0], (False, True)):
        mine = [r for r in res.rows if is_rotation(r.axis) == rot]
        k = 1.0 if rot else 1000.0
        for i, r in enumerate(mine):
            ax.scatter(np.array(r.per_scene) * k, np.full(len(r.per_scene), i + 0.12), s=10, c="tab:blue")
            ax.scatter(np.array(r.per_scene_thesis) * k, np.full(len(r.per_scene_thesis), i - 0.12), s=10,
                       c="tab:green", marker="x")
            ax.errorbar([r.all_scenes * k], [i], xerr=[2 * r.posterior_sigma * k], fmt="o", c="k", capsize=3)
            if r.truth is not None:
                ax.scatter([r.truth * k], [i], marker="*", s=60, c="tab:red", zorder=5)
        ax.set_yticks(range(len(mine)), [r.axis for r in mine], fontsize=7)
        for tick, r in zip(ax.get_yticklabels(), mine):
            if r.unobservable:
                tick.set_color("tab:red")
        ax.set_xlabel("rad" if rot else "mm")
    fig.suptitle("per scene: ours (blue •), thesis trf (green ×); all scenes ±2σ (black); truth (red ★); "
                 "red labels: unobservable", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "spread.png", dpi=90)
    plt.close(fig)
    header, rows = _spread_table(res)
    (out / "README.md").write_text(
        "# Exp. 2: spread of per-scene calibrations\n\n"
        f"Config: `{res.config}`; {len(res.scenes)} scenes, each calibrated alone from zero, by us (mean, std, "
        "scene σ) and by the thesis's trf; 'all scenes' and 'post. σ': our solve on every scene at once; "
        "'observable: NO (w)': in an unobservable direction with weight w. Translations in mm, angles in rad. "
        "`spread.png` shows every scene's estimate.\n\n" + _md_table(header, rows)
        + "\nUnobservable directions of the all-scenes data:\n"
        + ("".join(f"* {d}\n" for d in res.unobservable) or "* none\n") + "\n"
        + "".join(f"* {n}\n" for n in res.notes), encoding="utf-8")


# -- Exp. 3: pose groups -------------------------------------------------------------------------

@dataclass(frozen=True)
class GroupRow:
    group: str
    scenes: int
    landmarks: int
    median_before: float
    iqr_before: tuple[float, float]  # 25th, 75th percentile
    median_after: float
    iqr_after: tuple[float, float]
    grasp_before: float | None
    grasp_after: float | None
    before: tuple[float, ...] = field(default=(), repr=False)
    after: tuple[float, ...] = field(default=(), repr=False)

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        del d["before"], d["after"]
        return d


@dataclass(frozen=True)
class GroupsResult:
    config: str
    rows: tuple[GroupRow, ...]
    median_before: float
    median_after: float
    truth: str | None
    notes: tuple[str, ...]


def groups(base: Loaded) -> GroupsResult:
    prep = prepared(base, base.cfg)
    run = pipeline.calibrate(prep)
    scene_group = [prep.data.scenes[lm.scene].group or "(none)" for lm in prep.assoc.landmarks]
    rows = []
    for g in sorted(set(scene_group)):
        m = np.array([x == g for x in scene_group])
        b, a = run.cross_before[m], run.cross_after[m]
        rows.append(GroupRow(
            g, len({lm.scene for lm, x in zip(prep.assoc.landmarks, m) if x}), int(m.sum()), float(np.median(b)),
            (float(np.percentile(b, 25)), float(np.percentile(b, 75))), float(np.median(a)),
            (float(np.percentile(a, 25)), float(np.percentile(a, 75))),
            grasp_success(prep, base.truth, NO_OFFSETS, pipeline.radii_from(run.problem, run.problem.initial), m),
            grasp_success(prep, base.truth, run.offsets, run.radii, m), tuple(map(float, b)), tuple(map(float, a))))
    notes = ["one calibration on all scenes (the config as it is); groups are the bags' 'group' tags"]
    if base.truth is None:
        notes.append("grasp success skipped: no truth.yaml beside the config or its URDF (simulated data only)")
    else:
        notes.append(f"grasp: the mean of the cameras' centres within {GRASP_TOLERANCE * 100:g} cm of the true "
                     "centre (before: nominal model; after: calibrated model and radii)")
    return GroupsResult(str(base.cfg.source), tuple(rows), float(np.median(run.cross_before)),
                        float(np.median(run.cross_after)), str(base.truth.path) if base.truth else None, tuple(notes))


def _groups_table(res: GroupsResult) -> tuple[list[str], list[list[str]]]:
    header = ["group", "scenes", "landmarks", "median before", "IQR before", "median after", "IQR after"]
    if res.truth:
        header += ["grasp before", "grasp after"]
    rows = []
    for r in res.rows:
        row = [r.group, str(r.scenes), str(r.landmarks), _mm(r.median_before),
               f"{_mm(r.iqr_before[0])}–{_mm(r.iqr_before[1])}", _mm(r.median_after),
               f"{_mm(r.iqr_after[0])}–{_mm(r.iqr_after[1])}"]
        if res.truth:
            row += [_pct(r.grasp_before), _pct(r.grasp_after)]
        rows.append(row)
    return header, rows


def write_groups(res: GroupsResult, out: Path) -> None:
    export.write_yaml(out / "experiment.yaml", {
        "experiment": "pose groups (THESIS.md Exp. 3)", "config": res.config, "truth": res.truth,
        "median_before": res.median_before, "median_after": res.median_after, "units": "m",
        "notes": list(res.notes), "rows": [r.as_dict() for r in res.rows]})
    plt = _plt()
    fig, ax = plt.subplots(figsize=(max(4.0, 1.2 * len(res.rows) + 2), 3.6))
    pos = np.arange(len(res.rows))
    ax.boxplot([np.array(r.before) * 1000 for r in res.rows], positions=pos - 0.18, widths=0.3, patch_artist=True,
               boxprops={"facecolor": "#f4a582"})
    ax.boxplot([np.array(r.after) * 1000 for r in res.rows], positions=pos + 0.18, widths=0.3, patch_artist=True,
               boxprops={"facecolor": "#92c5de"})
    ax.set_xticks(pos, [r.group for r in res.rows])
    ax.set_ylabel("cross-camera distance (mm)")
    ax.set_title("per pose group: before (orange) / after (blue)", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "groups.png", dpi=90)
    plt.close(fig)
    header, rows = _groups_table(res)
    (out / "README.md").write_text(
        "# Exp. 3: cross-camera distance per pose group\n\n"
        f"Config: `{res.config}`. Distances in mm; all scenes: median {_mm(res.median_before)} → "
        f"{_mm(res.median_after)}. `groups.png` has the boxplots.\n\n" + _md_table(header, rows) + "\n"
        + "".join(f"* {n}\n" for n in res.notes), encoding="utf-8")


# -- Exp. 4: perturbation -------------------------------------------------------------------------

@dataclass(frozen=True)
class Case:
    case: str  # a | b | c
    description: str
    solver: str
    estimated: tuple[str, ...]  # axes estimated in this case
    change: float  # of the perturbed axis (new estimate − earlier estimate)
    error: float  # change − shift
    other_changes: dict[str, float]  # every other estimated axis
    largest_other_translation: float  # m
    largest_other_rotation: float  # rad
    median_after: float  # m, cross-camera distance on the new data after this recalibration


@dataclass(frozen=True)
class PerturbationResult:
    scenario: str
    link: str
    axis: str
    shift: float
    seeds: tuple[int, int]
    truth_change: dict[str, float]  # truth.yaml after − before (should be the shift alone)
    cases: tuple[Case, ...]
    recalibration: str
    notes: tuple[str, ...]


def _absolute_scenario(raw: dict[str, Any], source: Path) -> dict[str, Any]:
    """The scenario with its URDF path absolute, so the copy can live in another folder."""
    out = dict(raw)
    robot = dict(out.get("robot") or {})
    if "urdf" in robot:
        robot["urdf"] = str((source.parent / str(robot["urdf"])).resolve())
    out["robot"] = robot
    return out


def shifted_truth(raw: dict[str, Any], link: str, axis: str, shift: float) -> list[dict[str, Any]]:
    """The scenario's truth list with ``shift`` added to ``link``'s origin ``axis`` (every other true offset
    unchanged)."""
    truth = [dict(t) for t in (raw.get("truth") or [])]
    for i, t in enumerate(truth):
        names = [t["joint"]] if "joint" in t else list(t.get("joints") or [])
        if t.get("offset") != "origin" or link not in names:
            continue
        if "value" not in t:
            raise ExperimentError(f"truth[{i}] of {link} is random: the perturbation simulates again with a new "
                                  "seed, which would redraw it; give it a fixed 'value'")
        value = dict(t["value"] or {})
        if len(names) > 1:  # split the link out of a shared entry
            t.pop("joint", None)
            t["joints"] = [n for n in names if n != link]
            truth.append({"joint": link, "offset": "origin", "value": value})
            t = truth[-1]
        value[axis] = float(value.get(axis, 0.0)) + shift
        t["value"] = value
        return truth
    truth.append({"joint": link, "offset": "origin", "value": {axis: shift}})
    return truth


def _simulate(raw: dict[str, Any], path: Path, out: Path) -> Path:
    from fg_calib import sim

    path.write_text(yaml.safe_dump(raw, sort_keys=False), encoding="utf-8")
    sim.simulate(path, out)
    return out / "config.yaml"


def _case(name: str, description: str, solver: str, before: Mapping[str, float], after: Mapping[str, float],
          target: str, shift: float, median_after: float) -> Case:
    change = {n: after[n] - before[n] for n in after}
    others = {n: v for n, v in change.items() if n != target}
    lt, lr = _largest(others)
    return Case(name, description, solver, tuple(after), change[target], change[target] - shift, others, lt, lr,
                median_after)


def perturbation(scenario: Path, opts: Options, work: Path) -> PerturbationResult:
    """Simulate before/after into ``work`` (kept: data/), calibrate and recalibrate (see module doc)."""
    from fg_calib import recalibrate, sim

    sc = sim.load_scenario(scenario)
    raw = yaml.safe_load(scenario.read_text(encoding="utf-8"))
    if opts.axis not in AXES:
        raise ExperimentError(f"--axis {opts.axis!r}: expected one of {', '.join(AXES)}")
    if not math.isfinite(opts.shift):
        raise ExperimentError(f"--shift {opts.shift}: expected a finite number (m, or rad for a rotation axis)")
    tree = KinematicTree.load(sc.robot.urdf, sc.robot.base_frame)
    tree.joint(opts.link, "--link")
    if not any(p.offset == "origin" and opts.link in p.joints and opts.axis in p.free for p in sc.calibrate):
        raise ExperimentError(f"--link {opts.link} --axis {opts.axis}: the scenario's 'calibrate:' has no origin "
                              f"offset of {opts.link} with {opts.axis} free, so no case could recover the shift; "
                              "add it there or choose another --link/--axis")
    target = f"{opts.link}.{opts.axis}"
    data = work / "data"
    data.mkdir(parents=True, exist_ok=True)
    raw_before = _absolute_scenario(raw, scenario)
    raw_after = dict(raw_before, truth=shifted_truth(raw_before, opts.link, opts.axis, opts.shift),
                     seed=int(sc.seed) + 1)
    # `all` on a scenario has already simulated data/before (same scenario and seed) for the other experiments
    cfg_before = data / "before" / "config.yaml"
    if not cfg_before.is_file():
        cfg_before = _simulate(raw_before, data / "scenario_before.yaml", data / "before")
    cfg_after = _simulate(raw_after, data / "scenario_after.yaml", data / "after")
    old, new = load(cfg_before), load(cfg_after)
    t_old = old.truth.axis_values(old.specs) if old.truth else {}
    t_new = new.truth.axis_values(new.specs) if new.truth else {}
    truth_change = {n: t_new[n] - t_old[n] for n in t_new if abs(t_new[n] - t_old[n]) > 1e-12}

    cases: list[Case] = []
    # (a) every configured parameter, from zero on each dataset (the thesis's procedure)
    run_old = pipeline.calibrate(prepared(old, old.cfg))
    run_new = pipeline.calibrate(prepared(new, new.cfg))
    cases.append(_case("a", "all parameters, from zero", "ours LM",
                       axis_estimates(old.specs, run_old.offsets), axis_estimates(new.specs, run_new.offsets),
                       target, opts.shift, float(np.median(run_new.cross_after))))
    cases.append(_thesis_case("a", "all parameters, from zero", old, new, old.cfg, new.cfg, target,
                              opts.shift))
    # (b) only the camera mounts (origin offsets), joint offsets at nominal, from zero on each dataset
    only = lambda cfg: replace(cfg, parameters=tuple(p for p in cfg.parameters if p.offset == "origin"))  # noqa: E731
    pb_old, pb_new = prepared(old, only(old.cfg)), prepared(new, only(new.cfg))
    rb_old, rb_new = pipeline.calibrate(pb_old), pipeline.calibrate(pb_new)
    cases.append(_case("b", "camera mounts only, from zero", "ours LM",
                       axis_estimates(pb_old.specs, rb_old.offsets), axis_estimates(pb_new.specs, rb_new.offsets),
                       target, opts.shift, float(np.median(rb_new.cross_after))))
    cases.append(_thesis_case("b", "camera mounts only, from zero", old, new, only(old.cfg),
                              only(new.cfg), target, opts.shift))
    # (c) only the perturbed link, from the earlier result (a): fgcalib recalibrate --free LINK
    parent = data / "calibration_before"
    pipeline.write_result(run_old, parent, report=False)
    session, freed = recalibrate.open_session(new.cfg, parent, [opts.link])
    run_c = recalibrate.recalibrate_held(session, freed)
    before_c = axis_estimates(old.specs, run_old.offsets)
    after_c = axis_estimates(new.specs, run_c.offsets)
    freed_axes = [n for s in new.specs if s.joint == opts.link for n in s.axis_names]
    cases.append(_case("c", f"{opts.link} only, from the earlier result", "ours recalibrate",
                       {n: before_c[n] for n in freed_axes}, {n: after_c[n] for n in freed_axes}, target,
                       opts.shift, float(np.median(run_c.cross_after))))
    notes = (f"before: seed {sc.seed}; after: seed {sc.seed + 1} (new scenes) with the true {target} shifted by "
             f"{opts.shift:+g}; every other true offset unchanged (truth_change lists what changed)",
             "change = new estimate − the same procedure's estimate on the earlier data; (c) = total after "
             "recalibration − the earlier result (a)",
             "data/ holds both simulations, their scenarios and the earlier result (c) started from")
    return PerturbationResult(str(scenario), opts.link, opts.axis, opts.shift, (int(sc.seed), int(sc.seed) + 1),
                              truth_change, tuple(cases),
                              "fg_calib.recalibrate.open_session + recalibrate_held (hold mode: every other "
                              "parameter held at the earlier estimate, the link's correction estimated)", notes)


def _thesis_case(name: str, description: str, old: Loaded, new: Loaded, cfg_old: Config, cfg_new: Config,
                 target: str, shift: float) -> Case:
    p_old, p_new = prepared(old, cfg_old), prepared(new, cfg_new)
    b_old = baseline.calibrate(cfg_old, p_old.tree, p_old.data, p_old.assoc, "trf")
    b_new = baseline.calibrate(cfg_new, p_new.tree, p_new.data, p_new.assoc, "trf")
    radius = {lm.label: class_radius(lm.label, cfg_new.objects.surface_offset, cfg_new.objects.classes)
              for lm in p_new.assoc.landmarks}
    after = cross_camera_distances(p_new.data, p_new.assoc, p_new.tree, b_new.offsets, radius)
    return _case(name, description, "thesis trf", b_old.axis_values(), b_new.axis_values(), target, shift,
                 float(np.median(after)))


def _perturbation_table(res: PerturbationResult, full: bool = False) -> tuple[list[str], list[list[str]]]:
    header = ["case", "solver", f"Δ {res.axis}", "error", "other Δt mm", "other Δrot", "moved most elsewhere",
              "after mm"]
    rows = []
    for c in res.cases:
        # rank translations (m) against angles (rad) as 1 cm ~ 0.1 rad
        top = sorted(c.other_changes.items(),
                     key=lambda kv: -abs(kv[1]) * (1.0 if is_rotation(kv[0]) else 10.0))[:3 if full else 1]
        rows.append([f"({c.case}) {c.description}", c.solver, _fmt_axis(f"x.{res.axis}", c.change),
                     _fmt_axis(f"x.{res.axis}", c.error), f"{c.largest_other_translation * 1000:.2f}",
                     f"{c.largest_other_rotation:.4f}",
                     ", ".join(f"{n} {_fmt_axis(n, v)}" for n, v in top) or "—", _mm(c.median_after)])
    return header, rows


def write_perturbation(res: PerturbationResult, out: Path) -> None:
    export.write_yaml(out / "experiment.yaml", {
        "experiment": "perturbation and recalibration (THESIS.md Exp. 4)", "scenario": res.scenario,
        "link": res.link, "axis": res.axis, "shift": res.shift, "seeds": list(res.seeds),
        "truth_change": res.truth_change, "recalibration": res.recalibration, "notes": list(res.notes),
        "units": "m, rad", "cases": [asdict(c) for c in res.cases]})
    plt = _plt()
    names = list(dict.fromkeys(n for c in res.cases for n in [f"{res.link}.{res.axis}", *c.other_changes]))
    fig, ax = plt.subplots(figsize=(max(7.0, 0.45 * len(names) + 2), 4))
    width = 0.8 / len(res.cases)
    target = f"{res.link}.{res.axis}"
    for k, c in enumerate(res.cases):
        vals = [(c.change if n == target else c.other_changes.get(n, np.nan)) * 1000.0 for n in names]
        ax.bar(np.arange(len(names)) + (k - (len(res.cases) - 1) / 2) * width, vals, width,
               label=f"({c.case}) {c.solver}")
    ax.axhline(res.shift * 1000.0, color="k", lw=0.6, ls="--")
    ax.set_xticks(range(len(names)), names, rotation=70, fontsize=7)
    ax.set_ylabel("change (mm | mrad)")
    ax.set_title(f"recovering {res.shift:+g} on {target} (dashed)", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "perturbation.png", dpi=90)
    plt.close(fig)
    header, rows = _perturbation_table(res, full=True)
    (out / "README.md").write_text(
        "# Exp. 4: perturbation and recalibration\n\n"
        f"Scenario `{res.scenario}`: true {res.link}.{res.axis} shifted by {res.shift:+g} (m or rad), new scenes. "
        "Δ: change of the perturbed axis (expected the shift); translations in mm, angles in rad; after: median "
        "cross-camera distance on the new data. `perturbation.png` shows every axis's change.\n\n"
        + _md_table(header, rows) + "\n" + f"* (c) used {res.recalibration}\n"
        + "".join(f"* {n}\n" for n in res.notes), encoding="utf-8")


# -- driver -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Outcome:
    out: Path
    ran: tuple[str, ...]
    skipped: dict[str, str]


def _config_of(path: Path, kind: str, work: Path) -> Path:
    """The config to run solvers/spread/groups on: the input, or the simulation of a scenario."""
    if kind == "config":
        return path
    raw = _absolute_scenario(yaml.safe_load(path.read_text(encoding="utf-8")), path)
    (work / "data").mkdir(parents=True, exist_ok=True)
    return _simulate(raw, work / "data" / "scenario_before.yaml", work / "data" / "before")


def run(name: str, path: Path, out: Path, opts: Options = Options(), console: Any = None) -> Outcome:
    """Run experiment ``name`` (or all) on a config or scenario; write into ``out`` atomically."""
    if name not in NAMES:
        raise ExperimentError(f"unknown experiment {name!r}: expected one of {', '.join(NAMES)}")
    kind = input_kind(path)
    if name == "perturbation" and kind != "scenario":
        raise ExperimentError(
            f"perturbation simulates the robot before and after a change, so it needs a simulation scenario "
            f"(e.g. data/demo/scenario.yaml), but {path} is a calibration config (it has 'bags:')")
    inputs = [path]
    if kind == "config":
        cfg = config.load(path)
        inputs += [cfg.robot.urdf] + [p for p, _ in cfg.bag_paths()]
    else:
        from fg_calib import sim

        inputs.append(sim.load_scenario(path).robot.urdf)  # a bad scenario fails here with its own message
    export.check_not_input(out, inputs)
    names = EXPERIMENTS if name == "all" else (name,)
    skipped: dict[str, str] = {}
    ran: list[str] = []
    with export.atomic_dir(out) as tmp:
        base: Loaded | None = None
        for exp in names:
            folder = tmp / exp if name == "all" else tmp
            folder.mkdir(parents=True, exist_ok=True)
            if exp == "perturbation":
                if kind != "scenario":
                    skipped[exp] = "needs a simulation scenario (give one instead of a config to run it)"
                    continue
                res_p = perturbation(path, opts, tmp)
                write_perturbation(res_p, folder)
                _print_table(console, f"Exp. 4: {res_p.link}.{res_p.axis} shifted by {res_p.shift:+g}",
                             *_perturbation_table(res_p))
                ran.append(exp)
                continue
            if base is None:
                base = load(_config_of(path, kind, tmp))
            if exp == "solvers":
                res_s = _moved(solvers(base, opts.offsets), tmp, out)
                write_solvers(res_s, folder)
                _print_table(console, "Exp. 1: solvers × surface offsets (distances mm)", *_solver_table(res_s))
            elif exp == "spread":
                res_r = _moved(spread(base), tmp, out)
                write_spread(res_r, folder)
                _print_table(console, f"Exp. 2: spread over {len(res_r.scenes)} scenes (mm | rad)",
                             *_spread_table(res_r))
            else:
                res_g = _moved(groups(base), tmp, out)
                write_groups(res_g, folder)
                _print_table(console, "Exp. 3: cross-camera distance per pose group (mm)", *_groups_table(res_g))
            ran.append(exp)
        if name == "all":
            export.write_yaml(tmp / "experiment.yaml", {"experiment": "all", "input": str(path), "ran": ran,
                                                        "skipped": skipped})
            (tmp / "README.md").write_text(
                "# The thesis's experiments\n\n" + "".join(f"* [{e}]({e}/README.md)\n" for e in ran)
                + "".join(f"* {e}: skipped ({why})\n" for e, why in skipped.items()), encoding="utf-8")
    if console is not None:
        for e, why in skipped.items():
            console.print(f"note: {e} skipped: {why}")
        console.print(f"wrote {out}")
    return Outcome(out, tuple(ran), skipped)



def _moved(res: Any, tmp: Path, out: Path) -> Any:
    """Paths recorded while writing into the temporary folder, as they will be after the rename."""
    fix = {f: getattr(res, f).replace(str(tmp), str(out)) for f in ("config", "truth")
           if isinstance(getattr(res, f, None), str)}
    return replace(res, **fix)
