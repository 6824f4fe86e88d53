"""Output folders (issue 11, "Data loss and output safety" and "The contract"): only folders fg_calib
wrote (its manifest) are replaced, never an input or what is inside one, a symlinked --out is
replaced through the link, staging folders of killed runs are cleaned, failed writes are one
`error:` line, and argparse misuse is one `error:` line too."""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from fg_calib import cli, export, manifest
from fg_calib.bags import BagWriter
from fg_calib.cli import main
from fg_calib.errors import ConfigError, OutputError

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "configs" / "demo.yaml"


def demo_config(tmp_path: Path, out: Path | None = None, bags: list[str] | None = None) -> Path:
    """The demo config on three of its bags (fast), absolute paths, output.dir ``out``."""
    data = yaml.safe_load(DEMO.read_text())
    data["robot"]["urdf"] = str((DEMO.parent / data["robot"]["urdf"]).resolve())
    data["bags"] = [{"path": p} for p in bags] if bags else [
        {"path": str((ROOT / "data/demo/sim/scenes/scene_00[0-2].bag").resolve())}]
    data["output"] = {"dir": str(out or tmp_path / "out")}
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return lines[0]


def no_staging(folder: Path) -> None:
    left = [p.name for p in folder.iterdir() if ".tmp-" in p.name or ".old-" in p.name]
    assert not left, left


