"""The ``fgcalib`` command: each subcommand returns an exit code (0 ok, 2 bad input, 1 internal error,
130 interrupted).

Every layer raises its own error class with a built message; they are turned into one ``error:``
line here and nowhere else. The module imports only the standard library at first, so that the
interrupt handling (interrupts.py) is in place before the heavy libraries load.
"""

from __future__ import annotations

import sys

from fg_calib import __version__, interrupts

if __name__ == "__main__" or (getattr(sys, "argv", None) or [""])[0].endswith("fgcalib"):
    interrupts.early_exit()  # the program, not an import by a test or a script: Ctrl-C from the first moment

import argparse  # noqa: E402 (after the early handler on purpose)
import shlex  # noqa: E402
import traceback  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any, NoReturn, cast  # noqa: E402

from fg_calib.errors import InputError  # noqa: E402

EXIT_OK, EXIT_INTERNAL, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130
# an error line longer than this is cut (a message quoting a huge value must not flood the terminal)
MAX_ERROR_CHARS = 2000
# the documentation ships inside the package (the repository's docs/ links here), so --help can name
# files that exist wherever fg_calib is installed
DOCS = Path(__file__).resolve().parent / "docs"


def cmd_run(args: argparse.Namespace) -> int:
    from fg_calib import config, console, export, pipeline, pngplot, report_png, result_folder

    cfg = config.load(Path(args.config))
    out_dir = Path(args.out) if args.out else cfg.output.dir
    # refuse a bad output folder before the (long) read and solve, not after
    bags = [p for p, _ in cfg.bag_paths()]
    export.check_not_input(out_dir, [cfg.robot.urdf, *bags] + ([cfg.source] if cfg.source else []), bags)
    export.check_replaceable(out_dir)
    # one live display over the whole run (stderr, a terminal only): reading, solving, writing. The PNG
    # worker starts first: its interpreter and matplotlib load on the second core while this one reads
    # the robot and the bags; it draws from the end of the solve on, while the self-check runs
    with console.progress(not args.quiet, bags=len(bags)) as progress, \
            pngplot.Renderer(processes=0 if args.no_report else 1) as pngs:
        prep = pipeline.prepare(cfg, progress, status=console.status)
        solver = None
        if args.incremental:
            from fg_calib import incremental

            solver = incremental.isam2_solver(prep.data)
        with console.solving(not args.quiet, "isam2" if args.incremental else cfg.solver.method) as on_iteration:
            run = pipeline.calibrate(prep, progress=on_iteration, solver=solver, status=console.status)
        if not args.no_report:
            pngs.start(report_png.early(run))
        if not args.no_check:
            from fg_calib import selfcheck

            console.stage("self-check")
            run.self_check = selfcheck.check(run, status=console.status)
            run.target_check = selfcheck.check_targets(run, status=console.status)
        if args.pose_folds:
            from fg_calib import pose_check

            console.stage("pose check")
            run.pose_check = pose_check.block(pose_check.cross_validate(run.prepared, args.pose_folds))
        console.stage("writing")
        doc = result_folder.write_result(run, out_dir, report=not args.no_report, status=console.status,
                                         renderer=pngs)
    console.print_summary(doc, out_dir, args.quiet)
    return EXIT_OK


def cmd_inspect(args: argparse.Namespace) -> int:
    import json

    from fg_calib import calibration_file, config, console, export, inspect

    target = Path(args.target)
    con = console.terminal()
    if target.is_dir():
        doc = calibration_file.load(target)
        if args.json:
            print(json.dumps(doc, indent=1, default=str))
        else:
            try:
                console.print_result(doc, con)
            except (KeyError, TypeError, ValueError, IndexError, AttributeError) as err:
                raise export.OutputError(f"{target}/calibration.yaml is incomplete or damaged ({type(err).__name__}: "
                                         f"{err}): rerun 'fgcalib run' to rewrite it") from err
        return EXIT_OK
    cfg = config.load(target)
    with console.progress(not args.json, kind="inspect", bags=len(cfg.bag_paths())) as progress:
        ins = inspect.inspect_config(cfg, progress, status=console.status)
    if args.json:
        print(json.dumps(ins.as_dict(), indent=1, default=str))
    else:
        joints = [cfg.kinematics.topic] if cfg.kinematics.source == "joint_states" else []
        topics = list(dict.fromkeys([*joints, "/tf", "/tf_static", *(c.topic for c in cfg.cameras)]))
        console.print_inspection(ins, con, topics)
    if args.strict and ins.problems:
        more = f" (and {len(ins.problems) - 1} more above)" if len(ins.problems) > 1 else ""
        raise inspect.InspectError(f"{target}: {ins.problems[0]}{more}")
    return EXIT_OK


