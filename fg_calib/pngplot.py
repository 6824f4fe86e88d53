"""The report's figures as PNG files (matplotlib, headless Agg), drawn in a worker process: this module
imports only numpy and the standard library (matplotlib when it draws), so that the worker starts in a
fraction of a second; what it draws comes as plain numbers (report_png builds them from a run).

``Renderer(processes=1)`` starts one worker (``spawn``) at once, which imports matplotlib while the parent
goes on; ``start(data)`` hands it figures, ``finish(data)`` the rest and waits for all: the PNG bytes,
which the caller writes into its staging folder. ``Renderer(processes=0)`` draws in-process. An interrupt
(Ctrl-C, SIGTERM) ends the worker: it ignores SIGINT itself (a terminal's Ctrl-C reaches the whole
process group) and leaving the ``with`` block terminates it, normally or by an exception. A worker that
dies (killed, crashed) is a FigureError, not a wait for a result that cannot come.
"""

from __future__ import annotations

import io
import signal
from dataclasses import dataclass, field
from types import TracebackType
from typing import TYPE_CHECKING, Any

import numpy as np

from fg_calib import interrupts
from fg_calib.errors import FgCalibError
from fg_calib.svgplot import estimate_bars, wants_log

if TYPE_CHECKING:
    from multiprocessing.pool import AsyncResult, Pool

DPI = 90
CAMERA_MARKERS = ("^", "s", "D", "v", "P", "X")
UNOBSERVABLE = "0.6"  # grey: the prior, not the data, decides it


class FigureError(FgCalibError):
    """Drawing the PNG figures failed (a bug, not bad input: the CLI's one internal-error line)."""


@dataclass(frozen=True)
class Series:
    label: str
    colour: str  # #rrggbb


@dataclass(frozen=True)
class Palette:
    """The report's colours (report.BEFORE, AFTER, HELD_OUT), the same in every figure."""

    before: Series
    after: Series
    held_out: Series


@dataclass(frozen=True)
class Boxes:
    """A cross-camera boxplot's numbers: per group name the distances (mm) nominal / calibrated, and the
    held-out ones (mm; an array of distances or a (median, p90 or None) summary)."""

    by: str
    names: list[str]
    before: list[np.ndarray]
    after: list[np.ndarray]
    held: dict[str, np.ndarray | tuple[float, float | None]]
    ylabel: str = "cross-camera distance (mm)"
    title: str = ""  # default: "cross-camera distance per <by>"


@dataclass(frozen=True)
class Scene3d:
    """The calibrated model's points (m): the landmarks, and per camera its name, poses (n x 3), the
    kinematic chains to it (one polyline per pose) and its x axes (one segment per pose)."""

    landmarks: np.ndarray
    cameras: list[tuple[str, np.ndarray, list[np.ndarray], list[np.ndarray]]]
    base_frame: str


@dataclass(frozen=True)
class FigureData:
    """Figures to draw, as plain numbers (pickled to the worker): PNG name -> its data."""

    palette: Palette
    figures: dict[str, Any] = field(default_factory=dict)


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(plt: Any, fig: Any) -> bytes:
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    plt.close(fig)
    return buf.getvalue()


def _legend(ax: Any, series: list[Series], **kw: Any) -> None:
    from matplotlib.patches import Patch

    ax.legend(handles=[Patch(facecolor=s.colour, label=s.label) for s in series], fontsize=8, **kw)


def _boxplots(b: Boxes, pal: Palette) -> bytes:
    plt = _pyplot()
    series = [pal.before, pal.after] + ([pal.held_out] if b.held else [])
    width = 0.8 / len(series)
    fig, ax = plt.subplots(figsize=(max(5, 0.25 * len(series) * len(b.names) + 2.5), 3.5))
    pos = np.arange(len(b.names))
    at = [pos + (k - (len(series) - 1) / 2) * width for k in range(len(series))]
    for k, (s, data) in enumerate(((pal.before, b.before), (pal.after, b.after))):
        ax.boxplot(data, positions=at[k], widths=0.85 * width,
                   patch_artist=True, boxprops={"facecolor": s.colour}, medianprops={"color": "black"})
    colour = pal.held_out.colour
    if b.held:
        shown = [(p, v) for p, n in zip(at[2], b.names) if isinstance(v := b.held.get(n), np.ndarray)]
        if shown:
            ax.boxplot([v for _, v in shown], positions=[p for p, _ in shown], widths=0.85 * width,
                       patch_artist=True, boxprops={"facecolor": colour}, medianprops={"color": "black"})
        for p, n in zip(at[2], b.names):  # a scene summarised by its median (and p90): a marker, a line up
            if isinstance(v := b.held.get(n), tuple):
                median, p90 = v
                if p90 is not None:
                    ax.plot([p, p], [median, p90], color=colour, lw=2)
                ax.plot(p, median, "D", color=colour, markeredgecolor="black")
    ax.set_xticks(pos, b.names)
    ax.set_xlim(-0.6, len(b.names) - 0.4)
    held = [v for v in b.held.values() if isinstance(v, np.ndarray)] if b.held else []
    log = wants_log(b.before, list(b.after) + held)  # as report.box_figure's SVG
    if log:
        ax.set_yscale("log")
    ax.set_ylabel(b.ylabel + (" (log scale)" if log else ""))
    ax.set_title(b.title or f"cross-camera distance per {b.by}")
    _legend(ax, series, loc="upper right")
    return _png(plt, fig)


