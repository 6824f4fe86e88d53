"""The ``fgcalib`` command: each subcommand returns an exit code (0 ok, 2 bad input, 1 internal error).

Every layer raises its own error class with a built message; they are turned into one ``error:``
line here and nowhere else.
"""

from __future__ import annotations

import argparse
import math
import sys
import traceback
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from fg_calib import __version__

EXIT_OK, EXIT_INTERNAL, EXIT_BAD_INPUT = 0, 1, 2


def _input_errors() -> tuple[type[BaseException], ...]:
    from fg_calib.bags import BagError
    from fg_calib.config import ConfigError
    from fg_calib.diagnose import InspectError
    from fg_calib.experiment import ExperimentError
    from fg_calib.export import OutputError
    from fg_calib.graph.params import ParameterError
    from fg_calib.observations import DataError
    from fg_calib.recalibrate import RecalibrationError
    from fg_calib.robot import RobotError
    from fg_calib.sim import SimError
    from fg_calib.solve import SolveError

    return (ConfigError, RobotError, BagError, DataError, ParameterError, SolveError, OutputError, SimError,
            RecalibrationError, ExperimentError, InspectError)


def _console():
    from rich.console import Console

    # not a terminal (CI logs, pipes): wide enough that tables are not truncated
    # markup off: parameter names, notes and paths may contain [brackets]
    return Console(stderr=True, highlight=False, markup=False, width=None if sys.stderr.isatty() else 160)


@contextmanager
def _progress(enabled: bool) -> Iterator[Callable[[str, int, int], None] | None]:
    """A rich progress bar for bag reading (stderr; silent when not a terminal or --quiet)."""
    if not enabled or not sys.stderr.isatty():
        yield None
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TaskID, TextColumn, TimeElapsedColumn

    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=_console(), transient=True) as bar:
        tasks: dict[str, TaskID] = {}

        def update(name: str, done: int, total: int) -> None:
            if name not in tasks:
                tasks[name] = bar.add_task(f"reading {name}", total=total)
            bar.update(tasks[name], completed=done, total=total)

        yield update


@contextmanager
def _solving(enabled: bool, method: str) -> Iterator[Callable[[int, float], None] | None]:
    """A live status line while the solver iterates (terminal only)."""
    if not enabled or not sys.stderr.isatty():
        yield None
        return
    with _console().status(f"{method}: building the graph") as status:
        yield lambda it, err: status.update(f"{method}: iteration {it}, error {err:.6g}")


def _print_summary(run, doc, out_dir: Path, quiet: bool) -> None:
    if quiet:
        return
    from rich.table import Table

    con = _console()
    d = doc["data"]
    con.print(f"read {d['bags']} bag(s): {d['scenes']} scenes, detections "
              + ", ".join(f"{k} {v}" for k, v in d["detections"].items())
              + f"; {d['views']} views -> {d['landmarks']} landmarks, {d['observations']} observations")
    for reason, n in d["dropped"].items():
        con.print(f"  dropped {n}: {reason}")
    s = doc["solver"]
    con.print(f"{s['method']}: {s['status']} in {s['iterations']} iterations, {s['time_s']:.2f} s "
              f"(error {s['initial_error']:.4g} -> {s['final_error']:.4g})")
    if s["status"] == "max_iterations":
        con.print(f"warning: the solver stopped at solver.max_iterations = {s['iterations']} before converging: "
                  "raise it, or check the data (residuals, dropped views)", style="bold yellow")
    table = Table(title="calibration (estimate ± 1σ; m, rad)", show_lines=False)
    table.add_column("parameter")
    table.add_column("axis")
    table.add_column("estimate", justify="right")
    table.add_column("sigma", justify="right")
    for name, p in doc["parameters"].items():
        if p["kind"] == "origin":
            for a in p["free"]:
                table.add_row(name, a, f"{p['estimate'][a]:+.5f}", f"{p['sigma'][a]:.5f}")
        else:
            table.add_row(name, "angle", f"{p['estimate']:+.5f}", f"{p['sigma']:.5f}")
    con.print(table)
    cc = doc["cross_camera"]
    con.print(f"cross-camera distance median {cc['before']['median'] * 1000:.1f} mm -> "
              f"{cc['after']['median'] * 1000:.1f} mm; variance factor {doc['residuals']['variance_factor']:.2f}")
    _print_residuals(doc, con)
    if doc["unobservable"]:
        con.print("warning: the data cannot determine these directions (the prior decides them):", style="bold yellow")
        for u in doc["unobservable"]:
            con.print(f"  {u['direction']}  ({u['note']})")
            con.print(f"    -> {u['suggestion']}")
    con.print(f"wrote {out_dir}/calibration.yaml, calibrated.urdf, objects.csv, report.html")