def cmd_simulate(args: argparse.Namespace) -> int:
    from fg_calib import console, sim

    poses = objects = None
    if args.poses:
        from fg_calib import plan

        poses = plan.read_plan_poses(Path(args.poses))
        objects = plan.read_plan_objects(Path(args.poses))
    with console.progress(not args.quiet, kind="simulate") as progress:
        result = sim.simulate(Path(args.scenario), Path(args.out) if args.out else None, progress,
                              status=console.status, poses=poses, objects=objects)
    if not args.quiet:
        console.terminal().print(f"wrote {result.out}: {result.summary}" if hasattr(result, "summary")
                         else f"wrote {result.out}")
    return EXIT_OK


def cmd_plan(args: argparse.Namespace) -> int:
    from fg_calib import config, console, plan
    from fg_calib.errors import PlanError
    from fg_calib.sim import load_scenario

    cfg = config.load(Path(args.config))
    sc = load_scenario(Path(args.scenario))
    model = plan.scenario_model(sc)
    if args.sample is not None and args.sample < 1:
        raise PlanError(f"--sample {args.sample}: expected a positive number of candidates")
    if args.candidates is not None:
        raw = plan.read_candidates(Path(args.candidates), sc, model)
    elif args.around:
        raw = plan.sample_around(sc, model, args.sample, args.seed, args.spread)
    else:
        raw = plan.sample_candidates(model, args.sample, args.seed)
    collider = plan.collision_checker(sc, model, plan.parse_pairs(args.allow_collision or ()),
                                      Path(args.srdf) if args.srdf else None)
    start = Path(args.from_dir) if args.from_dir else None
    if args.objects is not None:
        from fg_calib import placements

        result = placements.make_plan(cfg, sc, raw, args.add, args.objects, args.criterion, args.parameters or (),
                                      start, args.reset or (), collider)
    else:
        result = plan.make_plan(cfg, sc, raw, args.add, args.criterion, args.parameters or (), start,
                                args.reset or (), collider)
    drawn = f"--sample {args.sample}" + (f" --around --spread {args.spread:g}" if args.around else "")
    source = {"config": str(args.config), "scenario": str(args.scenario),
              "candidate_source": str(args.candidates) if args.candidates else drawn,
              "seed": args.seed, "from": str(args.from_dir) if args.from_dir else None}
    if args.objects is not None:
        source["objects_per_pose"] = args.objects
    doc = plan.document(result, source)
    out = Path(args.out)
    plan.write(out, doc)
    if not args.quiet:
        console.print_plan(doc, out, console.terminal())
    return EXIT_OK