def _estimates(rows: list[dict[str, Any]], pal: Palette) -> bytes:
    plt = _pyplot()
    panels = [(u, rs) for u in ("m", "rad") if (rs := [r for r in rows if r["unit"] == u])]
    height = 0.32 * max(len(rs) for _, rs in panels) + 1.6
    fig, axes = plt.subplots(1, len(panels), figsize=(5.6 * len(panels), height), squeeze=False)
    for ax, (unit, rs) in zip(axes[0], panels):
        est, err, weak, lim, lo, hi = estimate_bars(rs)
        y = np.arange(len(rs))
        for mask, colour in ((~weak, pal.after.colour), (weak, UNOBSERVABLE)):
            if mask.any():
                ax.errorbar(est[mask], y[mask], xerr=[lo[mask], hi[mask]], fmt="o", capsize=3, color=colour)
        cut = err > np.minimum(lo, hi) + 1e-12
        ax.plot(np.full(int(cut.sum()), lim), y[cut], ">", color=UNOBSERVABLE, clip_on=False)
        ax.plot(np.full(int(cut.sum()), -lim), y[cut], "<", color=UNOBSERVABLE, clip_on=False)
        ax.axvline(0, color="grey", lw=0.5)
        ax.set_xlim(-lim, lim)
        ax.set_yticks(y, [r["name"] + (" *" if r["unobservable"] else "") for r in rs], fontsize=7)
        for label, r in zip(ax.get_yticklabels(), rs):
            label.set_color("0.5" if r["unobservable"] else "black")
        ax.set_xlabel(f"estimate ± 2σ ({'mm' if unit == 'm' else 'mrad'})")
    if any(r["unobservable"] for r in rows):
        fig.suptitle("* on an unobservable direction (the prior decides it); ▸ ±2σ beyond the plot", fontsize=9)
    return _png(plt, fig)


def _correlation(data: tuple[list[str], np.ndarray], pal: Palette) -> bytes:
    names, c = data
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(0.3 * len(names) + 2.5, 0.3 * len(names) + 2))
    im = ax.imshow(c, vmin=-1, vmax=1, cmap="RdGy_r")  # red / grey: blue / orange are the palette's
    ax.set_xticks(range(len(names)), names, rotation=90, fontsize=6)
    ax.set_yticks(range(len(names)), names, fontsize=6)
    fig.colorbar(im, ax=ax, shrink=0.8)
    return _png(plt, fig)


def _residuals(data: tuple[np.ndarray, np.ndarray], pal: Palette) -> bytes:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5, 3))
    hi = max(float(np.percentile(data[0], 99)), 1e-3)
    bins = np.linspace(0, hi, 40)
    for s, r in zip((pal.before, pal.after), data):
        # a light fill where they overlap, the outline in the palette's own colour
        ax.hist(r, bins=bins, histtype="stepfilled", alpha=0.3, color=s.colour)
        ax.hist(r, bins=bins, histtype="step", lw=1.6, color=s.colour, label=s.label)
    ax.set_xlabel("observation residual (mm)")
    ax.set_ylabel("observations")
    ax.legend(fontsize=8)
    return _png(plt, fig)


def _scene3d(s: Scene3d, pal: Palette) -> bytes:
    plt = _pyplot()
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    fig = plt.figure(figsize=(5, 5))
    ax = fig.add_subplot(projection="3d")
    pts = s.landmarks
    ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=8, c="0.25", label="landmarks")
    for c, (name, p, chains, axes) in enumerate(s.cameras):
        # one artist per kind and camera, not per pose: drawing time grows with artists, not points
        ax.add_collection3d(Line3DCollection(chains, colors="grey", linewidths=0.6, alpha=0.6))
        ax.add_collection3d(Line3DCollection(axes, colors=pal.after.colour, linewidths=1))
        ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=20, marker=CAMERA_MARKERS[c % len(CAMERA_MARKERS)],
                   c=pal.after.colour, depthshade=False, label=f"{name} camera")
    ax.scatter(0, 0, 0, c="k", s=30, label=s.base_frame)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(fontsize=7)
    return _png(plt, fig)