def cmd_run(args: argparse.Namespace) -> int:
    from fg_calib import config, export, pipeline

    cfg = config.load(Path(args.config))
    out_dir = Path(args.out) if args.out else cfg.output.dir
    # refuse a bad output folder before the (long) read and solve, not after
    export.check_not_input(out_dir, [cfg.robot.urdf] + [p for p, _ in cfg.bag_paths()]
                           + ([cfg.source] if cfg.source else []))
    export.check_replaceable(out_dir)
    with _progress(not args.quiet) as progress:
        prep = pipeline.prepare(cfg, progress)
    solver = None
    if args.incremental:
        from fg_calib import incremental

        solver = incremental.isam2_solver(prep.data)
    with _solving(not args.quiet, "isam2" if args.incremental else cfg.solver.method) as on_iteration:
        run = pipeline.calibrate(prep, progress=on_iteration, solver=solver)
    pipeline.write_result(run, out_dir, report=not args.no_report)
    _print_summary(run, pipeline.calibration_document(run), out_dir, args.quiet)
    return EXIT_OK


def _print_inspection(ins, con, topics: list[str]) -> None:
    """Bags one row each (the config's ``topics`` as columns), /tf edges one row each over all bags
    (worst first); the per-bag detail is in --json."""
    from rich.table import Table

    if ins.bags:
        t = Table(title=f"{len(ins.bags)} bag(s): messages per topic ('-': absent)")
        for col in ("bag", "storage", "s", *topics, "other topics"):
            t.add_column(col, justify="left" if col in ("bag", "storage") else "right")
        for b in ins.bags:
            t.add_row(Path(b["path"]).name, b["storage"], f"{b['duration_s']:.1f}",
                      *(str(b["topics"][n]["count"]) if n in b["topics"] else "-" for n in topics),
                      str(len(set(b["topics"]) - set(topics))))
        con.print(t)
    if ins.tf:
        edges: dict[tuple[str, str], dict[str, Any]] = {}
        for r in ins.tf:
            e = edges.setdefault((r["parent"], r["child"]), {**r, "bags": 0, "samples": 0, "worst_bag": r["bag"],
                                                              "max_translation": 0.0, "max_rotation": 0.0,
                                                              "consistent": True})
            e["bags"] += 1
            e["samples"] += r["samples"]
            if (r["max_translation"], r["max_rotation"]) > (e["max_translation"], e["max_rotation"]):
                e["worst_bag"] = r["bag"]
            e["max_translation"] = max(e["max_translation"], r["max_translation"])
            e["max_rotation"] = max(e["max_rotation"], r["max_rotation"])
            e["consistent"] = e["consistent"] and r["consistent"]
            e["mode"] = "/".join(sorted(set(e["mode"].split("/")) | {r["mode"]}))
        t = Table(title=f"URDF vs /tf: largest deviation per edge over {len(ins.bags)} bag(s)")
        for col in ("edge", "joint", "bags", "samples", "mode", "max mm", "max deg", "verdict"):
            t.add_column(col)
        for e in sorted(edges.values(), key=lambda e: (e["consistent"], -e["max_translation"] - e["max_rotation"])):
            verdict = ("consistent" if e["consistent"] else
                       "not in URDF" if e["joint"] is None else
                       f"DEVIATES (worst: {e['worst_bag']})" if e["on_camera_chain"] else
                       f"deviates, off camera chains (worst: {e['worst_bag']})")
            t.add_row(f"{e['parent']} -> {e['child']}", str(e["joint"]), str(e["bags"]), str(e["samples"]),
                      e["mode"], f"{e['max_translation'] * 1000:.2e}", f"{math.degrees(e['max_rotation']):.2e}",
                      verdict)
        con.print(t)
    if ins.data:
        d = ins.data
        con.print(f"scenes {d['scenes']}; detections " + ", ".join(f"{k} {v}" for k, v in d["detections"].items())
                  + f"; views {d['views']}; landmarks {d['landmarks']} ({d['observations']} observations)")
        for reason, n in d["dropped"].items():
            con.print(f"  dropped {n}: {reason}")
    if ins.observability:
        _print_observability(ins.observability, con)
    for n in ins.notes:
        con.print(f"note: {n}")
    for p in ins.problems:
        con.print(f"problem: {p}", style="bold red")
    if not ins.problems:
        con.print("no problems found")


