"""What the commands print on the terminal (stderr, so that --json keeps stdout clean): progress,
the run summary, the inspection and result views. Rendering only: no computation happens here."""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fg_calib import calibration_file, manifest, verdict


def terminal():
    from rich.console import Console

    # not a terminal (CI logs, pipes): wide enough that tables are not truncated
    # markup off: parameter names, notes and paths may contain [brackets]
    return Console(stderr=True, highlight=False, markup=False, width=None if sys.stderr.isatty() else 160)


# the live display is redrawn this often by rich's own thread; the callbacks only store numbers, so the
# read and solve loops pay (next to) nothing for it however often they report
REFRESH_PER_SECOND = 5
BAR_WIDTH = 30
# kinds of command, for the names the libraries report progress under (Display.route)
KINDS = ("bags", "inspect", "simulate")


@dataclass
class Stage:
    """One line of the live display: a stage's overall bar. Mutable (not frozen like the rest): it is
    the running count that the callbacks update and the refresh thread reads."""

    title: str
    per_item: bool  # counts summed over items (bags), or the stage's own (scenes, steps, iterations)
    items: int  # how many items the stage goes through (0: not known)
    unit: str  # of done/known ("msgs", "scenes"; "" for a stage without a total, e.g. the solve)
    started: float
    done: int = 0  # over the items seen
    known: int = 0  # their totals
    seen: int = 0  # items seen so far
    item: str = ""  # the current item (a bag's name)
    note: str = ""  # after the count (the solver's error)
    finished: float | None = None

    def estimate(self) -> int | None:
        """The stage's total: the items seen, plus the unseen ones at the seen ones' mean (exact once every
        item has been seen; reading every bag's index first would cost seconds on hundreds of bags)."""
        if self.per_item and self.items and self.seen:
            return self.known + (self.known * max(0, self.items - self.seen)) // self.seen
        return self.known or None

    def count(self) -> str:
        if self.per_item:
            return f"bag {self.seen}{f'/{self.items}' if self.items else ''} · {self.done:,} {self.unit}"
        if self.known:
            return f"{self.done:,}/{self.known:,} {self.unit}"
        return " · ".join(x for x in (f"{self.unit} {self.done}" if self.unit and self.done else "", self.note) if x)


def clock(seconds: float) -> str:
    m, s = divmod(int(seconds), 60)
    return f"{m}:{s:02d}"