@pytest.fixture(scope="module")
def result(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished result folder (no report: fast), to copy."""
    tmp = tmp_path_factory.mktemp("result")
    assert main(["run", str(demo_config(tmp)), "--quiet", "--no-report"]) == 0
    return tmp / "out"


# -- the manifest ----------------------------------------------------------------------------------

def test_result_has_a_manifest_listing_every_file(result):
    m = manifest.read(result)
    assert m is not None and m.kind == "run" and m.version
    assert m.command is not None and m.command.startswith("fgcalib run ")
    assert m.files == {p.name for p in result.iterdir()} - {manifest.NAME}
    assert {"calibration.yaml", "calibrated.urdf", "objects.csv"} <= m.files


def test_camera_drivers_calibration_yaml_is_not_a_result(tmp_path, capsys):
    """The issue's repro: o9 holds a camera driver's calibration.yaml and the user's notes.md."""
    o9 = tmp_path / "o9"
    o9.mkdir()
    (o9 / "calibration.yaml").write_text("image_width: 1280\ncamera_name: zed2\n")
    (o9 / "notes.md").write_text("n\n")
    assert main(["run", str(demo_config(tmp_path)), "--quiet", "--out", str(o9)]) == 2
    line = error_line(capsys)
    assert "o9" in line and "'notes.md'" in line and "not an fg_calib result" in line
    assert sorted(p.name for p in o9.iterdir()) == ["calibration.yaml", "notes.md"]
    assert (o9 / "notes.md").read_text() == "n\n"
    # the camera file alone is not a result either
    (o9 / "notes.md").unlink()
    with pytest.raises(OutputError, match="'calibration.yaml'"):
        export.check_replaceable(o9)


def test_user_file_in_a_result_folder_is_never_deleted(tmp_path, capsys, result):
    out = tmp_path / "out"
    shutil.copytree(result, out)
    export.check_replaceable(out)  # an earlier result: replaceable
    (out / "notes.md").write_text("mine")
    assert main(["run", str(demo_config(tmp_path, out)), "--quiet", "--no-report"]) == 2
    line = error_line(capsys)
    assert "'notes.md'" in line and "fg_calib did not write" in line
    assert (out / "notes.md").read_text() == "mine"
    (out / "notes.md").unlink()
    (out / "sub").mkdir()
    with pytest.raises(OutputError, match="'sub'"):
        export.check_replaceable(out)


def test_earlier_result_is_replaced(tmp_path, result):
    out = tmp_path / "out"
    shutil.copytree(result, out)
    (out / "objects.csv").write_text("stale")
    assert main(["run", str(demo_config(tmp_path, out)), "--quiet", "--no-report"]) == 0
    assert (out / "objects.csv").read_text().startswith("scene,")
    no_staging(tmp_path)


def test_result_of_an_older_version_without_manifest(tmp_path, result):
    """A folder of exactly an older fg_calib's result files (calibration.yaml with its header and
    fg_calib_version) is replaceable; one more file, or a changed header, is not."""
    old = tmp_path / "old"
    shutil.copytree(result, old)
    (old / manifest.NAME).unlink()
    for newer in old.glob("static_tf.*"):  # the versions before the manifest did not write these
        newer.unlink()
    assert manifest.legacy_kind(old) == "run"
    export.check_replaceable(old)
    (old / "notes.md").write_text("x")
    with pytest.raises(OutputError, match="'notes.md'"):
        export.check_replaceable(old)
    (old / "notes.md").unlink()
    text = (old / "calibration.yaml").read_text()
    (old / "calibration.yaml").write_text(text.replace("fg_calib_version:", "version:"))
    with pytest.raises(OutputError, match="not an fg_calib result"):
        export.check_replaceable(old)
    exp = tmp_path / "exp"
    exp.mkdir()
    (exp / "experiment.yaml").write_text("experiment: groups\nrows: []\n")
    (exp / "README.md").write_text("# x\n")
    assert manifest.legacy_kind(exp) == "experiment"


def test_a_dataset_is_never_replaced_by_a_result(tmp_path):
    data = tmp_path / "sim"
    data.mkdir()
    (data / "truth.yaml").write_text("seed: 1\n")
    manifest.write(data, "simulate")
    with pytest.raises(OutputError, match="dataset written by 'fgcalib simulate'"):
        export.check_replaceable(data)


def test_damaged_manifest_is_not_ours(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "a.txt").write_text("x")
    (out / manifest.NAME).write_text("files: [a.txt]\n")  # no format key: not written by fg_calib
    with pytest.raises(OutputError, match="not an fg_calib result"):
        export.check_replaceable(out)


# -- inputs -----------------------------------------------------------------------------------------

def test_output_inside_an_input_bag_folder(tmp_path, capsys):
    bag = tmp_path / "bag2"
    with BagWriter(bag, "sqlite3"):
        pass
    before = sorted(p.name for p in bag.iterdir())
    cfg = demo_config(tmp_path, bag / "out", bags=[str(bag)])
    assert main(["run", str(cfg), "--quiet"]) == 2
    line = error_line(capsys)
    assert "is inside the input" in line and str(bag) in line
    assert sorted(p.name for p in bag.iterdir()) == before
    # and the other ways round, as before
    with pytest.raises(OutputError, match="contains the input"):
        export.check_not_input(tmp_path, [bag], [bag])
    with pytest.raises(OutputError, match="contains the input"):
        export.check_not_input(bag, [bag], [bag])
    export.check_not_input(tmp_path / "elsewhere", [bag], [bag])


# -- symlinks and staging folders -------------------------------------------------------------------

def test_symlinked_out_replaces_its_target(tmp_path, result):
    real = tmp_path / "real"
    shutil.copytree(result, real)
    (real / "objects.csv").write_text("stale")
    link = tmp_path / "link"
    link.symlink_to(real)
    assert main(["run", str(demo_config(tmp_path, link)), "--quiet", "--no-report"]) == 0
    assert link.is_symlink() and link.resolve() == real.resolve()
    assert (real / "objects.csv").read_text().startswith("scene,")
    assert manifest.read(real) is not None
    no_staging(tmp_path)


def dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_stale_staging_folders_of_dead_processes_are_cleaned(tmp_path):
    target = tmp_path / "out"
    dead, host = dead_pid(), os.uname().nodename
    stale = tmp_path / f".out.tmp-{dead}-abc"
    stale.mkdir()
    (stale / export.STAGING_MARK).write_text(f"pid: {dead}\nhost: {host}\n")
    (stale / "calibration.yaml").write_text("half")
    live = tmp_path / f".out.tmp-{os.getpid()}-def"  # a live process's: left alone
    live.mkdir()
    (live / export.STAGING_MARK).write_text(f"pid: {os.getpid()}\nhost: {host}\n")
    unmarked = tmp_path / f".out.tmp-{dead}-ghi"  # not fg_calib's: left alone
    unmarked.mkdir()
    other_host = tmp_path / f".out.tmp-{dead}-jkl"
    other_host.mkdir()
    (other_host / export.STAGING_MARK).write_text(f"pid: {dead}\nhost: not-{host}\n")
    # an earlier result moved aside by a process killed before it renamed the new one in: put back
    aside = tmp_path / f".out.old-{dead}"
    aside.mkdir()
    (aside / "calibration.yaml").write_text("earlier")
    manifest.write(aside, "run")
    assert sorted(export.clean_stale(target)) == sorted([stale, aside])
    assert not stale.exists() and live.exists() and unmarked.exists() and other_host.exists()
    assert (target / "calibration.yaml").read_text() == "earlier" and not aside.exists()


def test_staging_folder_is_named_and_marked_with_the_pid(tmp_path):
    with export.atomic_dir(tmp_path / "out") as tmp:
        assert tmp.name.startswith(f".out.tmp-{os.getpid()}-")
        assert f"pid: {os.getpid()}" in (tmp / export.STAGING_MARK).read_text()
        (tmp / "a.txt").write_text("a")
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [manifest.NAME, "a.txt"]
    assert manifest.read(tmp_path / "out").files == {"a.txt"}  # type: ignore[union-attr]


# -- failed writes ----------------------------------------------------------------------------------

def test_disk_full_while_writing_is_one_error(tmp_path, monkeypatch):
    def full(*args: object, **kwargs: object) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    with (pytest.raises(OutputError, match=r"cannot write the output folder .*out: No space left on device"),
          export.atomic_dir(tmp_path / "out") as tmp):
        monkeypatch.setattr(Path, "write_text", full)
        (tmp / "a.txt").write_text("a")
    monkeypatch.undo()
    assert list(tmp_path.iterdir()) == []


def mounted(folder: Path, options: str) -> bool:
    folder.mkdir(exist_ok=True)
    if not hasattr(os, "geteuid") or os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(folder)], capture_output=True)
    return done.returncode == 0


