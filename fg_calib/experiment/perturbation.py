"""Exp. 4 (perturbation): simulate a scenario, calibrate; simulate it again with one link's truth shifted
(new seed), then recalibrate (a) everything from zero, (b) only the camera mounts from zero, (c) only the
shifted link from the earlier result (fg_calib.recalibrate, hold mode). Each case reports how far the
shifted axis moved and what else moved with it."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from fg_calib import baseline, export, pipeline, result_folder
from fg_calib.association import class_radius, cross_camera_distances
from fg_calib.config import AXES, Config
from fg_calib.experiment.common import (
    ExperimentError,
    Loaded,
    Options,
    absolute_scenario,
    axis_estimates,
    is_rotation,
    largest,
    load,
    prepared,
    simulate,
)
from fg_calib.experiment.output import Table, fmt_axis, mm, pyplot, save_figure, write_readme
from fg_calib.schema import load_yaml
from fg_calib.sim.scenario import Scenario, SimError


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


def _case(name: str, description: str, solver: str, before: Mapping[str, float], after: Mapping[str, float],
          target: str, shift: float, median_after: float) -> Case:
    change = {n: after[n] - before[n] for n in after}
    others = {n: v for n, v in change.items() if n != target}
    lt, lr = largest(others)
    return Case(name, description, solver, tuple(after), change[target], change[target] - shift, others, lt, lr,
                median_after)


def _from_zero(name: str, description: str, old: Loaded, new: Loaded, cfg_old: Config, cfg_new: Config,
               target: str, shift: float) -> tuple[list[Case], pipeline.RunResult]:
    """Cases (a)/(b): the same parameters calibrated from zero on each dataset, by us (LM) and by the thesis's
    trf; also our run on the earlier data (where (c) starts)."""
    p_old, p_new = prepared(old, cfg_old), prepared(new, cfg_new)
    r_old, r_new = pipeline.calibrate(p_old), pipeline.calibrate(p_new)
    ours = _case(name, description, "ours LM", axis_estimates(p_old.specs, r_old.offsets),
                 axis_estimates(p_new.specs, r_new.offsets), target, shift, float(np.median(r_new.cross_after)))
    b_old = baseline.calibrate(cfg_old, p_old.tree, p_old.data, p_old.assoc, "trf")
    b_new = baseline.calibrate(cfg_new, p_new.tree, p_new.data, p_new.assoc, "trf")
    radius = {lm.label: class_radius(lm.label, cfg_new.objects.surface_offset, cfg_new.objects.classes)
              for lm in p_new.assoc.landmarks}
    after = cross_camera_distances(p_new.data, p_new.assoc, p_new.tree, b_new.offsets, radius)
    thesis = _case(name, description, "thesis trf", b_old.axis_values(), b_new.axis_values(), target, shift,
                   float(np.median(after)))
    return [ours, thesis], r_old


def _mounts_only(cfg: Config) -> Config:
    """Only the camera mounts (origin offsets); the joint offsets stay at nominal."""
    return replace(cfg, parameters=tuple(p for p in cfg.parameters if p.offset == "origin"))


def perturbation(scenario: Path, opts: Options, work: Path) -> PerturbationResult:
    """Simulate before/after into ``work`` (kept: data/), calibrate and recalibrate (see module doc)."""
    from fg_calib import sim

    sc = sim.load_scenario(scenario)
    raw = load_yaml(scenario)
    _check_options(sc, opts)
    target = f"{opts.link}.{opts.axis}"
    data = work / "data"
    cfg_before, cfg_after = _simulate_before_after(raw, scenario, sc, opts, data)
    old, new = load(cfg_before), load(cfg_after)
    t_old = old.truth.axis_values(old.specs) if old.truth else {}
    t_new = new.truth.axis_values(new.specs) if new.truth else {}
    truth_change = {n: t_new[n] - t_old[n] for n in t_new if abs(t_new[n] - t_old[n]) > 1e-12}

    # (a) every configured parameter, from zero on each dataset (the thesis's procedure)
    cases, run_old = _from_zero("a", "all parameters, from zero", old, new, old.cfg, new.cfg, target, opts.shift)
    # (b) only the camera mounts, from zero on each dataset
    cases += _from_zero("b", "camera mounts only, from zero", old, new, _mounts_only(old.cfg),
                        _mounts_only(new.cfg), target, opts.shift)[0]
    # (c) only the perturbed link, from the earlier result (a): fgcalib recalibrate --free LINK
    cases.append(_recalibrated(old, new, run_old, opts, target, data / "calibration_before"))
    return PerturbationResult(str(scenario), opts.link, opts.axis, opts.shift, (int(sc.seed), int(sc.seed) + 1),
                              truth_change, tuple(cases),
                              "fg_calib.recalibrate.open_session + recalibrate_held (hold mode: every other "
                              "parameter held at the earlier estimate, the link's correction estimated)",
                              _notes(sc, opts, target, t_new, new))


def _check_options(sc: Scenario, opts: Options) -> None:
    """--axis, --shift and --link name an origin axis the scenario calibrates."""
    from fg_calib import sim

    if opts.axis not in AXES:
        raise ExperimentError(f"--axis {opts.axis!r}: expected one of {', '.join(AXES)}")
    if not math.isfinite(opts.shift):
        raise ExperimentError(f"--shift {opts.shift}: expected a finite number (m, or rad for a rotation axis)")
    sim.scenario_tree(sc).joint(opts.link, "--link")
    if not any(p.offset == "origin" and opts.link in p.joints and opts.axis in p.free for p in sc.calibrate):
        raise ExperimentError(f"--link {opts.link} --axis {opts.axis}: the scenario's 'calibrate:' has no origin "
                              f"offset of {opts.link} with {opts.axis} free, so no case could recover the shift; "
                              "add it there or choose another --link/--axis")


def _simulate_before_after(raw: dict[str, Any], scenario: Path, sc: Scenario, opts: Options,
                           data: Path) -> tuple[Path, Path]:
    """The configs of the scenario simulated as it is and with the link's truth shifted (next seed)."""
    target = f"{opts.link}.{opts.axis}"
    data.mkdir(parents=True, exist_ok=True)
    raw_before = absolute_scenario(raw, scenario)
    raw_after = dict(raw_before, truth=shifted_truth(raw_before, opts.link, opts.axis, opts.shift),
                     seed=int(sc.seed) + 1)
    # `all` on a scenario has already simulated data/before (same scenario and seed) for the other experiments
    cfg_before = data / "before" / "config.yaml"
    if not cfg_before.is_file():
        cfg_before = simulate(raw_before, data / "scenario_before.yaml", data / "before")
    try:
        cfg_after = simulate(raw_after, data / "scenario_after.yaml", data / "after")
    except SimError as err:  # it names a file in the temporary work folder: say what the user asked for
        reason = err.detail
        raise ExperimentError(f"--shift {opts.shift:+g} on {target}: the shifted scenario cannot be simulated "
                              f"({reason}); use a smaller --shift") from err
    return cfg_before, cfg_after