class Display:
    """The live display of one command on stderr: one line per stage (its overall bar: reading the
    bags, the /tf check, solving, writing) and one status line (what is happening now: "covariance",
    "writing report.html"). rich redraws it REFRESH_PER_SECOND times a second from its own thread;
    the callbacks (:meth:`__call__`, :meth:`iteration`, :meth:`status`) only store numbers. Never more
    lines than the terminal has (the oldest stages go first), so the display cannot outgrow the screen.

    Calling it is the libraries' ``progress(name, done, total)``: ``name`` (a bag, or for ``kind``
    "inspect" a /tf check pass of one, "tf BAG" / "joint states BAG"; for "simulate" 'plan' or 'write')
    says which stage; the stage's bar counts the messages over all ``bags``."""

    def __init__(self, con: Any, kind: str = "bags", bags: int = 0) -> None:
        if kind not in KINDS:
            raise ValueError(f"kind {kind!r} is not one of {KINDS}")
        self.con = con
        self.kind = kind
        self.bags = bags
        self.stages: list[Stage] = []
        self.counts: dict[tuple[str, str], tuple[int, int]] = {}  # (stage, name) -> last (done, total)
        self.routes: dict[str, tuple[str, str]] = {}  # name -> (stage, item): routed once per name
        self.text = ""
        self.text_since = 0.0
        self.frames = 0  # renders so far (the throttling is tested on it)
        self.live: Any = None

    # -- the callbacks -------------------------------------------------------------------------------

    def __call__(self, name: str, done: int, total: int) -> None:
        route = self.routes.get(name)
        if route is None:
            route = self.routes[name] = self.route(name)
        title, item = route
        st = self.stages[-1] if self.stages and self.stages[-1].title == title else None
        if st is None:
            st = self.stage(title, unit="scenes") if self.kind == "simulate" else \
                self.stage(title, items=self.bags, unit="msgs", per_item=True)
        if not st.per_item:
            st.done, st.known = done, total
            return
        key = (title, name)
        last = self.counts.get(key, (0, 0))
        if item != st.item and key not in self.counts:
            st.seen, st.item = st.seen + 1, item
        self.counts[key] = (done, total)
        st.done += done - last[0]
        st.known += total - last[1]

    def iteration(self, it: int, err: float) -> None:
        """The solver's ``progress(iteration, error)``."""
        st = self.stages[-1] if self.stages and self.stages[-1].unit == "iteration" else \
            self.stage("solving", unit="iteration")
        st.done = it
        st.note = f"error {err:.6g}" if math.isfinite(err) else ""

    def status(self, text: str) -> None:
        """What is happening now, under the bars (replaces the previous status)."""
        self.text, self.text_since = text, time.monotonic()

    def stage(self, title: str, total: int | None = None, items: int = 0, unit: str = "",
              per_item: bool = False) -> Stage:
        """Start a stage (the previous one is finished); ``total``: its steps, if known (:meth:`step`)."""
        now = time.monotonic()
        for st in self.stages:
            if st.finished is None:
                st.finished = now
        st = Stage(title, per_item, items, unit if unit or total is None else "steps", now, known=total or 0)
        self.stages.append(st)
        self.text = ""
        return st

    def step(self, done: int, total: int | None = None) -> None:
        """The current stage's own count (e.g. folds of a self-check: stage("self-check", 5), step(2))."""
        st = self.stages[-1] if self.stages else self.stage("working")
        st.done = done
        if total is not None:
            st.known = total

    def route(self, name: str) -> tuple[str, str]:
        """(stage, item) of a progress name."""
        if self.kind == "simulate":
            return {"plan": ("planning scenes", ""), "write": ("simulating scenes", "")}.get(name, (name, ""))
        if self.kind == "inspect":
            for prefix in ("tf ", "joint states "):
                if name.startswith(prefix):
                    return "checking /tf against the URDF", name[len(prefix):]
        return "reading bags", name

    # -- rendering (rich's refresh thread) ------------------------------------------------------------

    def render(self) -> Any:
        """The display now: at most the terminal's height less one line (the cursor's)."""
        from rich.progress_bar import ProgressBar
        from rich.table import Table
        from rich.text import Text

        self.frames += 1
        now = time.monotonic()
        room = max(1, self.con.height - 1)
        text = self.text
        snapshot = list(self.stages)  # the callbacks may append meanwhile
        keep = max(0, room - (1 if text else 0))
        stages = snapshot[len(snapshot) - keep:] if keep else []
        grid = Table.grid(padding=(0, 1), expand=True)
        grid.add_column(no_wrap=True, overflow="ellipsis", ratio=1, min_width=10)
        grid.add_column(no_wrap=True, width=BAR_WIDTH)
        grid.add_column(no_wrap=True, justify="right")
        grid.add_column(no_wrap=True, justify="right", width=5)
        for st in stages:
            total = st.estimate()
            finished = st.finished is not None
            bar = ProgressBar(total=1 if finished else total, completed=1 if finished else min(st.done, total or 0),
                              width=BAR_WIDTH, pulse=total is None and not finished, animation_time=now)
            label = ("✓ " if finished else "  ") + st.title + (f": {st.item}" if st.item and not finished else "")
            grid.add_row(Text(label), bar, Text(st.count()), Text(clock((st.finished or now) - st.started)))
        if text and room > len(stages):
            grid.add_row(Text(f"  {text}", style="dim"), "", "", Text(clock(now - self.text_since), style="dim"))
        return grid

    def start(self) -> None:
        from rich.live import Live

        # stdout is left alone (--json writes there); stderr prints (warnings) go above the display
        self.live = Live(get_renderable=self.render, console=self.con, refresh_per_second=REFRESH_PER_SECOND,
                         transient=True, redirect_stdout=False, vertical_overflow="crop")
        self.live.start()

    def stop(self) -> None:
        if self.live is not None:
            self.live.stop()
            self.live = None


# the display of the running command, for status() / stage() / step() from code that is not handed it
ACTIVE: list[Display] = []


@contextmanager
def progress(enabled: bool, kind: str = "bags", bags: int = 0, con: Any = None) -> Iterator[Display | None]:
    """The command's live display (stderr), or None when ``enabled`` is false (--quiet) or stderr is not
    a terminal (``con``: its console, default :func:`terminal`): piped, nothing is drawn. The display is
    the libraries' ``progress(name, done, total)``; inside an active one this yields that one."""
    if not enabled or not (ACTIVE or (sys.stderr.isatty() if con is None else con.is_terminal)):
        yield None
        return
    if ACTIVE:
        yield ACTIVE[-1]
        return
    display = Display(con or terminal(), kind, bags)
    display.start()
    ACTIVE.append(display)
    try:
        yield display
    finally:
        ACTIVE.remove(display)
        display.stop()


