"""The live progress display (console.Display): bounded by the terminal's height however many bags, redrawn
at most REFRESH_PER_SECOND times a second however often the loops report, silent when stderr is not a
terminal; and the commands' display in a real pseudo-terminal."""

from __future__ import annotations

import io
import os
import re
import select
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from rich.console import Console

from fg_calib import console

ROOT = Path(__file__).resolve().parents[1]
HEIGHT = 40


def terminal(height: int = HEIGHT, width: int = 100) -> Console:
    return Console(file=io.StringIO(), force_terminal=True, height=height, width=width)


def lines(con: Console, display: console.Display) -> int:
    return len(con.render_lines(display.render(), con.options, pad=False))


def read_bags(display: console.Display, bags: int, passes: tuple[str, ...] = ("",), messages: int = 1000,
              every: int = 10) -> int:
    """Report ``bags`` bags of ``messages`` each the way bags.read_bag does (every ``every`` messages);
    returns the number of calls."""
    calls = 0
    for b in range(bags):
        for p in passes:
            for done in range(0, messages + 1, every):
                display(f"{p}scene_{b:03d}.bag", done, messages)
                calls += 1
    return calls


def test_many_bags_keep_to_the_terminal_and_are_redrawn_throttled() -> None:
    con = terminal()
    display = console.Display(con, "inspect", bags=300)
    display.start()
    start = time.monotonic()
    try:
        calls = read_bags(display, 300, ("joint states ", "tf "))  # the /tf check's two passes
        calls += read_bags(display, 300)  # then the calibration data
        display.status("observability")
        time.sleep(0.6)  # three refresh periods: the display does update
        elapsed = time.monotonic() - start
        frames = display.frames
        assert lines(con, display) <= 3  # two stages and the status, not a line per bag
    finally:
        display.stop()
    # the callbacks never redraw: rich's thread does, REFRESH_PER_SECOND times a second (+ start and stop)
    assert calls == 3 * 300 * 101
    assert 2 <= frames <= console.REFRESH_PER_SECOND * elapsed + 3, (frames, elapsed)
    reading, tf = display.stages[1], display.stages[0]
    assert (tf.title, tf.seen, tf.done) == ("checking /tf against the URDF", 300, 600_000)
    assert (reading.title, reading.seen, reading.done, reading.estimate()) == ("reading bags", 300, 300_000, 300_000)
    out = con.file.getvalue()  # type: ignore[attr-defined]
    assert "scene_" in out and "━" in out  # it did draw: a bar and the current bag's name


def test_the_total_is_estimated_from_the_bags_seen() -> None:
    display = console.Display(terminal(), bags=10)
    display("a.bag", 100, 100)
    display("b.bag", 50, 300)
    st = display.stages[-1]
    assert (st.seen, st.item, st.done, st.estimate()) == (2, "b.bag", 150, 2000)  # 400 + 8 x 200
    assert st.count() == "bag 2/10 · 150 msgs"


def test_without_a_bag_count_the_bags_are_summed() -> None:
    display = console.Display(terminal())
    display("a.bag", 100, 100)
    display("b.bag", 50, 300)
    st = display.stages[-1]
    assert (st.estimate(), st.count()) == (400, "bag 2 · 150 msgs")


def test_more_stages_than_lines_show_the_latest() -> None:
    for height in (HEIGHT, 5, 1):
        con = terminal(height)
        display = console.Display(con)
        for k in range(300):
            display.stage(f"stage {k}", total=10)
            display.step(k % 10)
        display.status("covariance")
        text = "\n".join("".join(s.text for s in line) for line in con.render_lines(display.render(), pad=False))
        assert len(text.splitlines()) <= max(1, height - 1), text
        assert "stage 299" in text or height == 1


def test_narrow_terminal_one_line_per_stage() -> None:
    con = terminal(width=30)
    display = console.Display(con, bags=3)
    display("a_very_long_bag_name_that_does_not_fit_the_terminal.bag", 10, 20)
    display.status("a status line that is far longer than thirty columns")
    assert lines(con, display) == 2


def test_piped_draws_nothing() -> None:
    con = Console(file=io.StringIO(), force_terminal=False, height=HEIGHT)
    with console.progress(True, bags=300, con=con) as display:
        assert display is None
        console.status("covariance")  # no display: a no-op
        console.stage("writing")
        console.step(3)
    with console.solving(True, "levenberg_marquardt") as on_iteration:
        assert on_iteration is None or not sys.stderr.isatty()
    assert con.file.getvalue() == ""  # type: ignore[attr-defined]


