"""The output machinery every command shares: hashes of inputs, the checks that an output folder may
be written, YAML and CSV writers, and the atomic folder (docs/outputs.md).

Everything is written into a temporary folder beside ``output.dir`` and renamed into place at the
end, so a failed run leaves the previous result (or nothing) behind, never half a result. What goes
into a run's folder: calibration_file.py (calibration.yaml) and result_folder.py (the rest).
"""

from __future__ import annotations

import csv
import hashlib
import io
import os
import shutil
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fg_calib.errors import OutputError


def sha256_path(path: Path) -> str:
    """Hash of a file, or of every file in a directory (names and contents, sorted)."""
    h = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for f in files:
        if path.is_dir():
            h.update(str(f.relative_to(path)).encode())
        with open(f, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()


def check_not_input(out_dir: Path, inputs: list[Path]) -> None:
    out = out_dir.resolve()
    for p in inputs:
        rp = p.resolve()
        if rp == out or out in rp.parents:
            raise OutputError(f"the output folder {out_dir} (output.dir or --out) contains the input {p}: "
                              "writing the result there would overwrite it; choose another folder")


# files that mark a folder as an earlier fg_calib result (run/recalibrate, experiment, recalibrate --check)
RESULT_MARKERS = ("calibration.yaml", "experiment.yaml", "check.yaml")


def check_replaceable(target: Path) -> None:
    """``target`` may be replaced wholesale only if it is absent, an empty folder or an earlier result."""
    target = Path(target)
    if not target.exists():
        return
    if not target.is_dir():
        raise OutputError(f"the output folder {target} is an existing file: give a new folder, an empty one "
                          "or an earlier result folder")
    entries = sorted(p.name for p in target.iterdir())
    if entries and not any(m in entries for m in RESULT_MARKERS):
        raise OutputError(f"the output folder {target} already holds files that are not an fg_calib result "
                          f"(e.g. {entries[0]!r}) and would be replaced as a whole: give a new folder, an empty "
                          "one or an earlier result folder")


@contextmanager
def atomic_dir(target: Path) -> Iterator[Path]:
    """Yield a temp folder; on success it replaces ``target`` (the old result is removed last).

    ``target`` must be absent, an empty folder or an earlier result (:func:`check_replaceable`)."""
    target = Path(target)
    check_replaceable(target)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
        os.chmod(tmp, 0o755)  # mkdtemp makes it private; a result folder is as readable as `fgcalib simulate`'s
    except OSError as err:
        raise OutputError(f"cannot create the output folder {target}: {err.strerror}") from err
    try:
        yield tmp
        old = None
        if target.exists():
            old = target.with_name(f".{target.name}.old-{os.getpid()}")
            target.rename(old)
        tmp.rename(target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _plain(x: Any) -> Any:
    """numpy -> builtin types for YAML."""
    if isinstance(x, Mapping):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, Path):
        return str(x)
    return x


def write_yaml(path: Path, data: Mapping[str, Any], header: str = "") -> None:
    text = yaml.safe_dump(_plain(data), sort_keys=False, default_flow_style=None, width=120)
    path.write_text(header + text, encoding="utf-8")


def write_csv(path: Path, header: list[str], rows: list[list[Any]]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([f"{v:.9g}" if isinstance(v, float) else v for v in r])
    path.write_text(buf.getvalue(), encoding="utf-8")