@contextmanager
def solving(enabled: bool, method: str) -> Iterator[Callable[[int, float], None] | None]:
    """A "solving" stage (on the running display, or a display of its own) whose count is the solver's
    iterations: yields the solver's ``progress(iteration, error)``."""
    with progress(enabled) as display:
        if display is None:
            yield None
            return
        display.stage(f"solving ({method})", unit="iteration")
        display.status("building the graph")
        yield display.iteration


@contextmanager
def tasks(enabled: bool, title: str, unit: str = "tasks") -> Iterator[Callable[[int, int], None] | None]:
    """A sweep's ``progress(done, total)`` (fg_calib.sweep): each map's tasks as a stage ``title`` with its
    bar, on the running display or on one of its own that is shown only while the map runs (the tables a
    command prints between maps are not drawn over). The workers print nothing; this is the one bar."""
    if not enabled:
        yield None
        return
    with ExitStack() as stack:
        shown: list[Display | None] = [None]

        def on_tasks(done: int, total: int) -> None:
            if done == 0:
                stack.close()
                display = shown[0] = stack.enter_context(progress(True))
                if display is not None:
                    display.stage(title, total, unit=unit)
            if shown[0] is not None:
                shown[0].step(done, total)
            if done >= total:
                stack.close()
                shown[0] = None

        yield on_tasks


def status(text: str) -> None:
    """The running display's status line ("covariance", "self-check fold 2/5"); nothing without one."""
    if ACTIVE:
        ACTIVE[-1].status(text)


def stage(title: str, total: int | None = None) -> None:
    """Start a stage on the running display (its bar counts :func:`step` up to ``total``, or pulses)."""
    if ACTIVE:
        ACTIVE[-1].stage(title, total)


def step(done: int, total: int | None = None) -> None:
    """The current stage's count on the running display."""
    if ACTIVE:
        ACTIVE[-1].step(done, total)


def joint_jitter_line(jitter: dict[str, float], step: dict[str, float]) -> str:
    """The measured joint jitter (calibration.yaml data.joint_jitter / joint_step) as one line."""
    steps = {step.get(j, 0.0) for j in jitter}
    shared = len(steps) == 1  # one encoder resolution for all (or none): said once
    parts = [f"{j} {s:.2e}" + ("" if shared or not step.get(j) else f" (step {step[j]:.3e})")
             for j, s in jitter.items()]
    tail = f"; encoder step {next(iter(steps)):.3e}" if shared and next(iter(steps)) else ""
    return "joint jitter while still (rad or m, white part): " + ", ".join(parts) + tail


def association_line(a: dict[str, Any]) -> str:
    """calibration.yaml ``data.association`` as one line."""
    solves = f"{a['solves']} solve{'s' * (a['solves'] != 1)}, {a['rejected']} view(s) rejected"
    if a["method"] == "fixed":
        look = "re-associated under the first solve" if a.get("second_look") else "no re-association"
        return f"association fixed: {look} ({solves})"
    return (f"association predicted: {a['rounds']} round(s), landmarks {a['landmarks_per_round']}, changed "
            f"{a['changed_per_round']} ({solves})")


def cross_camera_line(cc: dict[str, Any]) -> str:
    """"cross-camera distance median B mm -> A mm", or "" when there were no free objects to measure it on."""
    before, after = cc.get("before") or {}, cc.get("after") or {}
    if not before.get("count", 1):
        return ""
    return f"cross-camera distance median {before['median'] * 1000:.1f} mm -> {after['median'] * 1000:.1f} mm"


def target_lines(doc: dict[str, Any]) -> list[str]:
    """One line per fixed or attached landmark: its observations and residual RMS before -> after."""
    targets = (doc.get("residuals") or {}).get("targets") or {}
    return [f"landmark {name} ({t['kind']}): {t['observations']} observations, residual RMS {target_rms(t)}"
            + f" (whitened {t['whitened_rms']:.2f})" for name, t in targets.items()]