@pytest.mark.parametrize("options, reason", [("size=200k", "No space left on device"),
                                             ("ro,size=1m", "Read-only file system")])
def test_full_or_read_only_disk(tmp_path, capsys, options, reason):
    disk = tmp_path / "disk"
    if not mounted(disk, options):
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        assert main(["run", str(demo_config(tmp_path, disk / "out")), "--quiet"]) == 2
        line = error_line(capsys)
        assert str(disk / "out") in line and reason in line
        assert list(disk.iterdir()) == []
    finally:
        subprocess.run(["umount", str(disk)], check=False)


def test_immutable_folder(tmp_path, capsys, result):
    """chattr +i: neither a new folder inside nor replacing the result itself is possible."""
    res = tmp_path / "res"
    shutil.copytree(result, res)
    if shutil.which("chattr") is None or subprocess.run(["chattr", "+i", str(res)], capture_output=True).returncode:
        pytest.skip("chattr +i is not possible here")
    try:
        cfg = str(demo_config(tmp_path))
        for out in (res, res / "sub"):
            assert main(["run", cfg, "--quiet", "--no-report", "--out", str(out)]) == 2
            line = error_line(capsys)
            assert str(out) in line and "Operation not permitted" in line
        assert manifest.read(res) is not None
        no_staging(tmp_path)
    finally:
        subprocess.run(["chattr", "-i", str(res)], check=False)


# -- recalibrate --check --out ----------------------------------------------------------------------