def _print_observability(obs, con) -> None:
    unobs = obs.get("unobservable", [])
    if unobs:
        con.print("unobservable directions (the prior alone decides them):", style="bold yellow")
        for u in unobs:
            con.print(f"  {u['direction']}   [{u['note']}]")
            if "suggestion" in u:
                con.print(f"    -> {u['suggestion']}")
    else:
        con.print("every configured parameter axis is observable from this data")
    for u in obs.get("weakly_observable", []):
        con.print(f"  weak: {u['direction']} (eigenvalue {u['eigenvalue']:.3g})")
    idx = obs.get("indices", {})
    if idx:
        con.print("observability indices: " + ", ".join(f"{k} {v:.3g}" for k, v in idx.items()))


def _print_result(doc, con) -> None:
    from rich.table import Table

    t = Table(title=f"calibration of {doc['robot']['name']} (estimate ± 1σ; m, rad)")
    for col in ("parameter", "axis", "estimate", "sigma", "prior sigma"):
        t.add_column(col, justify="right" if col != "parameter" else "left")
    for name, p in doc["parameters"].items():
        if p["kind"] == "origin":
            for a in p["free"]:
                t.add_row(name, a, f"{p['estimate'][a]:+.5f}", f"{p['sigma'][a]:.5f}", f"{p['prior_sigma'][a]:.4g}")
        else:
            t.add_row(name, "angle", f"{p['estimate']:+.5f}", f"{p['sigma']:.5f}", f"{p['prior_sigma']:.4g}")
    con.print(t)
    _print_observability(doc, con)
    corr = doc.get("correlation", {})
    names, m = corr.get("names", []), corr.get("matrix", [])
    pairs = sorted(((abs(m[i][j]), names[i], names[j], m[i][j]) for i in range(len(names))
                    for j in range(i + 1, len(names))), reverse=True)
    strong = [p for p in pairs if p[0] >= 0.5][:10]
    if strong:
        con.print("strongest correlations:")
        for _, a, b, c in strong:
            con.print(f"  {c:+.3f}  {a} ~ {b}")
    cc = doc.get("cross_camera", {})
    if cc:
        con.print(f"cross-camera distance median {cc['before']['median'] * 1000:.1f} mm -> "
                  f"{cc['after']['median'] * 1000:.1f} mm")
    _print_residuals(doc, con)


def _print_residuals(doc, con) -> None:
    """Per-camera residuals and the robust kernel's work (results written before they existed lack them)."""
    res = doc.get("residuals", {})
    if res.get("per_camera"):
        con.print("residual RMS per camera: " + ", ".join(
            f"{name} {c['rms'] * 1000:.1f} mm ({c['whitened_rms']:.2f} σ, {c['observations']} views)"
            for name, c in res["per_camera"].items()))
    if "downweighted" in res and res.get("worst_views"):
        d, w = res["downweighted"], res["worst_views"][0]
        con.print(f"robust kernel down-weighted {d['count']} of {d['of']} views (beyond {d['threshold']:g} σ); "
                  f"worst: {w['camera']} camera, scene {w['scene']}, landmark {w['landmark']} ({w['label']}): "
                  f"{w['whitened_norm']:.1f} σ, {w['residual'] * 1000:.1f} mm")