def target_rms(t: dict[str, Any]) -> str:
    """residuals.targets.NAME's RMS before -> after in its unit: a pose landmark's position (mm) and orientation
    (degrees) apart, as the pose residual lines give them (its ``rms`` mixes m and rad)."""
    unit = t.get("unit")
    for key, u in (("pixel_px", "px"), ("point_mm", "mm")):  # per observation, as the self-check's figures
        if unit in ("px", "m") and (e := t.get(key)):
            return f"{e['rms_before']:.2f} {u} -> {e['rms']:.3f} {u} per observation"
    if unit == "px":
        return f"{t['rms_before']:.2f} px -> {t['rms']:.2f} px"
    if unit == "m":
        return f"{t['rms_before'] * 1000:.2f} mm -> {t['rms'] * 1000:.2f} mm"
    pos, ang = t.get("position_mm"), t.get("orientation_deg")
    if unit == "m, rad" and pos and ang:
        return (f"position {pos['rms_before']:.2f} mm -> {pos['rms']:.3f} mm, orientation {ang['rms_before']:.3f}° "
                f"-> {ang['rms']:.4f}°")
    return f"{t['rms_before']:.4g} -> {t['rms']:.4g} ({unit})"  # mixed kinds, or a result older than the split


def print_summary(doc: dict[str, Any], out_dir: Path, quiet: bool) -> None:
    """The run's summary from the calibration.yaml document it wrote."""
    if quiet:
        return
    from rich.table import Table

    con = terminal()
    print_verdict(doc, con)
    d = doc["data"]
    con.print(f"read {d['bags']} bag(s): {d['scenes']} scenes, detections "
              + ", ".join(f"{k} {v}" for k, v in d["detections"].items())
              + f"; {d['views']} views -> {d['landmarks']} landmarks, {d['observations']} observations"
              + (f" (+ {d['target_observations']} of fixed or attached landmarks)" if d.get("target_observations")
                 else ""))
    for reason, n in d["dropped"].items():
        con.print(f"  dropped {n}: {reason}")
    if d.get("association"):
        con.print(association_line(d["association"]))
    if d.get("joint_jitter"):
        con.print(joint_jitter_line(d["joint_jitter"], d.get("joint_step", {})))
    s = doc["solver"]
    con.print(f"{s['method']}: {s['status']} in {s['iterations']} iterations, {s['time_s']:.2f} s "
              f"(error {s['initial_error']:.4g} -> {s['final_error']:.4g})")
    if s["status"] == "max_iterations":
        con.print(f"warning: the solver stopped at solver.max_iterations = {s['iterations']} before converging: "
                  "raise it, or check the data (residuals, dropped views)", style="bold yellow")
    table = Table(title="calibration (estimate ± 1σ; m, rad)", show_lines=False)
    table.add_column("parameter")
    table.add_column("axis")
    table.add_column("estimate", justify="right")
    table.add_column("sigma", justify="right")
    for r in calibration_file.axis_rows(doc):
        table.add_row(*r["name"].rsplit(".", 1), f"{r['estimate']:+.5f}", f"{r['sigma']:.5f}")
    con.print(table)
    cc = doc["cross_camera"]
    con.print((cross_camera_line(cc) or "no free objects: no cross-camera distance")
              + f"; variance factor {doc['residuals']['variance_factor']:.2f}")
    for line in target_lines(doc):
        con.print(line)
    print_self_check(doc, con)
    print_residuals(doc, con)
    print_pose_check(doc, con)
    print_noise_estimate(doc, con)
    if doc["unobservable"]:
        con.print("warning: the data cannot determine these directions (the prior decides them):", style="bold yellow")
        for u in doc["unobservable"]:
            con.print(f"  {u['direction']}  ({u['note']})")
            con.print(f"    -> {u['suggestion']}")
    if doc.get("weakly_observable"):
        con.print("warning: the data leave these directions mostly to the prior (posterior/prior σ > 0.2):",
                  style="bold yellow")
        for u in doc["weakly_observable"]:
            con.print(f"  {weak_line(u)}")
    print_warnings(doc, con)
    written = manifest.read(Path(out_dir))
    # what the folder's manifest lists (the figures are inside report.html too)
    first = ("calibration.yaml", "calibrated.urdf", "objects.csv", "report.html")
    names = sorted((f for f in written.files if not f.endswith((".png", ".svg"))) if written is not None else (),
                   key=lambda f: (first.index(f) if f in first else len(first), f))
    con.print(f"wrote {out_dir}/" + (", ".join(names) if names else "calibration.yaml"))