def _recalibrated(old: Loaded, new: Loaded, run_old: pipeline.RunResult, opts: Options, target: str,
                  parent: Path) -> Case:
    """Case (c): the earlier result (a) written to ``parent``, then only the link freed on the new data."""
    from fg_calib import recalibrate

    result_folder.write_result(run_old, parent, report=False)
    session, freed = recalibrate.open_session(new.cfg, parent, [opts.link])
    run_c = recalibrate.recalibrate_held(session, freed)
    before_c = axis_estimates(old.specs, run_old.offsets)
    after_c = axis_estimates(new.specs, run_c.offsets)
    freed_axes = [n for s in new.specs if s.joint == opts.link for n in s.axis_names]
    return _case("c", f"{opts.link} only, from the earlier result", "ours recalibrate",
                 {n: before_c[n] for n in freed_axes}, {n: after_c[n] for n in freed_axes}, target,
                 opts.shift, float(np.median(run_c.cross_after)))


def _notes(sc: Scenario, opts: Options, target: str, t_new: Mapping[str, float], new: Loaded) -> tuple[str, ...]:
    """How to read the cases, and a warning when the shifted truth lies outside the prior bound."""
    notes: tuple[str, ...] = (
             f"before: seed {sc.seed}; after: seed {sc.seed + 1} (new scenes) with the true {target} shifted by "
             f"{opts.shift:+g}; every other true offset unchanged (truth_change lists what changed)",
             "change = new estimate − the same procedure's estimate on the earlier data; (c) = total after "
             "recalibration − the earlier result (a)",
             "data/ holds both simulations, their scenarios and the earlier result (c) started from")
    bound = new.cfg.priors.bounds[0 if opts.axis in ("x", "y", "z") else 1]
    if target in t_new and abs(t_new[target]) > bound:
        notes += (f"warning: the true {target} after the shift ({t_new[target]:+g}) lies outside the prior bound "
                  f"±{bound:g}: the barrier keeps every estimate inside it, so no case can recover the shift; "
                  "raise priors.bound_translation/bound_rotation in the scenario's config or use a smaller --shift",)
    return notes