def cmd_recalibrate(args: argparse.Namespace) -> int:
    from fg_calib import config, console, recalibrate

    cfg = config.load(Path(args.config))
    free = [j.strip() for j in (args.free or "").split(",") if j.strip()]
    if args.check and args.keep_covariance:
        raise recalibrate.RecalibrationError("--check tests the earlier calibration as it is: "
                                             "do not combine it with --keep-covariance")
    out_dir = Path(args.out) if args.out else cfg.output.dir
    if not args.check:
        recalibrate.check_options(free, args.keep_covariance, out_dir, Path(args.parent))
    with console.progress(not args.quiet, bags=len(cfg.bag_paths())) as progress:
        session, freed = recalibrate.open_session(cfg, Path(args.parent), free, progress)
    if args.check:
        from rich.console import Console

        result = recalibrate.check(session, args.alpha, freed)
        if args.out:
            bags = [p for p, _ in cfg.bag_paths()]
            inputs = [cfg.robot.urdf, *bags] + ([cfg.source] if cfg.source else [])
            path = recalibrate.write_check(result, Path(args.out), inputs, bags)
        width = None if sys.stdout.isatty() else 160
        recalibrate.print_check(result, Console(highlight=False, markup=False, width=width))
        if args.out and not args.quiet:
            console.terminal().print(f"wrote {path}")
        return EXIT_OK
    if args.keep_covariance:
        run = recalibrate.recalibrate_keep_covariance(session, freed)
    else:
        run = recalibrate.recalibrate_held(session, freed)
    doc = recalibrate.write(run, session, out_dir, report=not args.no_report)
    if not args.quiet:
        held = doc.get("held") or []
        console.terminal().print(f"recalibrated from {args.parent} ({doc['mode']}): freed "
                         f"{', '.join(freed) or 'none'}" + (f"; held {len(held)} parameters at their earlier "
                                                           "estimates" if held else ""))
    console.print_summary(doc, out_dir, args.quiet)
    return EXIT_OK


def cmd_experiment(args: argparse.Namespace) -> int:
    from fg_calib import console as terminal
    from fg_calib import experiment

    opts = experiment.Options(experiment.parse_offsets(args.offsets), args.shift, args.link, args.axis,
                              engine=_engine(args))
    console = None
    if not args.quiet:
        from rich.console import Console

        console = Console(highlight=False, width=None if sys.stdout.isatty() else 160)
    with terminal.tasks(not args.quiet, f"{args.name}: independent solves", "tasks") as progress:
        experiment.run(args.name, Path(args.input), Path(args.out), opts, console, progress)
    return EXIT_OK


def cmd_fleet(args: argparse.Namespace) -> int:
    from fg_calib import console, fleet

    engine = _engine(args)
    configs = [Path(c) for c in args.configs]
    with console.tasks(not args.quiet, "calibrating the fleet", "robots") as progress:
        res = fleet.run_fleet(configs, Path(args.out), engine, report=not args.no_report, check=not args.no_check,
                              progress=progress)
    if not args.quiet:
        console.print_fleet(res, console.terminal())
    err = fleet.failure(res)
    if err is not None:
        raise err
    return EXIT_OK