def print_plan(doc: dict[str, Any], out: Path, con: Any) -> None:
    """fgcalib plan: the chosen poses, the σ per axis before/after, the predicted error, what stays unobservable."""
    from rich.table import Table

    p = doc["plan"]
    con.print(f"plan ({p['criterion']}-optimal): {p['added']} poses of {p['feasible']} feasible "
              f"({p['candidates']} candidates); {p['self_collision']}")
    t = Table(title="poses to record, best first")
    for col in ("#", "name", *doc["joints"], "gain"):
        t.add_column(col, justify="left" if col == "name" else "right")
    for pose in doc["poses"]:
        t.add_row(str(pose["rank"]), pose["name"], *(f"{pose['joints'][j]:+.3f}" for j in doc["joints"]),
                  f"{pose['gain']:.3g}")
    con.print(t)
    for pose in doc["poses"]:
        if "objects" in pose:  # fgcalib plan --objects: where to put them (base frame, m)
            where = ", ".join(f"{o['label']} ({o['xyz'][0]:.3f}, {o['xyz'][1]:.3f})" for o in pose["objects"])
            con.print(f"pose {pose['rank']}: objects at {where}")
    s = Table(title="predicted sigma (mm or mrad)")
    for col in ("axis", "before", "after", "after/before"):
        s.add_column(col, justify="left" if col == "axis" else "right")
    for name, row in doc["sigma"].items():
        b, a = 1000.0 * row["before"], 1000.0 * row["after"]
        s.add_row(name, f"{b:.3g}", f"{a:.3g}", f"{a / b:.2f}" if b > 0 else "-")
    con.print(s)
    e = doc["predicted_error_mm"]
    con.print(f"predicted cross-camera error from the calibration: {e['before']:.2f} mm -> {e['after']:.2f} mm")
    for u in doc["unobservable"]:
        con.print(f"still unobservable: {u['direction']} ({u['note']}); {u['fix']}")
    con.print(f"wrote {out}")


def print_warnings(doc: dict[str, Any], con) -> None:
    """calibration.yaml's ``warnings`` (bounds that pin the solution, a poor fit), one line each."""
    for w in doc.get("warnings") or []:
        con.print(f"warning: {w}", style="bold yellow")


def print_fleet(res: Any, con) -> None:
    """``fgcalib fleet``'s summary (fleet.FleetResult): one row per robot."""
    from rich.table import Table

    def mm(v: float | None) -> str:
        return "—" if v is None else f"{v * 1000:.1f}"

    t = Table(title=f"fleet: {len(res.robots)} robots on {res.engine}")
    for col in ("robot", "status", "verdict", "held-out mm", "after mm", "iterations", "time s"):
        t.add_column(col, justify="left" if col in ("robot", "status", "verdict") else "right")
    for r in res.robots:
        status = r.status if r.status == "ok" else f"failed: {r.message}"
        # the headline's first finding (the accuracy); the whole headline is in fleet.yaml and the robot's folder
        mark = "" if r.verdict_ok is None else ("ok: " if r.verdict_ok else "needs attention: ")
        t.add_row(r.name, status, mark + r.verdict.split("; ")[0], mm(r.held_out_median), mm(r.cross_camera_after),
                  "—" if r.iterations is None else str(r.iterations), f"{r.time_s:.1f}")
    con.print(t)
    con.print(f"wrote {res.out}")


def print_verdict(doc: dict[str, Any], con) -> None:
    """The verdict, read first: built from the document itself, so that an older calibration.yaml (no
    ``verdict`` block) gets one too."""
    v = verdict.verdict(doc)
    # soft_wrap: one line each, however wide (the terminal wraps it; a log keeps it whole)
    con.print(("verdict: " if v.ok else "verdict (needs attention): ") + v.headline,
              style="bold green" if v.ok else "bold yellow", soft_wrap=True)
    for line in v.details:
        con.print(f"  - {line}", soft_wrap=True)


