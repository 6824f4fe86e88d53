"""The output machinery every command shares: hashes of inputs, the checks that an output folder may
be written, YAML and CSV writers, and the atomic folder (docs/outputs.md).

Everything is written into a staging folder beside ``output.dir`` (named and marked with the process,
so that one left by a killed process is removed by the next run) and renamed into place at the end
with its manifest (manifest.py), so a failed or interrupted run leaves the previous result (or
nothing) behind, never half a result, and only folders fg_calib wrote are ever replaced. What goes
into a run's folder: calibration_file.py (calibration.yaml) and result_folder.py (the rest).
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import os
import re
import shutil
import socket
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fg_calib import interrupts, manifest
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


def check_not_input(out_dir: Path, inputs: Sequence[Path], folders: Sequence[Path] = ()) -> None:
    """The output folder may neither be an input (``inputs``: every file or folder read), nor contain one,
    nor lie inside an input folder (``folders``: the bags; a ROS2 bag is a folder): writing there would
    replace or change what the run reads."""
    out = Path(os.path.realpath(out_dir))
    for p in inputs:
        rp = Path(os.path.realpath(p))
        if rp == out or out in rp.parents:
            raise OutputError(f"the output folder {out_dir} (output.dir or --out) contains the input {p}: "
                              "writing the result there would overwrite it; choose another folder")
        if p in folders and rp in out.parents:
            raise OutputError(f"the output folder {out_dir} (output.dir or --out) is inside the input {p}: "
                              "writing the result there would change the input; choose a folder outside it")


def resolve_target(target: Path) -> Path:
    """The folder to write for ``target``: a symlink's target (the link stays a link and its target is
    replaced), else ``target`` itself."""
    target = Path(target)
    return Path(os.path.realpath(target)) if target.is_symlink() else target


def check_replaceable(target: Path) -> None:
    """``target`` may be replaced wholesale only if it is absent, an empty folder or an earlier result: a
    folder whose manifest (manifest.py) lists everything in it, or a result of an fg_calib before the
    manifest (manifest.legacy_kind)."""
    shown, target = Path(target), resolve_target(Path(target))
    if not target.exists():
        return
    if not target.is_dir():
        raise OutputError(f"the output folder {shown} is an existing file: give a new folder, an empty one "
                          "or an earlier result folder")
    try:
        entries = sorted(p.name for p in target.iterdir())
        if not entries:
            return
        found = manifest.read(target)
        if found is None:
            if manifest.legacy_kind(target) is not None:
                return
            known = manifest.LEGACY_RESULT_FILES | manifest.LEGACY_EXPERIMENT_NAMES
            example = next((e for e in entries if e not in known), entries[0])
            raise OutputError(f"the output folder {shown} already holds files that are not an fg_calib result "
                              f"(e.g. {example!r}; it has no {manifest.NAME}) and would be replaced as a whole: "
                              "give a new folder, an empty one or an earlier result folder")
        if found.kind not in manifest.REPLACEABLE:
            raise OutputError(f"the output folder {shown} holds a dataset written by 'fgcalib {found.kind}' (its "
                              "bags are data, never replaced by a result): give another folder")
        foreign = manifest.foreign_entry(target, found.files)
    except OSError as err:
        raise OutputError(f"cannot read the output folder {shown}: {os_reason(err)}") from err
    if foreign is not None:
        raise OutputError(f"the output folder {shown} holds {foreign!r}, which fg_calib did not write (it is not in "
                          f"{manifest.NAME}), and would be replaced as a whole: move it away, or give a new "
                          "folder, an empty one or an earlier result folder")


def check_empty(target: Path) -> None:
    """``target`` must be absent or an empty folder (a folder that is never replaced, e.g. a dataset)."""
    target = resolve_target(target)
    if target.exists() and (not target.is_dir() or any(target.iterdir())):
        raise OutputError(f"the output folder {target} already exists and is not empty: outputs of this kind "
                          "are never overwritten; choose another folder or delete it")


def os_reason(err: OSError) -> str:
    """The OS's reason for a failed file operation, e.g. 'No space left on device'."""
    return err.strerror or str(err)


# -- staging folders -----------------------------------------------------------------------------

UNMARKED_GRACE = 60.0  # s: an empty unmarked staging folder older than this is a killed run's
STAGING_MARK = ".fg_calib-staging"  # inside a staging folder: the process and host that own it


