"""The manifest: the mark of a folder fg_calib wrote, and the list of what it wrote there
(docs/outputs.md, "The manifest").

Every command that writes a folder (run, recalibrate, experiment, simulate, recalibrate --check)
puts ``.fg_calib-manifest.yaml`` into it, naming every file it wrote (paths relative to the folder,
``/``-separated), with the fg_calib version and the command line. A folder may be replaced as a
whole only when everything in it is listed there (:func:`foreign_entry`), so a user's file next to
a result, or a folder that merely holds a file called ``calibration.yaml``, is never deleted.

Results of fg_calib versions before the manifest have none; :func:`legacy_kind` recognises them by
their exact content (see the docs) so that they can still be replaced.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable
from contextvars import ContextVar
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from fg_calib import __version__

NAME = ".fg_calib-manifest.yaml"
FORMAT = 1
# the kinds of folder, by the command that wrote them; a dataset (simulate) is data, never replaced
KINDS = ("run", "recalibrate", "experiment", "check", "simulate", "fleet")
REPLACEABLE = frozenset(KINDS) - {"simulate"}
# the command line being run, recorded in the manifest (set by the CLI; None from the Python API)
COMMAND: ContextVar[str | None] = ContextVar("fg_calib_command", default=None)
# a manifest bigger than this is not one of ours (and is not read)
_MAX_BYTES = 16 << 20

# what fg_calib versions before the manifest wrote into a result folder
LEGACY_RESULT_FILES = frozenset({
    "calibration.yaml", "calibrated.urdf", "objects.csv", "report.html", "check.yaml",
    "cross_camera_per_scene.png", "cross_camera_per_group.png", "estimates.png", "correlation.png",
    "residuals.png", "scene3d.png",
})
LEGACY_EXPERIMENT_NAMES = frozenset({"experiment.yaml", "README.md", "solvers.png", "spread.png", "groups.png",
                                     "perturbation.png", "data", "solvers", "spread", "groups", "perturbation"})


@dataclass(frozen=True)
class Manifest:
    kind: str
    version: str
    command: str | None
    files: frozenset[str]

    def document(self) -> dict[str, Any]:
        return {"fg_calib_manifest": FORMAT, "fg_calib_version": self.version, "kind": self.kind,
                "command": self.command, "files": sorted(self.files)}


def files_in(folder: Path) -> list[str]:
    """Every file (and symlink) under ``folder``, relative, ``/``-separated, sorted; the manifest excluded."""
    out = []
    for root, dirs, files in os.walk(folder):
        rel = Path(root).relative_to(folder)
        # a symlink to a folder is an entry, not something to descend into
        out += [(rel / d).as_posix() for d in dirs if (Path(root) / d).is_symlink()]
        out += [(rel / f).as_posix() for f in files]
    return sorted(p for p in out if p != NAME)


def write(folder: Path, kind: str, files: Iterable[str] | None = None) -> Manifest:
    """Write the manifest of ``folder``: ``files`` (default: everything in it now)."""
    listed = frozenset(files_in(folder) if files is None else files) - {NAME}
    m = Manifest(kind, __version__, COMMAND.get(), listed)
    text = yaml.safe_dump(m.document(), sort_keys=False, default_flow_style=False, width=1000)
    path = Path(folder) / NAME
    tmp = path.with_name(f"{NAME}.tmp-{os.getpid()}")
    tmp.write_text("# written by fg_calib: the files it wrote into this folder (docs/outputs.md)\n" + text,
                   encoding="utf-8")
    os.replace(tmp, path)
    return m


def read(folder: Path) -> Manifest | None:
    """The folder's manifest, or None when it has none or it is not one of ours."""
    path = Path(folder) / NAME
    try:
        if not path.is_file() or path.stat().st_size > _MAX_BYTES:
            return None
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return None
    if (not isinstance(doc, dict) or doc.get("fg_calib_manifest") != FORMAT or doc.get("kind") not in KINDS
            or not isinstance(doc.get("files"), list) or not all(isinstance(f, str) for f in doc["files"])):
        return None
    command = doc.get("command")
    return Manifest(doc["kind"], str(doc.get("fg_calib_version")), command if isinstance(command, str) else None,
                    frozenset(doc["files"]))


def _parents(files: Iterable[str]) -> set[str]:
    return {p.as_posix() for f in files for p in Path(f).parents if p != Path(".")}


def foreign_entry(folder: Path, listed: frozenset[str]) -> str | None:
    """The first entry under ``folder`` that is neither listed nor a folder of listed files (None: none).

    Stops at the first one, without walking a foreign folder (an --out that is someone's home)."""
    dirs = _parents(listed)
    for root, subdirs, files in os.walk(folder):
        rel = Path(root).relative_to(folder)
        for d in sorted(subdirs):
            name = (rel / d).as_posix()
            if (Path(root) / d).is_symlink():
                if name not in listed:
                    return name
            elif name not in dirs:
                return name
        for f in sorted(files):
            name = (rel / f).as_posix()
            if name not in listed and name != NAME:
                return name
    return None


def _first_line(path: Path) -> str:
    try:
        with open(path, "rb") as fh:
            return fh.readline(200).decode("utf-8", "replace")
    except OSError:
        return ""


def _has_line(path: Path, pattern: str) -> bool:
    """Whether the file (if small) has a line matching ``pattern``."""
    try:
        if path.stat().st_size > _MAX_BYTES:
            return False
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return False
    return re.search(pattern, text, re.MULTILINE) is not None


def is_legacy_check(path: Path) -> bool:
    """``check.yaml`` as fg_calib before the manifest wrote it (its first comment line says so)."""
    return re.match(r"# fg_calib \S+ recalibrate --check", _first_line(path)) is not None


def legacy_kind(folder: Path) -> str | None:
    """'run' or 'experiment' for a folder that an fg_calib before the manifest wrote, else None.

    A result: only files of :data:`LEGACY_RESULT_FILES`, with a calibration.yaml that starts with
    fg_calib's comment line and has a top-level ``fg_calib_version``. An experiment: only names of
    :data:`LEGACY_EXPERIMENT_NAMES`, with an experiment.yaml whose first key is ``experiment``."""
    names = {p.name for p in folder.iterdir()}
    cal, exp = folder / "calibration.yaml", folder / "experiment.yaml"
    if (names <= LEGACY_RESULT_FILES and all((folder / n).is_file() and not (folder / n).is_symlink() for n in names)
            and re.match(r"# fg_calib \S+ calibration result", _first_line(cal))
            and _has_line(cal, r"^fg_calib_version: ")):
        return "run"
    if names <= LEGACY_EXPERIMENT_NAMES and exp.is_file() and _has_line(exp, r"\A(#.*\n)*experiment: "):
        return "experiment"
    return None