def print_inspection(ins, con, topics: list[str]) -> None:
    """Bags one row each (the config's ``topics`` as columns), /tf edges one row each over all bags
    (worst first); the per-bag detail is in --json."""
    from rich.table import Table

    if ins.bags:
        t = Table(title=f"{len(ins.bags)} bag(s): messages per topic ('-': absent)")
        for col in ("bag", "storage", "s", *topics, "other topics"):
            t.add_column(col, justify="left" if col in ("bag", "storage") else "right")
        for b in ins.bags:
            t.add_row(Path(b["path"]).name, b["storage"], f"{b['duration_s']:.1f}",
                      *(str(b["topics"][n]["count"]) if n in b["topics"] else "-" for n in topics),
                      str(len(set(b["topics"]) - set(topics))))
        con.print(t)
    if ins.tf:
        edges: dict[tuple[str, str], dict[str, Any]] = {}
        for r in ins.tf:
            e = edges.setdefault((r["parent"], r["child"]), {**r, "bags": 0, "samples": 0, "worst_bag": r["bag"],
                                                              "max_translation": 0.0, "max_rotation": 0.0,
                                                              "consistent": True})
            e["bags"] += 1
            e["samples"] += r["samples"]
            if (r["max_translation"], r["max_rotation"]) > (e["max_translation"], e["max_rotation"]):
                e["worst_bag"] = r["bag"]
            for k in ("max_translation", "max_rotation"):  # a NaN deviation stays NaN (max() would drop it)
                e[k] = math.nan if math.isnan(e[k]) or math.isnan(r[k]) else max(e[k], r[k])
            e["consistent"] = e["consistent"] and r["consistent"]
            e["mode"] = "/".join(sorted(set(e["mode"].split("/")) | {r["mode"]}))
        t = Table(title=f"URDF vs /tf: largest deviation per edge over {len(ins.bags)} bag(s)")
        for col in ("edge", "joint", "bags", "samples", "mode", "max mm", "max deg", "verdict"):
            t.add_column(col)
        for e in sorted(edges.values(), key=lambda e: (e["consistent"], -e["max_translation"] - e["max_rotation"])):
            verdict = ("consistent" if e["consistent"] else
                       "not in URDF" if e["joint"] is None else
                       f"DEVIATES (worst: {e['worst_bag']})" if e["on_camera_chain"] else
                       f"deviates, off camera chains (worst: {e['worst_bag']})")
            t.add_row(f"{e['parent']} -> {e['child']}", str(e["joint"]), str(e["bags"]), str(e["samples"]),
                      e["mode"], f"{e['max_translation'] * 1000:.2e}", f"{math.degrees(e['max_rotation']):.2e}",
                      verdict)
        con.print(t)
    if ins.data:
        d = ins.data
        con.print(f"scenes {d['scenes']}; detections " + ", ".join(f"{k} {v}" for k, v in d["detections"].items())
                  + f"; views {d['views']}; landmarks {d['landmarks']} ({d['observations']} observations)")
        if d.get("landmark_kinds"):
            con.print("landmark kinds: " + ", ".join(f"{k} {v['landmarks']} ({v['observations']} observations)"
                                                     for k, v in d["landmark_kinds"].items()))
        for reason, n in d["dropped"].items():
            con.print(f"  dropped {n}: {reason}")
        if d.get("joint_jitter"):
            con.print(joint_jitter_line(d["joint_jitter"], d.get("joint_step", {})))
    if ins.observability:
        print_observability(ins.observability, con)
    for n in ins.notes:
        con.print(f"note: {n}")
    for p in ins.problems:
        con.print(f"problem: {p}", style="bold red")
    if not ins.problems:
        con.print("no problems found")


def print_observability(obs, con) -> None:
    unobs = obs.get("unobservable", [])
    if unobs:
        con.print("unobservable directions (the prior alone decides them):", style="bold yellow")
        for u in unobs:
            con.print(f"  {u['direction']}   [{u['note']}]")
            if "suggestion" in u:
                con.print(f"    -> {u['suggestion']}")
            if "effect" in u:
                con.print(f"    effect: {u['effect']}")
    else:
        con.print("every configured parameter axis is observable from this data")
    for u in obs.get("weakly_observable", []):
        con.print(f"  weak: {weak_line(u)}")
    idx = obs.get("indices", {})
    if idx:
        con.print("observability indices: " + ", ".join(f"{k} {v:.3g}" for k, v in idx.items()))


def weak_line(u: dict[str, Any]) -> str:
    """A weakly observable direction on one line: its σ ratio, eigenvalue and effect (results written
    before the effect existed lack it)."""
    effect = f"; {u['effect']}" if "effect" in u else ""
    return (f"{u['direction']} (posterior/prior σ {u['sigma_ratio']:.2f}, eigenvalue {u['eigenvalue']:.3g}"
            f"{effect})")