def cmd_inspect(args: argparse.Namespace) -> int:
    import json

    from fg_calib import config, diagnose, export

    target = Path(args.target)
    con = _console()
    if target.is_dir():
        doc = export.load_calibration(target)
        if args.json:
            print(json.dumps(doc, indent=1, default=str))
        else:
            try:
                _print_result(doc, con)
            except (KeyError, TypeError, ValueError, IndexError, AttributeError) as err:
                raise export.OutputError(f"{target}/calibration.yaml is incomplete or damaged ({type(err).__name__}: "
                                         f"{err}): rerun 'fgcalib run' to rewrite it") from err
        return EXIT_OK
    cfg = config.load(target)
    with _progress(not args.json) as progress:
        ins = diagnose.inspect_config(cfg, progress)
    if args.json:
        print(json.dumps(ins.as_dict(), indent=1, default=str))
    else:
        joints = [cfg.kinematics.topic] if cfg.kinematics.source == "joint_states" else []
        topics = list(dict.fromkeys([*joints, "/tf", "/tf_static", *(c.topic for c in cfg.cameras)]))
        _print_inspection(ins, con, topics)
    if args.strict and ins.problems:
        more = f" (and {len(ins.problems) - 1} more above)" if len(ins.problems) > 1 else ""
        raise diagnose.InspectError(f"{target}: {ins.problems[0]}{more}")
    return EXIT_OK


def cmd_simulate(args: argparse.Namespace) -> int:
    from fg_calib import sim

    result = sim.simulate(Path(args.scenario), Path(args.out) if args.out else None)
    if not args.quiet:
        _console().print(f"wrote {result.out}: {result.summary}" if hasattr(result, "summary")
                         else f"wrote {result.out}")
    return EXIT_OK


def cmd_recalibrate(args: argparse.Namespace) -> int:
    from fg_calib import config, pipeline, recalibrate

    cfg = config.load(Path(args.config))
    free = [j.strip() for j in (args.free or "").split(",") if j.strip()]
    if args.check and args.keep_covariance:
        raise recalibrate.RecalibrationError("--check tests the earlier calibration as it is: "
                                             "do not combine it with --keep-covariance")
    out_dir = Path(args.out) if args.out else cfg.output.dir
    if not args.check:
        recalibrate.check_options(free, args.keep_covariance, out_dir, Path(args.parent))
    with _progress(not args.quiet) as progress:
        session, freed = recalibrate.open_session(cfg, Path(args.parent), free, progress)
    if args.check:
        from rich.console import Console

        result = recalibrate.check(session, args.alpha, freed)
        if args.out:
            inputs = [cfg.robot.urdf] + [p for p, _ in cfg.bag_paths()] + ([cfg.source] if cfg.source else [])
            path = recalibrate.write_check(result, Path(args.out), inputs)
        width = None if sys.stdout.isatty() else 160
        recalibrate.print_check(result, Console(highlight=False, markup=False, width=width))
        if args.out and not args.quiet:
            _console().print(f"wrote {path}")
        return EXIT_OK
    if args.keep_covariance:
        run = recalibrate.recalibrate_keep_covariance(session, freed)
    else:
        run = recalibrate.recalibrate_held(session, freed)
    recalibrate.write(run, session, out_dir, report=not args.no_report)
    doc = pipeline.calibration_document(run)
    if not args.quiet:
        held = doc.get("held") or []
        _console().print(f"recalibrated from {args.parent} ({doc['mode']}): freed "
                         f"{', '.join(freed) or 'none'}" + (f"; held {len(held)} parameters at their earlier "
                                                           "estimates" if held else ""))
    _print_summary(run, doc, out_dir, args.quiet)
    return EXIT_OK