def perturbation_table(res: PerturbationResult, full: bool = False) -> Table:
    """``full``: the three axes that moved most besides the target (README); the console names one."""
    header = ["case", "solver", f"Δ {res.axis}", "error", "other Δt mm", "other Δrot", "moved most elsewhere",
              "after mm"]
    rows = []
    for c in res.cases:
        # rank translations (m) against angles (rad) as 1 cm ~ 0.1 rad
        top = sorted(c.other_changes.items(),
                     key=lambda kv: -abs(kv[1]) * (1.0 if is_rotation(kv[0]) else 10.0))[:3 if full else 1]
        rows.append([f"({c.case}) {c.description}", c.solver, fmt_axis(f"x.{res.axis}", c.change),
                     fmt_axis(f"x.{res.axis}", c.error), f"{c.largest_other_translation * 1000:.2f}",
                     f"{c.largest_other_rotation:.4f}",
                     ", ".join(f"{n} {fmt_axis(n, v)}" for n, v in top) or "—", mm(c.median_after)])
    return header, rows


def write_perturbation(res: PerturbationResult, out: Path) -> None:
    export.write_yaml(out / "experiment.yaml", {
        "experiment": "perturbation and recalibration (thesis Exp. 4)", "scenario": res.scenario,
        "link": res.link, "axis": res.axis, "shift": res.shift, "seeds": list(res.seeds),
        "truth_change": res.truth_change, "recalibration": res.recalibration, "notes": list(res.notes),
        "units": "m, rad", "cases": [asdict(c) for c in res.cases]})
    plt = pyplot()
    target = f"{res.link}.{res.axis}"
    names = list(dict.fromkeys(n for c in res.cases for n in [target, *c.other_changes]))
    fig, ax = plt.subplots(figsize=(max(7.0, 0.45 * len(names) + 2), 4))
    width = 0.8 / len(res.cases)
    for k, c in enumerate(res.cases):
        vals = [(c.change if n == target else c.other_changes.get(n, np.nan)) * 1000.0 for n in names]
        ax.bar(np.arange(len(names)) + (k - (len(res.cases) - 1) / 2) * width, vals, width,
               label=f"({c.case}) {c.solver}")
    ax.axhline(res.shift * 1000.0, color="k", lw=0.6, ls="--")
    ax.set_xticks(range(len(names)), names, rotation=70, fontsize=7)
    ax.set_ylabel("change (mm | mrad)")
    ax.set_title(f"recovering {res.shift:+g} on {target} (dashed)", fontsize=9)
    ax.legend(fontsize=7)
    save_figure(fig, out / "perturbation.png")
    write_readme(out, "Exp. 4: perturbation and recalibration",
                 f"Scenario `{res.scenario}`: true {res.link}.{res.axis} shifted by {res.shift:+g} (m or rad), new "
                 "scenes. Δ: change of the perturbed axis (expected the shift); translations in mm, angles in rad; "
                 "after: median cross-camera distance on the new data. `perturbation.png` shows every axis's "
                 "change.", perturbation_table(res, full=True), res.notes, f"* (c) used {res.recalibration}\n")