def print_result(doc, con) -> None:
    from rich.table import Table

    t = Table(title=f"calibration of {doc['robot']['name']} (estimate ± 1σ; m, rad)")
    for col in ("parameter", "axis", "estimate", "sigma", "prior sigma"):
        t.add_column(col, justify="right" if col != "parameter" else "left")
    for r in calibration_file.axis_rows(doc):
        prior = "-" if r["prior_sigma"] is None else f"{r['prior_sigma']:.4g}"
        t.add_row(*r["name"].rsplit(".", 1), f"{r['estimate']:+.5f}", f"{r['sigma']:.5f}", prior)
    # after the table is built: a damaged file is one error line, not a verdict and then the error
    print_verdict(doc, con)
    con.print(t)
    if doc.get("data", {}).get("association"):
        con.print(association_line(doc["data"]["association"]))
    print_observability(doc, con)
    corr = doc.get("correlation", {})
    names, m = corr.get("names", []), corr.get("matrix", [])
    pairs = sorted(((abs(m[i][j]), names[i], names[j], m[i][j]) for i in range(len(names))
                    for j in range(i + 1, len(names))), reverse=True)
    strong = [p for p in pairs if p[0] >= 0.5][:10]
    if strong:
        con.print("strongest correlations:")
        for _, a, b, c in strong:
            con.print(f"  {c:+.3f}  {a} ~ {b}")
    cc = doc.get("cross_camera", {})
    if cc and cross_camera_line(cc):
        con.print(cross_camera_line(cc))
    for line in target_lines(doc):
        con.print(line)
    print_self_check(doc, con)
    print_residuals(doc, con)
    print_noise_estimate(doc, con)
    print_warnings(doc, con)


def print_self_check(doc, con) -> None:
    """The held-out self-check's figures, its reading and the scenes it names (when the run has one): the free
    objects', then the fixed and attached landmarks' (``self_check.targets``)."""
    sc = doc.get("self_check")
    if not sc:
        return
    if "held_out" in sc:
        method = f"{sc['folds']}-fold" if sc["method"] == "k-fold" else sc["method"]
        con.print(f"self-check ({method} over {len(sc['scenes'])} scenes), median / p90: "
                  + "; ".join(f"{name} {sc[k]['median'] * 1000:.1f} / {sc[k]['p90'] * 1000:.1f} mm" for k, name in
                              (("held_out", "held-out"), ("in_sample", "in-sample"), ("nominal", "nominal"))))
        con.print(f"  {sc['reading']}", style=None if sc["generalises"] else "bold yellow")
        for s in sc["scenes"]:
            if s["scene"] in sc["outlier_scenes"]:
                con.print(f"  scene {s['scene']} ({s['bag']}, {s['landmarks']} landmarks): held-out "
                          f"{s['held_out_median'] * 1000:.1f} mm, in-sample {s['in_sample_median'] * 1000:.1f} mm, "
                          f"nominal {s['nominal_median'] * 1000:.1f} mm")
    if sc.get("targets"):
        print_target_check(sc["targets"], con)


TARGET_METHODS = {"k-fold": "{k}-fold over {n} scenes", "leave-one-scene-out": "leave-one-scene-out over {n} scenes",
                  "k-fold-segments": "{k}-fold over the still segments of {n} scene(s)"}


def print_target_check(t: dict[str, Any], con) -> None:
    """``self_check.targets``: per measure the held-out / in-sample / expected / nominal RMS and its reading."""
    how = TARGET_METHODS.get(t["method"], t["method"]).format(k=t["folds"], n=len(t.get("scenes") or []))
    figures = [f"{verdict.MEASURE_NAMES.get(name, name)} {m['held_out']['rms']:.3g} / {m['in_sample']['rms']:.3g} / "
               f"{m['expected_rms']:.3g} / {m['nominal']['rms']:.3g} {m['unit']}" for name, m in t["measures"].items()]
    con.print(f"self-check of the landmarks ({how}), RMS held-out / in-sample / expected / nominal: "
              + "; ".join(figures), soft_wrap=True)
    for m in t["measures"].values():
        good = m["fits"] and not m["overfits"] and not m["outlier_scenes"]
        con.print(f"  {m['reading']}", style=None if good else "bold yellow")
    for s in t.get("scenes") or []:
        if s["scene"] in t["outlier_scenes"]:
            con.print(f"  scene {s['scene']} ({s['bag']}, {s['observations']} observations): held-out median "
                      + ", ".join(f"{n} {v:.3g}" for n, v in s["held_out_median"].items()) + ", in-sample "
                      + ", ".join(f"{n} {v:.3g}" for n, v in s["in_sample_median"].items()))


