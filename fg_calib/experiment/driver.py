"""``run``: one experiment (or all) on a config or scenario, written into ``out`` atomically
(export.atomic_dir), with each experiment's table printed to the console."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from fg_calib import config, export, sweep
from fg_calib.experiment.common import ExperimentError, Loaded, Options, absolute_scenario, input_kind, load, simulate
from fg_calib.experiment.groups import groups, groups_table, write_groups
from fg_calib.experiment.output import Table, bullets, print_table
from fg_calib.experiment.perturbation import perturbation, perturbation_table, write_perturbation
from fg_calib.experiment.solvers import solver_table, solvers, write_solvers
from fg_calib.experiment.spread import spread, spread_table, write_spread
from fg_calib.schema import load_yaml

EXPERIMENTS = ("solvers", "spread", "groups", "perturbation")
NAMES = EXPERIMENTS + ("all",)


@dataclass(frozen=True)
class _OnConfig:
    """An experiment on a config's data: compute, write into a folder, console title and table."""

    compute: Callable[[Loaded, Options, sweep.Pool, sweep.Progress | None], Any]
    write: Callable[[Any, Path], None]
    title: Callable[[Any], str]
    table: Callable[[Any], Table]


ON_CONFIG = {
    "solvers": _OnConfig(lambda base, opts, pool, progress: solvers(base, opts.offsets, pool, progress),
                         write_solvers,
                         lambda res: "Exp. 1: solvers × surface offsets (distances mm)", solver_table),
    "spread": _OnConfig(lambda base, opts, pool, progress: spread(base, pool, progress), write_spread,
                        lambda res: f"Exp. 2: spread over {len(res.scenes)} scenes (mm | rad)", spread_table),
    "groups": _OnConfig(lambda base, opts, pool, progress: groups(base), write_groups,
                        lambda res: "Exp. 3: cross-camera distance per pose group (mm)", groups_table),
}


@dataclass(frozen=True)
class Outcome:
    out: Path
    ran: tuple[str, ...]
    skipped: dict[str, str]


def _config_of(path: Path, kind: str, work: Path) -> Path:
    """The config to run solvers/spread/groups on: the input, or the simulation of a scenario."""
    if kind == "config":
        return path
    raw = absolute_scenario(load_yaml(path), path)
    (work / "data").mkdir(parents=True, exist_ok=True)
    return simulate(raw, work / "data" / "scenario_before.yaml", work / "data" / "before")


def _moved(res: Any, tmp: Path, out: Path) -> Any:
    """Paths recorded while writing into the temporary folder, as they will be after the rename."""
    fix = {f: getattr(res, f).replace(str(tmp), str(out)) for f in ("config", "truth")
           if isinstance(getattr(res, f, None), str)}
    return replace(res, **fix)


def run(name: str, path: Path, out: Path, opts: Options = Options(), console: Any = None,
        progress: sweep.Progress | None = None) -> Outcome:
    """Run experiment ``name`` (or all) on a config or scenario; write into ``out`` atomically. The
    independent solves run on ``opts.engine`` (``progress(done, total)`` counts them); its cluster, if any,
    is shut down before the staging folder is removed or committed."""
    if name not in NAMES:
        raise ExperimentError(f"unknown experiment {name!r}: expected one of {', '.join(NAMES)}")
    kind = input_kind(path)
    if name == "perturbation" and kind != "scenario":
        raise ExperimentError(
            f"perturbation simulates the robot before and after a change, so it needs a simulation scenario "
            f"(e.g. data/demo/scenario.yaml), but {path} is a calibration config (it has 'bags:')")
    export.check_not_input(out, *_inputs(path, kind))
    names = EXPERIMENTS if name == "all" else (name,)
    skipped: dict[str, str] = {}
    ran: list[str] = []
    # spread and solvers map their solves on the engine: a cluster starts at once and warms up while the
    # data is read
    warm = tuple(f"fg_calib.experiment.{e}" for e in names if e in ("spread", "solvers"))
    warm += ("fg_calib.robot",) if warm else ()
    with export.atomic_dir(out, "experiment") as tmp, sweep.session(opts.engine, warm) as pool:
        base: Loaded | None = None
        for exp in names:
            folder = tmp / exp if name == "all" else tmp
            folder.mkdir(parents=True, exist_ok=True)
            if exp == "perturbation":
                if kind != "scenario":
                    skipped[exp] = "needs a simulation scenario (give one instead of a config to run it)"
                    continue
                _run_perturbation(path, opts, tmp, folder, console)
            else:
                if base is None:
                    base = load(_config_of(path, kind, tmp))
                how = ON_CONFIG[exp]
                res = _moved(how.compute(base, opts, pool, progress), tmp, out)
                how.write(res, folder)
                print_table(console, how.title(res), *how.table(res))
            ran.append(exp)
        if name == "all":
            export.write_yaml(tmp / "experiment.yaml", {"experiment": "all", "input": str(path), "ran": ran,
                                                        "skipped": skipped})
            (tmp / "README.md").write_text(
                "# The thesis's experiments\n\n" + "".join(f"* [{e}]({e}/README.md)\n" for e in ran)
                + bullets([f"{e}: skipped ({why})" for e, why in skipped.items()]), encoding="utf-8")
    if console is not None:
        for e, why in skipped.items():
            console.print(f"note: {e} skipped: {why}")
        console.print(f"wrote {out}")
    return Outcome(out, tuple(ran), skipped)


def _inputs(path: Path, kind: str) -> tuple[list[Path], list[Path]]:
    """The files the experiment reads (the output folder must not replace them), and the bags among them
    (nor lie inside one)."""
    inputs = [path]
    bags: list[Path] = []
    if kind == "config":
        cfg = config.load(path)
        bags = [p for p, _ in cfg.bag_paths()]
        inputs += [cfg.robot.urdf, *bags]
    else:
        from fg_calib import sim

        inputs.append(sim.load_scenario(path).robot.urdf)  # a bad scenario fails here with its own message
    return inputs, bags


def _run_perturbation(path: Path, opts: Options, tmp: Path, folder: Path, console: Any) -> None:
    """Exp. 4 into ``folder``: its table, and its warnings on the console."""
    res_p = perturbation(path, opts, tmp)
    write_perturbation(res_p, folder)
    print_table(console, f"Exp. 4: {res_p.link}.{res_p.axis} shifted by {res_p.shift:+g}",
                *perturbation_table(res_p))
    if console is not None:
        for note in res_p.notes:
            if note.startswith("warning:"):
                console.print(note)