def alive(pid: int) -> bool:
    """Whether process ``pid`` (of this host) is running."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True  # someone else's process (or a pid we cannot probe): not ours to clean up
    return True


def _owner(staging: Path) -> int | None:
    """The pid that made ``staging`` on this host, or None when it is not an fg_calib staging folder of
    this host."""
    try:
        fields = dict(line.split(": ", 1) for line in (staging / STAGING_MARK).read_text(encoding="utf-8")
                      .splitlines() if ": " in line)
        return int(fields["pid"]) if fields.get("host") == socket.gethostname() else None
    except (OSError, ValueError, KeyError, UnicodeDecodeError):
        return None


def clean_stale(target: Path) -> list[Path]:
    """Remove the staging folders beside ``target`` that processes now dead left (killed with SIGKILL,
    a power cut); a moved-aside earlier result whose process died is put back if ``target`` is gone.
    Returns what was removed or restored. Folders of live processes and other hosts are left alone."""
    target = Path(target)
    done: list[Path] = []
    try:
        beside = list(target.parent.iterdir()) if target.parent.is_dir() else []
    except OSError:
        return done
    tmp_re = re.compile(rf"\.{re.escape(target.name)}\.tmp-(\d+)-")
    old_re = re.compile(rf"\.{re.escape(target.name)}\.old-(\d+)$")
    for p in beside:
        if p.is_symlink() or not p.is_dir():
            continue
        if (m := tmp_re.match(p.name)) and not alive(int(m[1])):
            if _owner(p) == int(m[1]):
                with interrupts.shielded():
                    shutil.rmtree(p, ignore_errors=True)
                done.append(p)
            elif _empty(p) and _age(p) > UNMARKED_GRACE:
                # killed between mkdtemp and writing the mark: nothing in it to lose (a fresh one may be
                # another host's process on a shared disk, microseconds from writing its mark)
                with contextlib.suppress(OSError):
                    p.rmdir()
                    done.append(p)
        elif ((m := old_re.match(p.name)) and int(m[1]) != os.getpid() and not alive(int(m[1]))
              and (manifest.read(p) is not None or manifest.legacy_kind(p) is not None)):
            with interrupts.shielded():
                if not target.exists() and not target.is_symlink():
                    p.rename(target)
                else:
                    shutil.rmtree(p, ignore_errors=True)
            done.append(p)
    return done


def _age(folder: Path) -> float:
    try:
        return time.time() - folder.stat().st_mtime
    except OSError:
        return 0.0


def _empty(folder: Path) -> bool:
    try:
        return next(folder.iterdir(), None) is None
    except OSError:
        return False


def _make_staging(target: Path) -> Path:
    """A new staging folder beside ``target``, named and marked with this process (clean_stale)."""
    target.parent.mkdir(parents=True, exist_ok=True)
    clean_stale(target)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-{os.getpid()}-", dir=target.parent))
    try:
        os.chmod(tmp, 0o755)  # mkdtemp makes it private; a result folder is as readable as `fgcalib simulate`'s
        (tmp / STAGING_MARK).write_text(f"pid: {os.getpid()}\nhost: {socket.gethostname()}\n", encoding="utf-8")
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return tmp


def _ours(err: OSError, *folders: Path) -> bool:
    """Whether a failed file operation was on the output (no file name: a write to an open file)."""
    names = [n for n in (err.filename, getattr(err, "filename2", None)) if n is not None]
    if not names:
        return True
    for name in names:
        p = Path(os.path.realpath(os.fsdecode(name)))
        if any(p == Path(os.path.realpath(f)) or Path(os.path.realpath(f)) in p.parents for f in folders):
            return True
    return False


def _commit(tmp: Path, target: Path, replace: bool) -> None:
    """Rename ``tmp`` to ``target``; an earlier result is moved aside first and deleted last."""
    old = None
    if target.exists():
        if replace:
            old = target.with_name(f".{target.name}.old-{os.getpid()}")
            target.rename(old)
        else:
            target.rmdir()  # empty (checked): a dataset folder is never replaced
    try:
        tmp.rename(target)
    except BaseException:
        if old is not None:
            old.rename(target)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


@contextmanager
def atomic_dir(target: Path, kind: str = "run", replace: bool = True) -> Iterator[Path]:
    """Yield a staging folder; on success its manifest is written and it replaces ``target``.

    ``target`` must be absent, an empty folder or (``replace``) an earlier result (:func:`check_replaceable`);
    a symlink's target is written (the link stays). ``kind``: the manifest's (manifest.KINDS). Any
    failure or interrupt removes the staging folder and leaves ``target`` as it was; a failed write
    (read-only folder, disk full) is an OutputError naming the folder and the OS's reason."""
    shown, target = Path(target), resolve_target(Path(target))
    check = check_replaceable if replace else check_empty
    check(shown)
    tmp: Path | None = None
    try:
        with interrupts.shielded():  # an interrupt between mkdtemp and `tmp = ` would leave it behind
            tmp = _make_staging(target)
        yield tmp
        interrupts.raise_pending()  # an interrupt a library swallowed: no result from an interrupted run
        (tmp / STAGING_MARK).unlink()
        manifest.write(tmp, kind)
        check(shown)  # the folder may have changed during the run
        with interrupts.shielded():
            _commit(tmp, target, replace)
    except OSError as err:
        if tmp is None:
            raise OutputError(f"cannot create the output folder {shown}: {os_reason(err)}") from err
        with interrupts.shielded():
            shutil.rmtree(tmp, ignore_errors=True)
        if not _ours(err, tmp, target):
            raise
        where = err.filename and not any(_under(err.filename, f) for f in (tmp, target))
        raise OutputError(f"cannot write the output folder {shown}: {os_reason(err)}"
                          + (f" ({err.filename})" if where else "")) from err
    except BaseException:
        if tmp is not None:
            with interrupts.shielded():
                shutil.rmtree(tmp, ignore_errors=True)
        raise


def _under(name: str | bytes, folder: Path) -> bool:
    p, f = Path(os.path.realpath(os.fsdecode(name))), Path(os.path.realpath(folder))
    return p == f or f in p.parents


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