def print_noise_estimate(doc, con) -> None:
    """calibration.yaml's ``noise_estimate`` (noise.estimate), one line per camera."""
    est = doc.get("noise_estimate")
    if not est:
        return
    con.print(f"noise estimated from the data ({est['rounds']} estimates, "
              f"{'converged' if est['converged'] else 'NOT converged: last change ' + format(est['change'], '.1%')}):",
              style=None if est["converged"] else "bold yellow")

    def mm(x: dict[str, float]) -> str:
        return f"{x['value'] * 1000:.2f} ± {x['se'] * 1000:.2f} mm"

    def share(x: dict[str, float]) -> str:
        return f"{x['value']:.2f} ± {x['se']:.2f}"

    for name, c in est["per_camera"].items():
        if not c["estimated"]:
            con.print(f"  {name}: as configured (its noise.estimate is false)")
            continue
        if c.get("kind") == "pixel":  # a 2-D camera (result files before it existed: 3-D cameras only)
            px = c["pixel_sigma"], c["pixel_view_sigma"]
            con.print(f"  {name} ({c['views']} 2-D views): pixel σ per frame {px[0]['value']:.3f} ± "
                      f"{px[0]['se']:.3f} px, per view {px[1]['value']:.3f} ± {px[1]['se']:.3f} px", soft_wrap=True)
            continue
        if c.get("kind") == "pose":
            pos, rot = c["pose_position"], c["pose_rotation"]
            con.print(f"  {name} ({c['views']} pose views): position σ {mm(pos)}, rotation σ "
                      f"{rot['value'] * 1000:.3f} ± {rot['se'] * 1000:.3f} mrad", soft_wrap=True)
            continue
        con.print(f"  {name} ({c['views']} views, along the ray at {c['range_m']:.2f} m): i.i.d. σ per frame "
                  f"{mm(c['iid_sigma_along'])} along, {mm(c['iid_sigma_across'])} across; static σ per view "
                  f"{mm(c['static_sigma_along'])} along, {mm(c['static_sigma_across'])} across; static share "
                  f"{share(c['static_share_along'])} along, {share(c['static_share_across'])} across", soft_wrap=True)


def print_pose_check(doc, con) -> None:
    """The held-out check of the pose views (``fgcalib run --pose-folds``), when the run has one."""
    pc = doc.get("pose_check")
    if not pc:
        return
    pos, ang = pc["position_mm"], pc["orientation_deg"]
    con.print(f"pose check ({pc['folds']}-fold, {pc['layout']}, {pc['views']} poses held out): position mean "
              f"{pos['mean']:.3f} mm (95% {pos['p95']:.3f}), orientation mean {ang['mean']:.4f}° "
              f"(95% {ang['p95']:.4f})")


def print_residuals(doc, con) -> None:
    """Per-camera residuals and the robust kernel's work (results written before they existed lack them)."""
    res = doc.get("residuals", {})
    if res.get("per_camera"):
        con.print("residual RMS per camera: " + ", ".join(
            f"{name} {c['rms'] * 1000:.1f} mm ({c['whitened_rms']:.2f} σ"
            + (f": {c['whitened_rms_along_ray']:.2f} along the ray, {c['whitened_rms_across_ray']:.2f} across"
               if "whitened_rms_along_ray" in c else "") + f"; {c['observations']} views)"
            for name, c in res["per_camera"].items()))
    for name, c in res.get("pose", {}).items():
        pos, ang = c["position_mm"], c["orientation_deg"]
        con.print(f"pose residuals, {name} ({c['observations']} poses): position mean {pos['after']['mean']:.3f} mm "
                  f"(median {pos['after']['median']:.3f}, 95% {pos['after']['p95']:.3f}; before "
                  f"{pos['before']['mean']:.1f}), orientation mean {ang['after']['mean']:.4f}° (median "
                  f"{ang['after']['median']:.4f}, 95% {ang['after']['p95']:.4f}; before {ang['before']['mean']:.2f})")
    if "downweighted" in res and res.get("worst_views"):
        d, w = res["downweighted"], res["worst_views"][0]
        con.print(f"robust kernel down-weighted {d['count']} of {d['of']} views (beyond {d['threshold']:g} σ); "
                  f"worst: {w['camera']} camera, scene {w['scene']}, landmark {w['landmark']} ({w['label']}): "
                  f"{w['whitened_norm']:.1f} σ, {w['residual'] * 1000:.1f} mm")
