"""The hostile sweep of issue 11: bad inputs, careless output folders and absurd requests through the CLI.

Each case runs ``fgcalib`` as a subprocess on a fresh copy of data/demo/sim (and, where it needs
one, of an earlier result), with a timeout, and this prints per case: the exit code (or "timeout",
or "not built" when the case itself could not be set up), how many lines stderr had and its first
one, whether every input file's sha256 is unchanged, whether a staging folder (``.*.tmp-*``,
``.*.old-*``) is left anywhere in the case's folder, whether a planted user file (notes.md, a
camera driver's calibration.yaml, a user's check.yaml) was deleted or changed, and whether
anything was written into an input folder. Then the totals. It asserts nothing: it is the list of
what a hostile user sees (the test suite holds the assertions).

    python bench/hostile.py [--jobs 2] [--timeout 120] [--keep DIR] [CASE ...]
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fg_calib.bags import BagWriter, DetectionArray, JointState, TfEdge, read_bag  # noqa: E402

DEMO = ROOT / "data" / "demo" / "sim"
SCENARIO = ROOT / "data" / "demo" / "scenario.yaml"
TOPICS = ("/yolo_chest_detection", "/yolo_arm_detection")
TIMEOUT = 120.0  # s per subprocess
FIFO_TIMEOUT = 20.0  # s: a FIFO read blocks forever, the case should not cost two minutes
STAGING = re.compile(r"^\..+\.(tmp|old)-")
FIRST_LINE = 160  # characters of stderr's first line shown


@dataclass(frozen=True)
class Prepared:
    """A built case: the fgcalib arguments, run in ``cwd``; ``outputs`` are not inputs (not hashed)."""

    argv: tuple[str, ...]
    cwd: Path
    outputs: tuple[Path, ...] = ()
    planted: tuple[Path, ...] = ()  # user files that must survive the run unchanged
    input_dirs: tuple[Path, ...] = ()  # folders of inputs that nothing may be written into
    timeout: float | None = None  # s; None: the sweep's
    note: Callable[[], str] | None = None  # a case's own check after the run


@dataclass(frozen=True)
class Base:
    """Shared by the cases: an earlier result of the demo (copied into a case that needs one)."""

    result: Path | None
    why: str = ""


@dataclass(frozen=True)
class Case:
    name: str
    build: Callable[[Path, Base], Prepared]


@dataclass
class Outcome:
    name: str
    command: str = ""
    code: str = "not built"  # the exit code, "timeout", or "not built"
    err_lines: int = 0
    first: str = ""
    inputs_unchanged: bool = True
    staging: list[str] = field(default_factory=list)
    lost: list[str] = field(default_factory=list)
    into_input: list[str] = field(default_factory=list)
    note: str = ""
    seconds: float = 0.0


# -- files -------------------------------------------------------------------------------------

def walk(top: Path) -> Iterable[Path]:
    """Every path under ``top`` without following symlinks (a case may plant a symlink loop)."""
    for folder, dirs, files in os.walk(top, followlinks=False):
        for name in dirs + files:
            yield Path(folder) / name


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def regular(path: Path) -> bool:
    try:
        return stat.S_ISREG(os.lstat(path).st_mode)
    except OSError:
        return False


def hashes(top: Path, skip: tuple[Path, ...]) -> dict[Path, str]:
    """sha256 of every regular file under ``top`` outside the ``skip`` folders and files."""
    skipped = [s.absolute() for s in skip]
    out = {}
    for p in walk(top):
        if regular(p) and not any(p == s or s in p.parents for s in skipped):
            out[p] = sha256(p)
    return out


def edit_yaml(path: Path, edit: Callable[[Any], Any]) -> None:
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    data = edit(data) or data
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")


def one_bag(d: Path, name: str = "scene_000.bag") -> None:
    """The case's config reads one bag only (a rewritten one costs less than eleven)."""
    edit_yaml(d / "config.yaml", lambda c: c.update(bags=[{"path": f"scenes/{name}"}]))