def _add_fleet(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``fgcalib fleet CONFIG... --out DIR``: one calibration per robot, in parallel."""
    p = sub.add_parser(
        "fleet", help="calibrate a fleet: 'fgcalib run' for each robot's config, in parallel (Dask)",
        description="Run 'fgcalib run' for each CONFIG into DIR/<name>/ (name: the config's file stem; the "
                    "folder's name in front where stems are equal) and write DIR/fleet.yaml, a summary per robot "
                    "(status, verdict, held-out error, iterations), also printed. Every config is checked before "
                    "any robot is calibrated. The robots run as independent tasks: on a Dask LocalCluster on this "
                    "machine (--workers), on an existing cluster (--scheduler) or serially (--workers 1), with the "
                    "same results. DIR is written as a whole. A robot whose data cannot be calibrated is marked "
                    f"failed (exit 2); the others are kept. Details: {DOCS / 'architecture.md'} (\"Sweeps and "
                    "fleets\").")
    p.add_argument("configs", nargs="+", metavar="CONFIG", help="a robot's config YAML (as for 'fgcalib run')")
    p.add_argument("--out", required=True, metavar="DIR", help="the fleet's folder (replaced as a whole)")
    p.add_argument("--no-report", action="store_true", help="skip report.html and the plots")
    p.add_argument("--no-check", action="store_true", help="skip the held-out self-check")
    _add_engine(p, "auto")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_fleet)


def _engine(args: argparse.Namespace) -> Any:
    """The sweep engine of --workers / --scheduler (fg_calib.sweep)."""
    from fg_calib import sweep

    return sweep.Engine(sweep.parse_workers(args.workers), args.scheduler)


def _add_engine(p: argparse.ArgumentParser, default: str) -> None:
    """--workers / --scheduler: where a command's independent tasks run (docs/architecture.md, "Sweeps and
    fleets"); the results are the same wherever they run."""
    p.add_argument("--workers", default=default, metavar="N|auto",
                   help="independent tasks in N worker processes of a Dask LocalCluster on this machine; 1: serial "
                        f"in this process; auto: one per core (default {default})")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the tasks on an existing Dask cluster (e.g. tcp://10.0.0.5:8786) instead; its workers "
                        "must see the input and output paths as this machine does (a shared file system)")


def cmd_export_bag(args: argparse.Namespace) -> int:
    from fg_calib import calibration_file, config, console, export, ros_outputs
    from fg_calib.errors import ConfigError
    from fg_calib.robot import KinematicTree

    result, bag, out = Path(args.result), Path(args.bag), Path(args.out)
    doc = calibration_file.load(result)
    recorded = ((doc.get("inputs") or {}).get("config") or {}).get("path")
    if args.config is None and not (isinstance(recorded, str) and Path(recorded).is_file()):
        raise ConfigError(f"{result}/calibration.yaml names no config file that exists here ({recorded!r}): give the "
                          "run's config with --config (its cameras' topics and frames, and the joint states topic)")
    cfg = config.load(Path(args.config) if args.config else Path(str(recorded)))
    if cfg.kinematics.source != "joint_states":
        raise ConfigError(f"{cfg.source}: kinematics.source is {cfg.kinematics.source!r}: export-bag republishes /tf "
                          "from /joint_states (a bag of /tf alone already is what robot_state_publisher made)",
                          key="kinematics.source")
    export.check_not_input(out, [bag, result], [bag, result])
    base_frame = (doc.get("robot") or {}).get("base_frame") or cfg.robot.base_frame
    tree = KinematicTree.load(result / "calibrated.urdf", base_frame, named_in="result folder")
    done = ros_outputs.export_bag(tree, bag, out, joint_topic=cfg.kinematics.topic,
                                  cameras={c.topic: c.frame for c in cfg.cameras},
                                  sync_tolerance=cfg.kinematics.sync_tolerance)
    if not args.quiet:
        console.terminal().print(f"wrote {done.out}: {done.messages} messages; /tf from {done.joint_states} joint "
                                 f"states and calibrated.urdf, {done.objects} {ros_outputs.OBJECTS_TOPIC} messages, "
                                 f"{done.kept_tf} other transforms kept")
    return EXIT_OK


def _add_export_bag(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``fgcalib export-bag RESULT_DIR BAG --out OUT``: a corrected copy of a bag."""
    p = sub.add_parser(
        "export-bag", help="a corrected copy of a bag: /tf, /tf_static from calibrated.urdf, /object_positions",
        description="Copy BAG to --out with /tf and /tf_static republished from RESULT_DIR/calibrated.urdf "
                    "(robot_state_publisher-style: the movable joints at each joint state, the fixed joints "
                    "latched; transforms of frames that are not the robot's are kept) and each detection of the "
                    "config's cameras transformed into the base frame with the calibrated chain on "
                    "/object_positions (the thesis's DetectedObjectArray). Every other topic is copied as "
                    f"recorded. The input is never changed. Details: {DOCS / 'outputs.md'}.")
    p.add_argument("result", metavar="RESULT_DIR", help="output folder of 'fgcalib run' (calibrated.urdf)")
    p.add_argument("bag", help="ROS 1 .bag file or ROS 2 bag folder")
    p.add_argument("--out", required=True, help="the new bag (.bag for ROS 1, a new folder for ROS 2); never replaced")
    p.add_argument("--config", help="the run's config (default: the one calibration.yaml names)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_export_bag)


def cmd_urdf_from_dh(args: argparse.Namespace) -> int:
    from fg_calib import console, dh

    table = dh.write_urdf(Path(args.table), Path(args.out))
    if not args.quiet:
        console.terminal().print(f"wrote {args.out}: {table.robot}, {table.convention} DH, "
                                 f"{dh.joint_count_text(table)} joints, base {table.base_frame}, "
                                 f"flange {table.flange_name}" + (f", tool {table.tool_name}" if table.tool else ""))
    return EXIT_OK


def _add_urdf_from_dh(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``fgcalib urdf-from-dh TABLE --out ROBOT.urdf``: a URDF from a DH table."""
    p = sub.add_parser(
        "urdf-from-dh", help="a URDF from a Denavit-Hartenberg table (standard or modified DH), to calibrate with",
        description="Write a URDF whose joints carry the frames of a DH table (standard or modified convention, "
                    "revolute and prismatic joints): each row becomes a joint with axis z whose origin is the "
                    "row's constant transform, so that a calibration's origin offsets on these joints correct "
                    f"the DH parameters. Table format and the mapping: {DOCS / 'config.md'} (\"DH tables\").")
    p.add_argument("table", metavar="TABLE", help="DH table YAML")
    p.add_argument("--out", required=True, help="the URDF to write (written atomically; never the table itself)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_urdf_from_dh)


def cmd_node(args: argparse.Namespace) -> int:
    from fg_calib import config, node

    cfg = config.load(Path(args.config))
    opts = node.NodeOptions(Path(args.out) if args.out else cfg.output.dir, report=not args.no_report,
                            auto_scenes=args.auto_scenes, robot_description=args.robot_description,
                            argv=tuple(args.ros_args))
    node.run_node(cfg, opts)
    return EXIT_OK


def _add_run(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``fgcalib run CONFIG``: calibrate."""
    p = sub.add_parser("run", help="calibrate: bags + URDF -> calibrated URDF, covariance, report",
                       description="Calibrate: read the bags, associate the objects two or more cameras see (and "
                                   "the views of the configured fixed and attached landmarks), solve the bundle "
                                   "adjustment, check the result on held-out scenes, write calibration.yaml, "
                                   "calibrated.urdf, the static_tf files, objects.csv and report.html. "
                                   f"Config schema: {DOCS / 'config.md'}; output files: "
                                   f"{DOCS / 'outputs.md'}; the model: {DOCS / 'model.md'}.")
    p.add_argument("config", help=f"config YAML (schema: {DOCS / 'config.md'})")
    p.add_argument("--out", help="output folder (default: output.dir of the config)")
    p.add_argument("--no-report", action="store_true", help="skip report.html and the plots")
    p.add_argument("--incremental", action="store_true",
                   help="solve with gtsam.ISAM2, adding the scenes one by one (same answer as the batch solve)")
    p.add_argument("--pose-folds", choices=("interleaved", "blocks"),
                   help="also a 5-fold held-out check of the pose views (cameras with observation: pose), fold = "
                        "view index mod 5 (interleaved) or 5 contiguous blocks: pose_check in calibration.yaml")
    p.add_argument("--no-check", action="store_true",
                   help="skip the held-out self-check (with 3 or more scenes, each of up to 5 folds of scenes is "
                        "calibrated on the others and predicts the left-out ones: up to 5 more solves; for fixed "
                        "and attached landmarks recorded in fewer scenes, folds of their still segments; a rig "
                        "with both gets both checks)")
    p.add_argument("--quiet", action="store_true", help="no progress display and no summary (the files are the same)")
    p.set_defaults(func=cmd_run)


def _add_inspect(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``fgcalib inspect CONFIG|RESULT_DIR``: look at the inputs (or a result) without solving."""
    p = sub.add_parser("inspect", help="without solving: bag contents, URDF-vs-TF check, observability; "
                                       "or summarise a result folder")
    p.add_argument("target", help="config YAML, or a result folder written by 'fgcalib run'")
    p.add_argument("--json", action="store_true", help="machine-readable output on stdout")
    p.add_argument("--strict", action="store_true",
                   help="exit 2 (with an error: line naming the first problem) when any problem is found, "
                        "e.g. to stop a recording pipeline before calibrating")
    p.set_defaults(func=cmd_inspect)


def _add_simulate(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``fgcalib simulate SCENARIO``: write bags and ground truth."""
    p = sub.add_parser("simulate", help="write bags + ground truth for a scenario")
    p.add_argument("scenario", help="scenario YAML")
    p.add_argument("--out", help="output folder (must not exist or be empty)")
    p.add_argument("--poses", metavar="PLAN.yaml",
                   help="record these arm poses instead of the scenario's scenes (one scene each): a plan.yaml "
                        "of 'fgcalib plan', to check a plan in simulation")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_simulate)


def _add_plan(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``fgcalib plan CONFIG --scenario SCENARIO``: which arm poses to record next."""
    p = sub.add_parser(
        "plan", help="choose the arm poses to record next (most information for the calibration)",
        description=("Choose K arm configurations out of candidates (given, or sampled within the joint limits) "
                     "that most reduce the calibration's uncertainty: each checked for joint limits, clearance "
                     "above the table, every camera seeing the table region (the scenario's camera model) and, "
                     "with <collision> geometry in the URDF, no self-collision; "
                     "writes plan.yaml (ranked joint positions, predicted sigma before/after, predicted "
                     "cross-camera error, what stays unobservable). 'fgcalib simulate SCENARIO --poses plan.yaml' "
                     f"checks it in simulation. Docs: {DOCS / 'outputs.md'} ('Planning what to record')."))
    p.add_argument("config", help="config YAML (parameters, priors, noise)")
    p.add_argument("--scenario", required=True,
                   help="scenario YAML: the cameras' field of view and range, objects.region, scenes.duration")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--candidates", help="YAML list of {joint: angle} maps or names of the scenario's poses")
    src.add_argument("--sample", type=int, help="draw N candidates uniformly within the joint limits")
    p.add_argument("--around", action="store_true",
                   help="with --sample: draw within ±--spread of the scenario's named poses instead")
    p.add_argument("--spread", type=float, default=0.3, help="rad (or m), for --around (default 0.3)")
    p.add_argument("--seed", type=int, default=0, help="seed of --sample (default 0)")
    p.add_argument("--add", type=int, required=True, metavar="K", help="number of poses to choose")
    p.add_argument("--criterion", choices=("D", "A", "error"), default="D",
                   help="D: log det of the information on the observable subspace (default); A: sum of the "
                        "variances of --parameters; error: predicted cross-camera error over the workspace")
    p.add_argument("--parameters", nargs="+", metavar="NAME", help="axes (joint.x) or parameters for --criterion A")
    p.add_argument("--from", dest="from_dir", metavar="RESULT_DIR",
                   help="start from an earlier result's posterior (calibration.yaml) instead of the priors")
    p.add_argument("--reset", nargs="+", metavar="JOINT",
                   help="with --from: these parameters start from their priors again (e.g. a bumped camera mount)")
    p.add_argument("--allow-collision", action="append", metavar="LINK_A,LINK_B",
                   help="a link pair that may touch: never tested for self-collision (repeatable; adjacent links "
                        "are never tested)")
    p.add_argument("--objects", type=int, metavar="N",
                   help="also place N objects for every pose on objects.region's grid (written to plan.yaml; "
                        "'simulate --poses' puts exactly those on the table)")
    p.add_argument("--srdf", metavar="FILE", help="a MoveIt SRDF: its <disable_collisions> pairs are never tested")
    p.add_argument("--out", default="plan.yaml", help="plan file to write (default ./plan.yaml)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_plan)


def _add_recalibrate(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``fgcalib recalibrate CONFIG --from RESULT_DIR``: hold, keep the covariance, or check."""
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


def _add_experiment(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``fgcalib experiment NAME INPUT``: the thesis's experiments."""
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
    _add_engine(p, "1")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_experiment)


def _add_node(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``fgcalib node CONFIG``: the live calibration node on ROS 1."""
    p = sub.add_parser(
        "node", help="the live node on ROS 1: record the topics, calibrate on request, publish the result",
        description="The thesis's live calibration node (ROS 1; needs the system's rospy and rosbag). "
                    "Records the config's joint-state (or /tf) and detection topics; on a message on ~calibrate "
                    "(std_msgs/Empty), or by itself every --auto-scenes scenes, calibrates on what it received "
                    "exactly as 'fgcalib run' would, writes OUT/NNN/ (a result folder) beside OUT/NNN.bag (the "
                    "data) and publishes /object_positions, the calibrated camera mounts on /tf_static and "
                    "~result (calibration.yaml; all latched). ~recalibrate (std_msgs/String 'JOINT[,JOINT]') "
                    f"frees only those links on the data since the last result. Details: {DOCS / 'ros.md'}.")
    p.add_argument("config", help=f"config YAML (schema: {DOCS / 'config.md'}; its bags: only the first entry's "
                                  "group and scene_gap are used)")
    p.add_argument("ros_args", nargs="*", metavar="NAME:=VALUE",
                   help="ROS remappings (/yolo_arm_detection:=/zed/objects) and private parameters (_auto_scenes:=3)")
    p.add_argument("--out", help="session folder for the results (default: output.dir of the config)")
    p.add_argument("--auto-scenes", type=int, default=0, metavar="N",
                   help="also calibrate by itself when N scenes have been recorded since the last result (0: only "
                        "on request)")
    p.add_argument("--robot-description", action="store_true",
                   help="take the URDF from the robot_description parameter (robot_state_publisher's) instead of "
                        "robot.urdf of the config; saved as OUT/robot_description.urdf")
    p.add_argument("--no-report", action="store_true", help="skip report.html and the plots")
    p.set_defaults(func=cmd_node)


class Parser(argparse.ArgumentParser):
    """argparse with the contract's error form: one ``error:`` line naming the command and where its
    help is, exit 2 (the usage block stays on ``--help``). Subcommands' parsers are of this class too."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_BAD_INPUT, f"error: {one_line(f'{self.prog}: {message}')} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="fgcalib", description=(
        "Calibrate a robot's kinematic model (URDF) from two or more cameras on different branches seeing the "
        "same objects, or cameras seeing landmarks fixed in the cell or attached to the robot: a GTSAM bundle "
        "adjustment with error bars and the directions the data cannot determine. "
        f"Exit codes: 0 ok, 2 bad input (one 'error:' line), 1 internal error, 130 interrupted. Docs: {DOCS}"))
    parser.add_argument("--version", action="version", version=f"fg_calib {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks for internal errors")
    # the subcommands' parsers are Parsers too (add_subparsers takes the parser's class)
    sub = cast("argparse._SubParsersAction[argparse.ArgumentParser]",
               parser.add_subparsers(dest="command", required=True))
    _add_run(sub)
    _add_inspect(sub)
    _add_simulate(sub)
    _add_plan(sub)
    _add_recalibrate(sub)
    _add_experiment(sub)
    _add_fleet(sub)
    _add_export_bag(sub)
    _add_node(sub)
    _add_urdf_from_dh(sub)
    return parser


def one_line(message: str, limit: int = MAX_ERROR_CHARS) -> str:
    """The message on one line (whitespace collapsed), cut to ``limit`` characters with a note of how many
    were cut (of a huge message only the head is collapsed: the count is then of its raw characters)."""
    huge = len(message) > 4 * limit
    msg = " ".join((message[: 4 * limit] if huge else message).split())
    total = len(message) if huge else len(msg)
    if total <= limit:
        return msg
    return f"{msg[:limit]}… ({total - limit} characters cut)"


def main(argv: Sequence[str] | None = None) -> int:
    with interrupts.handling():
        try:
            return _main(sys.argv[1:] if argv is None else list(argv))
        except KeyboardInterrupt as err:
            # ignore a second press while we report and leave: one line, no second traceback
            interrupts.ignore()
            print(f"error: interrupted ({interrupts.signal_name(err)})", file=sys.stderr)
            return EXIT_INTERRUPTED


def _main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    from fg_calib import manifest

    manifest.COMMAND.set(shlex.join(["fgcalib", *argv]))
    try:
        code = int(args.func(args))
    except InputError as err:
        print(f"error: {one_line(str(err))}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as err:  # a bug of ours, not bad input
        if args.debug:
            traceback.print_exc()
        print(one_line(f"internal error: {type(err).__name__}: {err} (rerun with --debug for the traceback; "
                       "please report it)"), file=sys.stderr)
        return EXIT_INTERNAL
    interrupts.raise_pending()  # an interrupt during the final rename: the result is complete, still exit 130
    return code


if __name__ == "__main__":
    sys.exit(main())
