"""The ``fgcalib`` command: each subcommand returns an exit code (0 ok, 2 bad input, 1 internal error).

Every layer raises its own error class with a built message; they are turned into one ``error:``
line here and nowhere else.
"""

from __future__ import annotations

import argparse
import sys
import traceback
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from fg_calib import __version__

EXIT_OK, EXIT_INTERNAL, EXIT_BAD_INPUT = 0, 1, 2


def _input_errors() -> tuple[type[BaseException], ...]:
    from fg_calib.bags import BagError
    from fg_calib.config import ConfigError
    from fg_calib.export import OutputError
    from fg_calib.graph.params import ParameterError
    from fg_calib.observations import DataError
    from fg_calib.robot import RobotError
    from fg_calib.sim import SimError
    from fg_calib.solve import SolveError

    return (ConfigError, RobotError, BagError, DataError, ParameterError, SolveError, OutputError, SimError)


def _console():
    from rich.console import Console

    return Console(stderr=True, highlight=False)


@contextmanager
def _progress(enabled: bool) -> Iterator[Callable[[str, int, int], None] | None]:
    """A rich progress bar for bag reading (stderr; silent when not a terminal or --quiet)."""
    if not enabled or not sys.stderr.isatty():
        yield None
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=_console(), transient=True) as bar:
        tasks: dict[str, int] = {}

        def update(name: str, done: int, total: int) -> None:
            if name not in tasks:
                tasks[name] = bar.add_task(f"reading {name}", total=total)
            bar.update(tasks[name], completed=done, total=total)

        yield update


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
    if doc["unobservable"]:
        con.print("[bold yellow]warning:[/] the data cannot determine these directions (the prior decides them):")
        for u in doc["unobservable"]:
            con.print(f"  {u['direction']}  ({u['note']})")
        con.print("  lock one parameter of each (remove the axis from 'free'), or record more varied arm "
                  "poses / objects in other regions of the workspace")
    con.print(f"wrote {out_dir}/calibration.yaml, calibrated.urdf, objects.csv, report.html")


def cmd_run(args: argparse.Namespace) -> int:
    from fg_calib import config, pipeline

    cfg = config.load(Path(args.config))
    out_dir = Path(args.out) if args.out else cfg.output.dir
    with _progress(not args.quiet) as progress:
        prep = pipeline.prepare(cfg, progress)
    run = pipeline.calibrate(prep)
    pipeline.write_result(run, out_dir, report=not args.no_report)
    _print_summary(run, pipeline.calibration_document(run), out_dir, args.quiet)
    return EXIT_OK


def cmd_simulate(args: argparse.Namespace) -> int:
    from fg_calib import sim

    result = sim.simulate(Path(args.scenario), Path(args.out) if args.out else None)
    if not args.quiet:
        _console().print(f"wrote {result.out}: {result.summary}" if hasattr(result, "summary")
                         else f"wrote {result.out}")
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
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("simulate", help="write bags + ground truth for a scenario")
    p.add_argument("scenario", help="scenario YAML")
    p.add_argument("--out", help="output folder (must not exist or be empty)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_simulate)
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