DRAW: dict[str, Any] = {"cross_camera_per_scene.png": _boxplots, "cross_camera_per_group.png": _boxplots,
                        "residuals.png": _residuals, "estimates.png": _estimates, "correlation.png": _correlation,
                        "scene3d.png": _scene3d,
                        # the fixed and attached landmarks' per-scene boxes, one per measure (report.target_boxes)
                        **{f"target_residuals_{m}.png": _boxplots
                           for m in ("point_mm", "pixel_px", "position_mm", "orientation_deg")}}


def draw(data: FigureData) -> dict[str, bytes]:
    """PNG name -> the PNG file's bytes (run in the worker, or in-process)."""
    return {name: DRAW[name](d, data.palette) for name, d in data.figures.items()}


STOP = (signal.SIGINT, signal.SIGTERM)


def _worker_init() -> None:
    # the parent decides on an interrupt (it terminates us, with SIGTERM); a terminal's Ctrl-C, sent to
    # the whole process group, is ignored. Both were blocked since the worker was spawned (Renderer): a
    # Ctrl-C meanwhile is pending, and discarded by SIG_IGN before they are unblocked
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP)
    _pyplot()  # import matplotlib while the parent still computes


class Renderer:
    """Draws the PNGs, in one worker process (``processes=1``) or in-process (``processes=0``).

    ``start(early)`` hands the worker figures at once; ``finish(late)`` the rest and waits for all of
    them; leaving the ``with`` block (normally, by an error or an interrupt) ends the worker."""

    def __init__(self, processes: int = 1) -> None:
        self.pool: Pool | None = None
        self.workers: list[Any] = []  # multiprocessing Process objects
        self.pending: list[AsyncResult[dict[str, bytes]]] = []
        self.done: frozenset[str] = frozenset()
        if processes:
            import multiprocessing
            from multiprocessing import resource_tracker

            context = multiprocessing.get_context("spawn")
            # the resource tracker, started by the first spawn, *unblocks* SIGINT and SIGTERM in the thread
            # that starts it once it runs: started before the mask below, it cannot undo it for the worker
            resource_tracker.ensure_running()
            try:
                # an interrupt while the worker starts would cut its start-up data short (the worker then
                # prints a traceback): it waits (shielded) and is raised after the block, the worker ended
                with interrupts.shielded():
                    # blocked, not ignored, while spawning: the worker inherits the mask, so that a Ctrl-C
                    # during its start-up does not raise there (_worker_init); here it is only deferred
                    blocked = hasattr(signal, "pthread_sigmask")
                    before = signal.pthread_sigmask(signal.SIG_BLOCK, STOP) if blocked else set()
                    try:
                        self.pool = context.Pool(1, initializer=_worker_init)
                        # the worker as started: a Pool replaces a worker that dies and forgets its task,
                        # whose result would then never come (finish watches these instead)
                        self.workers = list(getattr(self.pool, "_pool", []))
                    finally:
                        if blocked:
                            signal.pthread_sigmask(signal.SIG_SETMASK, before)
            except BaseException:
                self.close()
                raise

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, kind: type[BaseException] | None, err: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        if self.pool is not None:
            self.pool.terminate()
            self.pool.join()
            self.pool = None

    def start(self, data: FigureData) -> None:
        if self.pool is not None:
            self.pending.append(self.pool.apply_async(draw, (data,)))
            self.done |= data.figures.keys()

    def finish(self, data: FigureData) -> dict[str, bytes]:
        """Every PNG: those started and ``data``'s. Raises FigureError when the worker failed."""
        if self.pool is None:
            return draw(data)
        self.start(data)
        out: dict[str, bytes] = {}
        try:
            for r in self.pending:
                while not r.ready():  # wait in short steps: an interrupt is raised between them
                    r.wait(0.05)
                    dead = [w for w in self.workers if w.exitcode is not None]
                    if dead and not r.ready():
                        code = dead[0].exitcode
                        how = f"killed by signal {-code}" if code < 0 else f"exit code {code}"
                        raise FigureError(f"the PNG worker process ended while drawing ({how}; out of memory, or "
                                          "a crash in matplotlib): rerun, or use --no-report")
                out.update(r.get())
        except FigureError:
            raise
        except Exception as err:
            raise FigureError(f"drawing the PNG figures failed ({type(err).__name__}: {err})") from err
        finally:
            self.pending = []
        return out
