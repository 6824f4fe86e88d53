"""The folder a run writes (docs/outputs.md): calibration.yaml, calibrated.urdf, the camera mounts as
static transforms (ros_outputs), objects.csv and the report, atomically (export.atomic_dir).

After report.py in the stage order because it calls it; calibration.yaml's layout is
calibration_file.py's, the generic machinery export.py's.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from fg_calib import __version__, analysis, calibration_file, export, pngplot, report_png, ros_outputs
from fg_calib.report import write_report
from fg_calib.results import RunResult
from fg_calib.robot import KinematicTree


def object_rows(run: RunResult) -> list[list[Any]]:
    """objects.csv: per landmark its scene, index, label, position, sigma and views per camera."""
    prep = run.prepared
    sigmas = analysis.landmark_sigmas(run.problem, run.solution.values)
    positions = run.problem.landmark_positions(run.solution.values)
    rows = []
    for lm, p, sigma in zip(prep.assoc.landmarks, positions, sigmas):
        counts = [sum(1 for v in lm.views if prep.data.views[v].camera == c) for c in range(len(prep.data.cameras))]
        rows.append([prep.data.scenes[lm.scene].index, lm.index, lm.label, *map(float, p), float(sigma), *counts])
    return rows


def write_result(run: RunResult, out_dir: Path, report: bool = True,
                 status: Callable[[str], None] | None = None,
                 renderer: pngplot.Renderer | None = None) -> dict[str, Any]:
    """Write the result folder; returns the calibration.yaml document it wrote (for the terminal summary,
    so that the inputs are hashed once). ``status(text)`` names the file being written; ``renderer`` is
    the PNG worker the caller started early (report_png), else the PNGs are drawn here."""
    say = status or (lambda _text: None)
    cfg = run.prepared.cfg
    bags = [p for p, _ in cfg.bag_paths()]
    export.check_not_input(out_dir, [cfg.robot.urdf, *bags] + ([cfg.source] if cfg.source else []), bags)
    say("writing calibration.yaml")
    doc = calibration_file.document(run)
    with export.atomic_dir(out_dir, "run" if run.recalibration is None else "recalibrate") as tmp:
        calibration_file.write(tmp, doc)
        say("writing calibrated.urdf")
        hold = run.recalibration.hold if run.recalibration is not None else None
        specs = hold.specs if hold is not None else run.prepared.specs  # hold mode: the held ones too
        free = {s.joint: s.free for s in specs if s.kind == "origin"}
        urdf = run.prepared.tree.calibrated_urdf(
            run.offsets, f" calibrated by fg_calib {__version__} from {cfg.source or 'config'}; "
                         "angle offsets are baked into the joint origins ", free)
        (tmp / "calibrated.urdf").write_bytes(urdf)
        # the mounts as calibrated.urdf says them (its text read back), not as the solver's numbers
        calibrated = KinematicTree.from_text(urdf, out_dir / "calibrated.urdf", run.prepared.tree.base_frame)
        ros_outputs.write_static_tf(tmp, calibrated, run.offsets.origin, str(cfg.source or "config"))
        cams = [c.name for c in run.prepared.data.cameras]
        say("writing objects.csv")
        export.write_csv(tmp / "objects.csv",
                         ["scene", "landmark", "label", "x", "y", "z", "sigma"] + [f"views_{c}" for c in cams],
                         object_rows(run))
        if report:
            say("writing report.html")
            write_report(run, doc, tmp)
            say("writing the PNG figures")
            pngs = renderer or pngplot.Renderer(processes=0)
            for name, png in pngs.finish(report_png.late(run, doc, pngs.done)).items():
                (tmp / name).write_bytes(png)
        say(f"moving the result into {out_dir}")
    return doc