def test_quiet_draws_nothing_on_a_terminal() -> None:
    con = terminal()
    with console.progress(False, con=con) as display:
        assert display is None
    assert con.file.getvalue() == ""  # type: ignore[attr-defined]


def test_solving_joins_the_running_display() -> None:
    con = terminal()
    with console.progress(True, bags=1, con=con) as display:
        assert display is not None
        display("a.bag", 5, 5)
        with console.solving(True, "dogleg") as on_iteration:
            assert on_iteration is not None
            on_iteration(3, 12.5)
            on_iteration(4, float("nan"))
            console.status("covariance")
        console.stage("writing")
        console.status("writing report.html")
        titles = [s.title for s in display.stages]
        assert titles == ["reading bags", "solving (dogleg)", "writing"]
        assert display.stages[1].count() == "iteration 4"
        assert display.stages[0].finished is not None and display.stages[1].finished is not None
        assert display.text == "writing report.html"
    assert not console.ACTIVE


def test_simulate_names() -> None:
    display = console.Display(terminal(), "simulate")
    display("plan", 3, 12)
    display("write", 7, 12)
    assert [(s.title, s.count()) for s in display.stages] == [("planning scenes", "3/12 scenes"),
                                                              ("simulating scenes", "7/12 scenes")]


def test_a_callback_costs_next_to_nothing() -> None:
    display = console.Display(terminal(), bags=1)
    start = time.perf_counter()
    for done in range(200_000):
        display("a.bag", done, 200_000)
    # a few dict operations each (~1 µs); generous for a loaded machine
    assert time.perf_counter() - start < 3.0


# -- the commands in a pseudo-terminal ------------------------------------------------------------------

def in_pty(args: list[str], timeout: float = 120) -> tuple[int, str]:
    """(exit code, everything written) of ``fgcalib ARGS`` with stdin/stdout/stderr on a 120 x 40 pty."""
    pty = pytest.importorskip("pty")
    import fcntl
    import struct
    import termios

    try:
        master, slave = pty.openpty()
    except OSError as err:
        pytest.skip(f"no pseudo-terminal on this machine ({err})")
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", HEIGHT, 120, 0, 0))
    env = {**os.environ, "PYTHONPATH": str(ROOT), "TERM": "xterm-256color", "COLUMNS": "120", "LINES": str(HEIGHT)}
    for var in ("FORCE_COLOR", "NO_COLOR", "TTY_COMPATIBLE"):
        env.pop(var, None)
    proc = subprocess.Popen([sys.executable, "-m", "fg_calib.cli", *args], stdin=slave, stdout=slave, stderr=slave,
                            env=env, cwd=ROOT, close_fds=True)
    os.close(slave)
    out = bytearray()
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 0.5)
            if ready:
                try:
                    chunk = os.read(master, 65536)
                except OSError:  # EIO: the child closed the terminal
                    break
                if not chunk:
                    break
                out += chunk
            elif proc.poll() is not None:
                break
        rc = proc.wait(timeout=max(1.0, deadline - time.monotonic()))
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
    return rc, out.decode("utf-8", "replace")


def plain(text: str) -> str:
    return re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", text)


def test_simulate_and_run_show_a_bar_in_a_terminal(tmp_path: Path) -> None:
    sc = yaml.safe_load((ROOT / "data" / "demo" / "scenario.yaml").read_text())
    sc["robot"]["urdf"] = str(ROOT / "data" / "demo" / "robot.urdf")
    sc["scenes"]["sample"]["count"] = 2
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(yaml.safe_dump(sc))
    rc, out = in_pty(["simulate", str(scenario), "--out", str(tmp_path / "sim")])
    assert rc == 0, out
    text = plain(out)
    assert "━" in text and "scenes" in text, text
    assert "wrote " in text
    rc, out = in_pty(["run", str(tmp_path / "sim" / "config.yaml"), "--out", str(tmp_path / "out"), "--no-report"])
    assert rc == 0, out
    text = plain(out)
    assert "━" in text and "reading bags" in text, text
    assert "wrote " in text and (tmp_path / "out" / "calibration.yaml").exists()