def cmd_experiment(args: argparse.Namespace) -> int:
    from fg_calib import experiment

    opts = experiment.Options(experiment.parse_offsets(args.offsets), args.shift, args.link, args.axis)
    console = None
    if not args.quiet:
        from rich.console import Console

        console = Console(highlight=False, width=None if sys.stdout.isatty() else 160)
    experiment.run(args.name, Path(args.input), Path(args.out), opts, console)
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fgcalib", description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--version", action="version", version=f"fg_calib {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks for internal errors")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="calibrate: bags + URDF -> calibrated URDF, covariance, report")
    p.add_argument("config", help="config YAML (DESIGN.md schema)")
    p.add_argument("--out", help="output folder (default: output.dir of the config)")
    p.add_argument("--no-report", action="store_true", help="skip report.html and the plots")
    p.add_argument("--incremental", action="store_true",
                   help="solve with gtsam.ISAM2, adding the scenes one by one (same answer as the batch solve)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("inspect", help="without solving: bag contents, URDF-vs-TF check, observability; "
                                       "or summarise a result folder")
    p.add_argument("target", help="config YAML, or a result folder written by 'fgcalib run'")
    p.add_argument("--json", action="store_true", help="machine-readable output on stdout")
    p.add_argument("--strict", action="store_true",
                   help="exit 2 (with an error: line naming the first problem) when any problem is found, "
                        "e.g. to stop a recording pipeline before calibrating")
    p.set_defaults(func=cmd_inspect)

    p = sub.add_parser("simulate", help="write bags + ground truth for a scenario")
    p.add_argument("scenario", help="scenario YAML")
    p.add_argument("--out", help="output folder (must not exist or be empty)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser(
        "recalibrate", help="start from an earlier result, free only the named links, solve the new data",
        description="Recalibrate on new data (the config's bags) starting from an earlier result. Default: hold "
                    "every parameter at its earlier estimate and re-estimate only the --free joints' configured "
                    "parameters; held ones are reported with 'held: true' and their earlier sigma. "
                    "--keep-covariance: use the earlier posterior as a joint prior so the new data refines all "
                    "parameters (--free joints get their configured prior instead). --check: test whether the "
                    "new data is consistent with the earlier calibration (chi-square on the residuals) and, if "
                    "not, which link most likely moved; it prints a table and writes check.yaml only with --out.")
    p.add_argument("config", help="config YAML for the new data (same robot and parameters as the earlier run)")
    p.add_argument("--from", dest="parent", required=True, metavar="RESULT_DIR",
                   help="output folder of an earlier 'fgcalib run' (holds calibration.yaml)")
    p.add_argument("--free", metavar="JOINT[,JOINT...]",
                   help="joints whose configured parameters may have changed (required unless --keep-covariance "
                        "or --check; with --check: only these links are tried)")
    p.add_argument("--out", help="output folder (default: output.dir of the config; with --check: "
                                 "write check.yaml there, default: print only)")
    p.add_argument("--keep-covariance", action="store_true",
                   help="the earlier posterior (estimates + covariance) as one joint prior instead of holding")
    p.add_argument("--check", action="store_true",
                   help="change detector: consistent/inconsistent, and which link most likely moved")
    p.add_argument("--alpha", type=float, default=0.01, help="significance level of --check (default 0.01)")
    p.add_argument("--no-report", action="store_true", help="skip report.html and the plots")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_recalibrate)

    p = sub.add_parser(
        "experiment", help="reproduce the thesis's experiments (solvers, spread, groups, perturbation) with plots",
        description="solvers: our LM/Dogleg/GN vs the thesis's scipy trf/dogbox/lm x surface offsets; spread: each "
                    "scene calibrated alone, spread vs posterior sigma, unobservable directions marked; groups: "
                    "cross-camera distance per pose group; perturbation (needs a scenario): shift one link's truth, "
                    "recalibrate all / cameras only / that link only; all: the four. A scenario given to the others "
                    "is simulated first. Writes experiment.yaml, PNG plots and README.md into --out.")
    p.add_argument("name", choices=["solvers", "spread", "groups", "perturbation", "all"])
    p.add_argument("input", metavar="CONFIG_OR_SCENARIO", help="config YAML, or scenario YAML (fgcalib simulate)")
    p.add_argument("--out", required=True, help="output folder (replaced atomically)")
    p.add_argument("--offsets", help="solvers: surface offsets in m, comma-separated (default 0,0.02,0.035,0.05)")
    p.add_argument("--shift", type=float, default=0.03, help="perturbation: added to the link's true axis (m or rad; "
                                                             "default 0.03)")
    p.add_argument("--link", default="chest_camera_joint", help="perturbation: the joint whose origin moves "
                                                                "(default chest_camera_joint)")
    p.add_argument("--axis", default="y", choices=["x", "y", "z", "roll", "pitch", "yaw"],
                   help="perturbation: the axis that moves (default y)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_experiment)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except _input_errors() as err:
        msg = " ".join(str(err).split())
        print(f"error: {msg}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return EXIT_INTERNAL
    except Exception as err:  # a bug of ours, not bad input
        if args.debug:
            traceback.print_exc()
        print(f"internal error: {type(err).__name__}: {err} (rerun with --debug for the traceback; "
              "please report it)", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
