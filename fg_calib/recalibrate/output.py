"""Recalibrate's option checks that need no data, and writing its result (result_folder.write_result)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fg_calib import result_folder
from fg_calib.recalibrate.session import RecalibrationError, Session
from fg_calib.results import RunResult


def check_options(free: Sequence[str], keep_covariance: bool, out_dir: Path, parent_dir: Path) -> None:
    """Option errors that need no data (so they are reported before any bag is read)."""
    if not free and not keep_covariance:
        raise RecalibrationError("--free: name the joint(s) whose parameters may have changed, e.g. "
                                 "--free chest_camera_joint (or use --keep-covariance or --check)")
    check_out_dir(out_dir, parent_dir)


def check_out_dir(out_dir: Path, parent_dir: Path) -> None:
    """The output folder must not replace the earlier result, an input of the recalibration."""
    parent, out = Path(parent_dir).resolve(), Path(out_dir).resolve()
    if out == parent or out in parent.parents:
        raise RecalibrationError(f"the output folder {out_dir} would replace the earlier result {parent_dir} "
                                 "(an input of this run): give another folder with --out")


def write(run: RunResult, session: Session, out_dir: Path, report: bool = True) -> dict[str, Any]:
    """Write the result folder; returns the calibration.yaml document it wrote."""
    check_out_dir(out_dir, session.parent.dir)
    return result_folder.write_result(run, out_dir, report=report)