def rewrite_bag(path: Path, joints: Callable[[np.ndarray], np.ndarray] | None = None,
                detections: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
    """Rewrite a demo bag in place with its joint positions and/or detection positions changed."""
    tmp = path.with_name("rewritten.bag")
    with BagWriter(tmp, "ros1") as w:
        for r in read_bag(path, joint_topic="/joint_states", tf=True, detection_topics=TOPICS):
            if isinstance(r, JointState):
                w.write_joint_state(r.stamp, r.names, joints(r.positions) if joints else r.positions)
            elif isinstance(r, TfEdge):
                w.write_tf(r.stamp, [(r.parent, r.child, r.transform)], r.static)
            elif isinstance(r, DetectionArray):
                pos = detections(r.positions) if detections and r.topic == TOPICS[0] else r.positions
                w.write_detections(r.topic, r.stamp, r.frame or "", r.labels, pos, r.scores)
    os.replace(tmp, path)


def edit_origin(d: Path, joint: str, xyz: str) -> None:
    urdf = d / "nominal.urdf"
    text = urdf.read_text(encoding="utf-8")
    pattern = re.compile(rf'(<joint name="{joint}".*?<origin xyz=")[^"]*(")', re.S)
    if not pattern.search(text):
        raise RuntimeError(f"no origin of {joint} in {urdf}")
    urdf.write_text(pattern.sub(rf"\g<1>{xyz}\g<2>", text, count=1), encoding="utf-8")


def billion_laughs() -> str:
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 9)]
    return "\n".join(lines) + "\nbags: *a8\n"


def scenario(d: Path, edit: Callable[[Any], Any]) -> Path:
    """A copy of the demo scenario in the case's folder (its URDF absolute), edited."""
    path = d / "scenario.yaml"
    shutil.copy(SCENARIO, path)

    def both(s: Any) -> None:
        s["robot"]["urdf"] = str((SCENARIO.parent / s["robot"]["urdf"]).resolve())
        edit(s)
    edit_yaml(path, both)
    return path