def test_check_yaml_of_the_user_is_not_overwritten(tmp_path, capsys, result):
    cfg = demo_config(tmp_path)
    mine = tmp_path / "k"
    mine.mkdir()
    (mine / "check.yaml").write_text("my own\n")
    args = ["recalibrate", str(cfg), "--from", str(result), "--check", "--quiet"]
    assert main([*args, "--out", str(mine)]) == 2
    assert "check.yaml was not written by fg_calib" in error_line(capsys)
    assert (mine / "check.yaml").read_text() == "my own\n" and sorted(os.listdir(mine)) == ["check.yaml"]
    # a new folder: check.yaml and the manifest; again: ours, replaced
    ours = tmp_path / "ours"
    assert main([*args, "--out", str(ours)]) == 0
    assert main([*args, "--out", str(ours)]) == 0
    assert manifest.read(ours).files == {"check.yaml"}  # type: ignore[union-attr]
    # into a result folder: the manifest gains check.yaml, so the folder stays replaceable
    res = tmp_path / "res"
    shutil.copytree(result, res)
    assert main([*args, "--out", str(res)]) == 0
    m = manifest.read(res)
    assert m is not None and m.kind == "run" and "check.yaml" in m.files and "calibration.yaml" in m.files
    export.check_replaceable(res)
    # beside a user's other file: written, listed, and that folder is still not replaceable
    (mine / "check.yaml").rename(mine / "notes.yaml")
    assert main([*args, "--out", str(mine)]) == 0
    assert (mine / "notes.yaml").read_text() == "my own\n"
    with pytest.raises(OutputError, match="'notes.yaml'"):
        export.check_replaceable(mine)
    capsys.readouterr()
    no_staging(mine)


# -- the contract: error lines --------------------------------------------------------------------

@pytest.mark.parametrize("argv, needle", [
    ([], "required: command"),
    (["run", "c.yaml", "--bogus"], "unrecognized arguments: --bogus"),
    (["experiment", "nope", "c.yaml", "--out", "x"], "invalid choice: 'nope'"),
    (["run"], "fgcalib run: the following arguments are required: config"),
    (["recalibrate", "c.yaml"], "--from"),
])
def test_argparse_misuse_is_one_error_line(capsys, argv, needle):
    with pytest.raises(SystemExit) as done:
        main(argv)
    assert done.value.code == 2
    line = error_line(capsys)
    assert needle in line and "usage:" not in line


def test_help_still_shows_usage(capsys):
    with pytest.raises(SystemExit) as done:
        main(["run", "--help"])
    assert done.value.code == 0 and capsys.readouterr().out.startswith("usage: fgcalib run")


def test_long_error_line_is_cut(tmp_path, capsys, monkeypatch):
    def huge(args: object) -> int:
        raise ConfigError("x.yaml: bad value " + "lol" * 100_000)

    monkeypatch.setattr(cli, "cmd_run", huge)
    assert main(["run", "x.yaml"]) == 2
    line = error_line(capsys)
    assert len(line) < cli.MAX_ERROR_CHARS + 100
    assert line.startswith("error: x.yaml: bad value lol") and line.endswith(
        f"… ({len('x.yaml: bad value ') + 300_000 - cli.MAX_ERROR_CHARS} characters cut)")
    assert cli.one_line("a \n b") == "a b"


def test_an_unmarked_staging_folder_of_a_dead_process_is_removed_only_when_empty(tmp_path):
    """A kill between mkdtemp and writing the staging mark leaves an empty, unmarked folder: nothing in
    it can be lost, so the next run removes it; an unmarked folder with files is not ours to delete."""
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    pid = int(dead.stdout)
    empty = tmp_path / f".out.tmp-{pid}-abcdefgh"
    empty.mkdir()
    full = tmp_path / f".out.tmp-{pid}-ijklmnop"
    full.mkdir()
    (full / "notes.md").write_text("mine\n")
    fresh = tmp_path / f".out.tmp-{pid}-qrstuvwx"  # maybe another host's, microseconds from its mark
    fresh.mkdir()
    old = time.time() - 2 * export.UNMARKED_GRACE
    for p in (empty, full):
        os.utime(p, (old, old))
    assert export.clean_stale(tmp_path / "out") == [empty]
    assert fresh.exists()
    assert not empty.exists() and (full / "notes.md").read_text() == "mine\n"
