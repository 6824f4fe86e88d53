"""``fgcalib fleet``: ``fgcalib run`` for each robot's config, as independent tasks on a sweep engine
(sweep.py), into ``DIR/<name>/`` with a summary ``DIR/fleet.yaml`` (docs/outputs.md, "fgcalib fleet").

* Every config is checked before any robot is calibrated (schema, URDF, parameters, output folders):
  one bad config is one ``error:`` line and nothing is written.
* A robot's name is its config's file stem; where two stems are equal (simulated datasets are all
  ``config.yaml``) the config's folder name is put in front (``robot_a-config``).
* ``DIR`` is written as a whole (export.atomic_dir, manifest kind ``fleet``): an interrupted fleet
  leaves no folder behind; each robot's folder is exactly what ``fgcalib run`` writes (its own
  manifest inside). A robot whose data cannot be calibrated is marked failed in the summary; the
  others are kept, and the command then ends with one ``error:`` line naming it (exit 2).
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from fg_calib import config, export, manifest, pipeline, result_folder, sweep, verdict
from fg_calib.errors import FleetError, InputError
from fg_calib.graph import parameter_specs
from fg_calib.robot import KinematicTree

SUMMARY = "fleet.yaml"


@dataclass(frozen=True)
class Robot:
    name: str  # its folder under DIR
    config: Path


@dataclass(frozen=True)
class Job:
    """What every robot's task shares."""

    staging: Path  # the fleet's staging folder (DIR while it is written)
    report: bool  # write report.html
    check: bool  # the held-out self-check
    command: str | None  # the command line, for each robot's manifest


@dataclass(frozen=True)
class RobotResult:
    name: str
    config: str
    status: str  # ok | failed
    message: str  # why it failed ('' when ok)
    verdict_ok: bool | None  # the verdict has nothing to act on (None: failed)
    verdict: str  # its headline
    held_out_median: float | None  # m, median held-out cross-camera distance (None: no self-check)
    cross_camera_after: float | None  # m, median in-sample cross-camera distance after
    iterations: int | None
    solver_status: str
    time_s: float  # the robot's task: read, solve, self-check, write


@dataclass(frozen=True)
class FleetResult:
    out: Path
    engine: str
    robots: tuple[RobotResult, ...]

    @property
    def failed(self) -> tuple[RobotResult, ...]:
        return tuple(r for r in self.robots if r.status != "ok")


def names(configs: Sequence[Path]) -> list[str]:
    """Each config's robot name: its stem, with its folder's name in front where stems are equal."""
    stems = Counter(p.stem for p in configs)
    out = [p.stem if stems[p.stem] == 1 else f"{p.resolve().parent.name}-{p.stem}" for p in configs]
    seen: dict[str, Path] = {}
    for name, p in zip(out, configs):
        if name in seen:
            raise FleetError(f"{seen[name]} and {p} would both be written to {name}/ (the same file stem and "
                             "folder name): rename one of them", file=p)
        seen[name] = p
    return out


def plan(configs: Sequence[Path], out: Path) -> list[Robot]:
    """The robots, after checking every config and output folder (nothing is read from the bags yet)."""
    if not configs:
        raise FleetError("fleet: give at least one config")
    resolved = [p.resolve() for p in configs]
    for i, p in enumerate(resolved):
        if p in resolved[:i]:
            raise FleetError(f"{configs[i]} is given twice: each robot once", file=configs[i])
    robots = [Robot(n, p) for n, p in zip(names(configs), configs)]
    every: list[Path] = []
    bags_all: list[Path] = []
    for r in robots:
        cfg = config.load(r.config)
        tree = KinematicTree.load(cfg.robot.urdf, cfg.robot.base_frame)
        parameter_specs(cfg, tree)  # parameters that do not fit the robot fail here, before any work
        bags = [p for p, _ in cfg.bag_paths()]
        inputs = [cfg.robot.urdf, *bags, r.config]
        export.check_not_input(out / r.name, inputs, bags)
        every += inputs
        bags_all += bags
    export.check_not_input(out, every, bags_all)
    export.check_replaceable(out)
    return robots


def run_robot(job: Job, robot: Robot) -> RobotResult:
    """One robot, as ``fgcalib run CONFIG --out STAGING/NAME`` does it (a sweep task: it prints nothing).
    Bad data is this robot's failure, not the fleet's: it is returned, not raised."""
    from fg_calib import selfcheck

    start = time.perf_counter()
    token = manifest.COMMAND.set(job.command)
    try:
        cfg = config.load(robot.config)
        run = pipeline.calibrate(pipeline.prepare(cfg))
        if job.check:
            run.self_check = selfcheck.check(run)
            run.target_check = selfcheck.check_targets(run)
        doc = result_folder.write_result(run, job.staging / robot.name, report=job.report)
    except InputError as err:
        return RobotResult(robot.name, str(robot.config), "failed", " ".join(str(err).split()), None, "", None,
                           None, None, "", time.perf_counter() - start)
    finally:
        manifest.COMMAND.reset(token)
    v = verdict.verdict(doc)
    held = (doc.get("self_check") or {}).get("held_out") or {}
    return RobotResult(robot.name, str(robot.config), "ok", "", v.ok, v.headline,
                       float(held["median"]) if "median" in held else None,
                       float(doc["cross_camera"]["after"]["median"]), int(doc["solver"]["iterations"]),
                       str(doc["solver"]["status"]), time.perf_counter() - start)


def run_fleet(configs: Sequence[Path], out: Path, engine: sweep.Engine = sweep.Engine(), report: bool = True,
              check: bool = True, progress: sweep.Progress | None = None) -> FleetResult:
    """Calibrate every robot into ``out/<name>/`` and write ``out/fleet.yaml`` (module doc)."""
    robots = plan(configs, out)
    with export.atomic_dir(out, "fleet") as tmp:
        # inside the staging folder's lifetime: the cluster stops before the folder is removed or committed
        with sweep.session(engine) as pool:
            job = Job(tmp, report, check, manifest.COMMAND.get())
            results = pool.map(run_robot, robots, job, progress, name="robot")
        done = FleetResult(out, engine.describe(len(robots)), tuple(results))
        export.write_yaml(tmp / SUMMARY, summary(done))
    return done


def summary(res: FleetResult) -> dict[str, Any]:
    """fleet.yaml: per robot its status, verdict, held-out error, iterations (lengths in m, times in s)."""
    return {"fleet": len(res.robots), "failed": len(res.failed), "engine": res.engine, "units": "m, s",
            "robots": [asdict(r) for r in res.robots]}


def failure(res: FleetResult) -> FleetError | None:
    """The error the command ends with when robots failed (their results are kept), or None."""
    if not res.failed:
        return None
    first = res.failed[0]
    more = f" (and {len(res.failed) - 1} more)" if len(res.failed) > 1 else ""
    return FleetError(f"{len(res.failed)} of {len(res.robots)} robots failed: {first.name}: {first.message}{more}; "
                      f"the others' results are in {res.out} ({SUMMARY})", file=first.config)