def plant(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def earlier_result(d: Path, base: Base, name: str = "r1") -> Path:
    if base.result is None:
        raise RuntimeError(f"no earlier result to start from: {base.why}")
    dst = d / name
    shutil.copytree(base.result, dst, symlinks=True)
    return dst


# -- the cases ---------------------------------------------------------------------------------

def run_into(out: str) -> tuple[str, ...]:
    return ("run", "config.yaml", "--out", out)


def c_camera_calibration_yaml(d: Path, base: Base) -> Prepared:
    files = (plant(d / "o9" / "calibration.yaml", "image_width: 1280\ncamera_name: zed2\n"),
             plant(d / "o9" / "notes.md", "n\n"))
    return Prepared(run_into("o9"), d, outputs=(d / "o9",), planted=files)


def c_user_notes_in_out(d: Path, base: Base) -> Prepared:
    files = (plant(d / "o" / "notes.md", "my notes\n"),)
    return Prepared(run_into("o"), d, outputs=(d / "o",), planted=files)


def c_user_check_yaml(d: Path, base: Base) -> Prepared:
    earlier_result(d, base)
    files = (plant(d / "k" / "check.yaml", "my: own check\n"), plant(d / "k" / "notes.md", "n\n"))
    return Prepared(("recalibrate", "config.yaml", "--from", "r1", "--check", "--out", "k"), d,
                    outputs=(d / "k",), planted=files)


def c_out_inside_input(d: Path, base: Base) -> Prepared:
    """output.dir inside an input ROS 2 bag folder (a folder that is itself an input: writing there would
    change its hash). A folder that merely holds bag files is not an input: an output beside them is fine."""
    rec = d / "scenes" / "rec2"
    rec.mkdir()
    (rec / "metadata.yaml").write_text("rosbag2_bagfile_information: {storage_identifier: sqlite3}\n")
    (rec / "rec2_0.db3").write_bytes(b"")

    def edit(c: dict) -> None:
        c["bags"].append({"path": "scenes/rec2"})
        c["output"] = {"dir": "scenes/rec2/out"}
    edit_yaml(d / "config.yaml", edit)
    return Prepared(("run", "config.yaml"), d, outputs=(rec / "out",), input_dirs=(rec,))


def c_out_is_input_file(d: Path, base: Base) -> Prepared:
    return Prepared(run_into("nominal.urdf"), d)


def c_symlinked_out(d: Path, base: Base) -> Prepared:
    earlier_result(d, base)
    (d / "link").symlink_to("r1")

    def note() -> str:
        link = d / "link"
        return ("--out is still a symlink" if link.is_symlink() else
                "--out symlink replaced by a folder" if link.is_dir() else "--out symlink gone")
    return Prepared(run_into("link"), d, outputs=(d / "r1", d / "link"), note=note)


def c_read_only_out(d: Path, base: Base) -> Prepared:
    if os.geteuid() == 0:  # root writes into a mode-555 folder: use a file system that refuses it
        return Prepared(run_into("/sys/fgcalib_hostile_out"), d)
    ro = d / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    return Prepared(run_into("ro/out"), d)


def c_out_under_a_file(d: Path, base: Base) -> Prepared:
    return Prepared(run_into("truth.yaml/out"), d)


def c_urdf_origin(value: str) -> Callable[[Path, Base], Prepared]:
    def build(d: Path, base: Base) -> Prepared:
        edit_origin(d, "chest_camera_joint", value)
        return Prepared(run_into("out"), d, outputs=(d / "out",))
    return build


def c_joint_states(value: float) -> Callable[[Path, Base], Prepared]:
    def build(d: Path, base: Base) -> Prepared:
        one_bag(d)
        rewrite_bag(d / "scenes" / "scene_000.bag", joints=lambda p: np.full_like(p, value))
        return Prepared(run_into("out"), d, outputs=(d / "out",))
    return build


def c_nan_detections(d: Path, base: Base) -> Prepared:
    one_bag(d)
    rewrite_bag(d / "scenes" / "scene_000.bag", detections=lambda p: np.full_like(p, np.nan))
    return Prepared(run_into("out"), d, outputs=(d / "out",))


def c_nan_from_estimate(d: Path, base: Base) -> Prepared:
    r1 = earlier_result(d, base)

    def poison(doc: Any) -> None:
        p = next(iter(doc["parameters"].values()))
        if isinstance(p["estimate"], dict):
            p["estimate"][next(iter(p["estimate"]))] = float("nan")
        else:
            p["estimate"] = float("nan")
    edit_yaml(r1 / "calibration.yaml", poison)
    return Prepared(("recalibrate", "config.yaml", "--from", "r1", "--free", "chest_camera_joint", "--out", "r2"), d,
                    outputs=(d / "r2",))


def c_two_parents(d: Path, base: Base) -> Prepared:
    urdf = d / "nominal.urdf"
    extra = ('  <joint name="second_parent_joint" type="fixed">\n    <parent link="chest_stand_link"/>\n'
             '    <child link="link3"/>\n    <origin xyz="0 0 0" rpy="0 0 0"/>\n  </joint>\n</robot>')
    urdf.write_text(urdf.read_text(encoding="utf-8").replace("</robot>", extra), encoding="utf-8")
    return Prepared(run_into("out"), d, outputs=(d / "out",))


def c_utf16_urdf(d: Path, base: Base) -> Prepared:
    urdf = d / "nominal.urdf"
    urdf.write_bytes(urdf.read_text(encoding="utf-8").encode("utf-16"))
    return Prepared(run_into("out"), d, outputs=(d / "out",))


def c_bag_symlink_loop(d: Path, base: Base) -> Prepared:
    (d / "scenes" / "loop.bag").symlink_to("loop.bag")
    edit_yaml(d / "config.yaml", lambda c: c.update(bags=[{"path": "scenes/*.bag"}]))
    return Prepared(run_into("out"), d, outputs=(d / "out",))


def c_bag_fifo(d: Path, base: Base) -> Prepared:
    os.mkfifo(d / "scenes" / "fifo.bag")
    edit_yaml(d / "config.yaml", lambda c: c.update(bags=[{"path": "scenes/*.bag"}]))
    return Prepared(run_into("out"), d, outputs=(d / "out",), timeout=FIFO_TIMEOUT)


def c_bound_translation(d: Path, base: Base) -> Prepared:
    edit_yaml(d / "config.yaml", lambda c: c.update(priors={"bound_translation": 1.0e-6}))
    return Prepared(run_into("out"), d, outputs=(d / "out",))


def c_one_landmark(d: Path, base: Base) -> Prepared:
    from fg_calib.sim import simulate

    def one(s: Any) -> None:
        s["scenes"]["sample"].update(count=1, poses=1)
        s["scenes"]["min_visible"] = 1
        s["objects"]["classes"] = {"apple": {"radius": 0.035, "count": 1}}
        s["detector"] = {"surface": True}
    simulate(scenario(d, one), d / "one")
    return Prepared(("run", "one/config.yaml", "--out", "out"), d, outputs=(d / "out",))


def c_alias_bomb(d: Path, base: Base) -> Prepared:
    (d / "config.yaml").write_text(billion_laughs(), encoding="utf-8")
    return Prepared(run_into("out"), d, outputs=(d / "out",))


def c_scenario(edit: Callable[[Any], Any]) -> Callable[[Path, Base], Prepared]:
    def build(d: Path, base: Base) -> Prepared:
        scenario(d, edit)
        return Prepared(("simulate", "scenario.yaml", "--out", "simout"), d, outputs=(d / "simout",))
    return build


def c_argv(*argv: str) -> Callable[[Path, Base], Prepared]:
    def build(d: Path, base: Base) -> Prepared:
        return Prepared(argv, d, outputs=(d / "out",))
    return build


def c_config(edit: Callable[[Any], Any]) -> Callable[[Path, Base], Prepared]:
    def build(d: Path, base: Base) -> Prepared:
        edit_yaml(d / "config.yaml", edit)
        return Prepared(run_into("out"), d, outputs=(d / "out",))
    return build


def c_empty_bag(d: Path, base: Base) -> Prepared:
    with BagWriter(d / "scenes" / "empty.bag", "ros1"):
        pass
    one_bag(d, "empty.bag")
    return Prepared(run_into("out"), d, outputs=(d / "out",))


def c_corrupt_bag(d: Path, base: Base) -> Prepared:
    bag = d / "scenes" / "scene_000.bag"
    data = bytearray(bag.read_bytes())
    data[200:len(data) // 2] = os.urandom(len(data) // 2 - 200)
    bag.write_bytes(bytes(data))
    one_bag(d)
    return Prepared(run_into("out"), d, outputs=(d / "out",))


def set_camera(key: str, value: str) -> Callable[[Any], None]:
    return lambda c: c["cameras"][0].update({key: value})


def set_first_parameter(c: Any) -> None:
    c["parameters"][0]["joint"] = "nosuch_joint"


CASES: list[Case] = [
    # output folders
    Case("out_camera_calibration_yaml", c_camera_calibration_yaml),
    Case("out_user_notes", c_user_notes_in_out),
    Case("out_user_check_yaml", c_user_check_yaml),
    Case("out_inside_input", c_out_inside_input),
    Case("out_is_input_file", c_out_is_input_file),
    Case("out_symlink_to_result", c_symlinked_out),
    Case("out_read_only", c_read_only_out),
    Case("out_under_a_file", c_out_under_a_file),
    # poisoned numbers
    Case("urdf_origin_nan", c_urdf_origin("nan 0 0")),
    Case("urdf_origin_inf", c_urdf_origin("inf 0 0")),
    Case("urdf_origin_1e308", c_urdf_origin("1e308 0 0")),
    Case("joint_states_nan", c_joint_states(float("nan"))),
    Case("joint_states_1e308", c_joint_states(1e308)),
    Case("from_result_nan_estimate", c_nan_from_estimate),
    Case("urdf_joint_two_parents", c_two_parents),
    Case("urdf_utf16", c_utf16_urdf),
    Case("bag_symlink_loop", c_bag_symlink_loop),
    Case("bag_fifo", c_bag_fifo),
    Case("priors_bound_translation_1e-6", c_bound_translation),
    Case("one_landmark", c_one_landmark),
    # bounded work
    Case("yaml_alias_bomb", c_alias_bomb),
    Case("scenario_count_100000", c_scenario(lambda s: s["scenes"]["sample"].update(count=100_000))),
    Case("scenario_rate_1e6", c_scenario(lambda s: s["cameras"][0].update(rate=1.0e6))),
    # the contract
    Case("argparse_no_command", c_argv()),
    Case("argparse_unknown_flag", c_argv("run", "config.yaml", "--bogus")),
    Case("argparse_bad_experiment", c_argv("experiment", "nosuch", "config.yaml", "--out", "out")),
    # the classics
    Case("missing_config", c_argv("run", "nope.yaml", "--out", "out")),
    Case("unknown_key", c_config(lambda c: c.update(solverr={}))),
    Case("unknown_joint", c_config(set_first_parameter)),
    Case("unknown_frame", c_config(set_camera("frame", "nosuch_link"))),
    Case("unknown_topic", c_config(set_camera("topic", "/nosuch_topic"))),
    Case("empty_bag", c_empty_bag),
    Case("corrupt_bag", c_corrupt_bag),
    Case("nan_detections", c_nan_detections),
]


# -- running -----------------------------------------------------------------------------------

def fgcalib(argv: Iterable[str], cwd: Path, timeout: float) -> tuple[int | None, str]:
    """Run ``python -m fg_calib.cli ARGV`` in its own process group: (exit code or None on timeout, stderr)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "fg_calib.cli", *argv], cwd=cwd, env=env,
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        _, stderr = proc.communicate(timeout=timeout)
        code: int | None = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        _, stderr = proc.communicate()
        code = None
    return code, stderr.decode("utf-8", "replace")


def make_base(top: Path, timeout: float = TIMEOUT) -> Base:
    """One demo run, copied into the cases that start from an earlier result."""
    d = top / "base"
    shutil.copytree(DEMO, d, symlinks=True)
    code, err = fgcalib(run_into(str(top / "base_result")), d, timeout)
    if code != 0:
        return Base(None, f"the demo run exited {code}: {err.strip().splitlines()[-1:] or ''}")
    return Base(top / "base_result")


def run_case(case: Case, top: Path, base: Base, timeout: float = TIMEOUT) -> Outcome:
    out = Outcome(case.name)
    work = top / case.name
    d = work / "d"
    t0 = time.perf_counter()
    try:
        shutil.copytree(DEMO, d, symlinks=True)
        prep = case.build(d, base)
    except Exception as failure:  # a case that cannot be built is reported, not the end of the sweep
        out.first = f"{type(failure).__name__}: {failure}"[:FIRST_LINE]
        return out
    out.command = "fgcalib " + " ".join(prep.argv)
    before = hashes(work, prep.outputs + prep.planted)
    planted = {p: sha256(p) for p in prep.planted}
    existing = {p for folder in prep.input_dirs for p in walk(folder)}
    code, err = fgcalib(prep.argv, prep.cwd, prep.timeout or timeout)
    out.seconds = time.perf_counter() - t0
    out.code = "timeout" if code is None else str(code)
    lines = err.strip().splitlines()
    out.err_lines = len(lines)
    out.first = lines[0][:FIRST_LINE] if lines else ""
    out.inputs_unchanged = all(regular(p) and sha256(p) == h for p, h in before.items())
    out.staging = sorted(str(p.relative_to(work)) for p in walk(work) if STAGING.match(p.name))
    out.lost = sorted(str(p.relative_to(work)) for p, h in planted.items() if not regular(p) or sha256(p) != h)
    out.into_input = sorted(str(p.relative_to(work)) for folder in prep.input_dirs
                            for p in walk(folder) if p not in existing)[:3]
    if prep.note is not None:
        out.note = prep.note()
    return out


def sweep(names: list[str] | None = None, jobs: int = 2, keep: Path | None = None,
          timeout: float = TIMEOUT) -> list[Outcome]:
    cases = [c for c in CASES if not names or c.name in names]
    top = Path(tempfile.mkdtemp(prefix="fgcalib-hostile-")) if keep is None else keep
    top.mkdir(parents=True, exist_ok=True)
    try:
        needs_base = any(c.build in (c_user_check_yaml, c_symlinked_out, c_nan_from_estimate) for c in cases)
        base = make_base(top, timeout) if needs_base else Base(None, "not needed")
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            return list(pool.map(lambda c: run_case(c, top, base, timeout), cases))
    finally:
        if keep is None:
            for p in walk(top):  # a read-only folder a case made must not stop the clean-up
                if p.is_dir() and not p.is_symlink():
                    p.chmod(0o755)
            shutil.rmtree(top, ignore_errors=True)


def yes_no(ok: bool) -> str:
    return "yes" if ok else "NO"


def report(outcomes: list[Outcome]) -> str:
    rows = []
    for o in outcomes:
        rows.append(f"== {o.name}  [{o.seconds:.1f} s]\n   command: {o.command or '-'}\n"
                    f"   exit: {o.code}   stderr lines: {o.err_lines}   first: {o.first}\n"
                    f"   inputs unchanged: {yes_no(o.inputs_unchanged)}"
                    f"   staging left: {', '.join(o.staging) or 'none'}"
                    f"   user files lost: {', '.join(o.lost) or 'none'}"
                    + (f"   written into an input folder: {', '.join(o.into_input)}" if o.into_input else "")
                    + (f"\n   note: {o.note}" if o.note else ""))
    codes = Counter(o.code for o in outcomes)
    totals = [
        "== totals",
        f"   cases: {len(outcomes)}",
        "   exit codes: " + ", ".join(f"{k}: {v}" for k, v in sorted(codes.items())),
        f"   more than one stderr line: {sum(o.err_lines > 1 for o in outcomes)}"
        f" ({', '.join(o.name for o in outcomes if o.err_lines > 1) or 'none'})",
        f"   of those, failing (exit != 0): {sum(o.err_lines > 1 and o.code != '0' for o in outcomes)}",
        f"   exit 0 (accepted): {', '.join(o.name for o in outcomes if o.code == '0') or 'none'}",
        f"   exit 2 without an 'error:' first line: "
        f"{sum(o.code == '2' and not o.first.startswith('error:') for o in outcomes)}",
        f"   inputs changed: {sum(not o.inputs_unchanged for o in outcomes)}"
        f" ({', '.join(o.name for o in outcomes if not o.inputs_unchanged) or 'none'})",
        f"   staging left: {sum(bool(o.staging) for o in outcomes)}"
        f" ({', '.join(o.name for o in outcomes if o.staging) or 'none'})",
        f"   user files lost: {sum(bool(o.lost) for o in outcomes)}"
        f" ({', '.join(o.name for o in outcomes if o.lost) or 'none'})",
        f"   written into an input folder: {sum(bool(o.into_input) for o in outcomes)}",
        f"   not built: {codes.get('not built', 0)}   timeouts: {codes.get('timeout', 0)}",
    ]
    return "\n".join(rows + totals)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("cases", nargs="*", help=f"case names (default all): {', '.join(c.name for c in CASES)}")
    parser.add_argument("--jobs", type=int, default=2, help="cases run at once (default 2)")
    parser.add_argument("--timeout", type=float, default=TIMEOUT, help="s per fgcalib run (default 120)")
    parser.add_argument("--keep", type=Path, help="run in this folder and keep it (default: a temporary one)")
    args = parser.parse_args(argv)
    unknown = [n for n in args.cases if n not in {c.name for c in CASES}]
    if unknown:
        parser.error(f"unknown case(s) {', '.join(unknown)}")
    t0 = time.perf_counter()
    outcomes = sweep(args.cases or None, args.jobs, args.keep, args.timeout)
    print(report(outcomes))
    print(f"   total time: {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
