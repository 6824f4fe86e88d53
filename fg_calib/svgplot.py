"""Plots as SVG text, numpy only: what report.html draws, in milliseconds, as vector graphics.

matplotlib took ≈ 1.3 s of a 3.5 s demo run for the report's six figures (0.35 s importing it, the rest
laying out and rasterising text); these primitives write the same figures as ``<svg>`` elements the page
holds inline (sharp at any zoom, a tooltip per box and cell, nothing beside the page to lose). Pixel
coordinates, y down; an ``Axes`` maps data coordinates into its box. Text widths are estimated (no font
metrics): ``TEXT_WIDTH`` of the font size per character, a little generous for DejaVu Sans / Arial.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

FONT = "DejaVu Sans, Arial, Helvetica, sans-serif"
TEXT_WIDTH = 0.6  # a character's width / the font size
TEXT = "#222"
GRID = "#e6e6e6"


def esc(s: str) -> str:
    return html.escape(s, quote=True)


def num(v: float) -> str:
    """A pixel coordinate: 0.1 px is below what a screen shows, and keeps the text short."""
    return f"{v:.1f}".rstrip("0").rstrip(".") if abs(v) < 1e7 else f"{v:.0f}"


def points(xs: Sequence[float] | np.ndarray, ys: Sequence[float] | np.ndarray) -> str:
    """Path data through the points (px)."""
    return "M" + "L".join(f"{num(x)} {num(y)}" for x, y in zip(xs, ys))


def text_width(s: str, size: float) -> float:
    return TEXT_WIDTH * size * len(s)


def nice_ticks(lo: float, hi: float, n: int = 5) -> np.ndarray:
    """About ``n`` round values (1, 2, 5 × 10^k steps) within [lo, hi]."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return np.array([lo])
    raw = (hi - lo) / max(n, 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw * 0.999)
    first = math.ceil(lo / step - 1e-9) * step
    ticks = np.arange(first, hi + step * 1e-6, step)
    return np.where(np.abs(ticks) < step * 1e-9, 0.0, ticks)


# a box figure whose nominal values reach beyond this x the calibrated ones draws its values on a log scale:
# on a linear one the calibrated boxes would be flat lines at zero (a positioner 136 mm off, calibrated to 0.5)
LOG_SPAN = 20.0


def wants_log(nominal: Sequence[np.ndarray], others: Sequence[np.ndarray]) -> bool:
    """Whether a box figure of ``nominal`` and the calibrated ``others`` (positive distances) needs a log
    scale: the nominal values' maximum over LOG_SPAN x the others' (both finite and positive)."""
    def top(groups: Sequence[np.ndarray]) -> float:
        vals = [float(np.nanmax(g)) for g in groups if len(g) and np.isfinite(g).any()]
        return max(vals) if vals else float("nan")

    a, b = top(nominal), top(others)
    return bool(math.isfinite(a) and math.isfinite(b) and b > 0 and a > LOG_SPAN * b)


def log_ticks(lo: float, hi: float) -> np.ndarray:
    """The decades 10^k within [lo, hi] (lo > 0), with 2 and 5 between them when there are fewer than 3."""
    ks = range(math.floor(math.log10(lo)), math.ceil(math.log10(hi)) + 1)
    decades = [10.0 ** k for k in ks if lo <= 10.0 ** k <= hi]
    if len(decades) >= 3:
        return np.array(decades)
    return np.array([m * 10.0 ** k for k in ks for m in (1, 2, 5) if lo <= m * 10.0 ** k <= hi])


def tick_labels(ticks: np.ndarray) -> list[str]:
    """As many decimals as the step needs, no more."""
    if len(ticks) < 2:
        return [f"{t:g}" for t in ticks]
    step = float(np.min(np.diff(ticks)))
    decimals = max(0, -math.floor(math.log10(step) + 1e-9)) if step > 0 else 0
    if step > 0 and abs(round(step * 10 ** decimals) - step * 10 ** decimals) > 1e-6:  # a 2.5 step
        decimals += 1
    return [f"{t:.{decimals}f}" for t in ticks]


def marker_path(shape: str, x: float, y: float, r: float) -> str:
    """An SVG path for a matplotlib-style marker at (x, y) px, ``r`` px from centre to edge."""
    pts: list[tuple[float, float]]
    if shape == "o":
        return (f"M{num(x - r)} {num(y)}a{num(r)} {num(r)} 0 1 0 {num(2 * r)} 0"
                f"a{num(r)} {num(r)} 0 1 0 {num(-2 * r)} 0Z")
    if shape == "s":
        pts = [(-r, -r), (r, -r), (r, r), (-r, r)]
    elif shape == "D":
        pts = [(0, -r * 1.2), (r, 0), (0, r * 1.2), (-r, 0)]
    elif shape == "^":
        pts = [(0, -r * 1.15), (r, r * 0.85), (-r, r * 0.85)]
    elif shape == "v":
        pts = [(0, r * 1.15), (r, -r * 0.85), (-r, -r * 0.85)]
    elif shape == ">":
        pts = [(r * 1.15, 0), (-r * 0.85, -r), (-r * 0.85, r)]
    elif shape == "<":
        pts = [(-r * 1.15, 0), (r * 0.85, -r), (r * 0.85, r)]
    elif shape == "P":  # a filled plus
        a = r / 3
        pts = [(-a, -r), (a, -r), (a, -a), (r, -a), (r, a), (a, a), (a, r), (-a, r), (-a, a), (-r, a), (-r, -a),
               (-a, -a)]
    elif shape == "X":  # a filled cross: the plus turned by 45°
        a = r / 3
        plus = [(-a, -r), (a, -r), (a, -a), (r, -a), (r, a), (a, a), (a, r), (-a, r), (-a, a), (-r, a), (-r, -a),
                (-a, -a)]
        c = math.sqrt(0.5)
        pts = [(c * (px - py), c * (px + py)) for px, py in plus]
    else:
        raise ValueError(f"unknown marker {shape!r}")
    return "M" + "L".join(f"{num(x + dx)} {num(y + dy)}" for dx, dy in pts) + "Z"


@dataclass
class Canvas:
    """One figure: ``width`` × ``height`` px, its elements in drawing order."""

    width: float
    height: float
    parts: list[str] = field(default_factory=list)

    def add(self, element: str, tip: str | None = None) -> None:
        """An element; ``tip`` becomes its tooltip (an SVG <title> child)."""
        if tip is not None:
            tag = element[1:element.index(" ")]
            element = element[:-2] + f"><title>{esc(tip)}</title></{tag}>" if element.endswith("/>") else element
        self.parts.append(element)

    def line(self, x1: float, y1: float, x2: float, y2: float, colour: str = TEXT, width: float = 1.0,
             dash: str | None = None, opacity: float | None = None) -> None:
        extra = (f' stroke-dasharray="{dash}"' if dash else "") + (f' stroke-opacity="{opacity}"' if opacity else "")
        self.add(f'<line x1="{num(x1)}" y1="{num(y1)}" x2="{num(x2)}" y2="{num(y2)}" stroke="{colour}" '
                 f'stroke-width="{width}"{extra}/>')

    def path(self, d: str, stroke: str | None = None, fill: str | None = None, width: float = 1.0,
             opacity: float | None = None, stroke_opacity: float | None = None, tip: str | None = None) -> None:
        style = (f' stroke="{stroke}" stroke-width="{width}"' if stroke else "") + f' fill="{fill or "none"}"'
        style += f' fill-opacity="{opacity}"' if opacity is not None else ""
        style += f' stroke-opacity="{stroke_opacity}"' if stroke_opacity is not None else ""
        self.add(f'<path d="{d}"{style}/>', tip)

    def polyline(self, xs: Sequence[float] | np.ndarray, ys: Sequence[float] | np.ndarray, colour: str,
                 width: float = 1.0, opacity: float | None = None) -> None:
        self.path(points(xs, ys), stroke=colour, width=width, stroke_opacity=opacity)

    def rect(self, x: float, y: float, w: float, h: float, fill: str, stroke: str | None = None,
             width: float = 1.0, tip: str | None = None) -> None:
        x, w = (x + w, -w) if w < 0 else (x, w)
        y, h = (y + h, -h) if h < 0 else (y, h)
        edge = f' stroke="{stroke}" stroke-width="{width}"' if stroke else ""
        self.add(f'<rect x="{num(x)}" y="{num(y)}" width="{num(w)}" height="{num(h)}" fill="{fill}"{edge}/>', tip)

    def markers(self, shape: str, xs: Sequence[float] | np.ndarray, ys: Sequence[float] | np.ndarray, r: float,
                fill: str, stroke: str | None = None, width: float = 0.8, tip: str | None = None) -> None:
        """Many markers as one path (one element, however many points)."""
        if len(xs):
            self.path("".join(marker_path(shape, x, y, r) for x, y in zip(xs, ys)), stroke=stroke, fill=fill,
                      width=width, tip=tip)

    def text(self, x: float, y: float, s: str, size: float = 10, anchor: str = "middle", colour: str = TEXT,
             rotate: float = 0, bold: bool = False, baseline: str = "auto") -> None:
        turn = f' transform="rotate({num(rotate)} {num(x)} {num(y)})"' if rotate else ""
        weight = ' font-weight="bold"' if bold else ""
        base = f' dominant-baseline="{baseline}"' if baseline != "auto" else ""
        fill = f' fill="{colour}"' if colour != TEXT else ""
        self.add(f'<text x="{num(x)}" y="{num(y)}" font-size="{size}" text-anchor="{anchor}"{fill}{weight}{base}'
                 f"{turn}>{esc(s)}</text>")

    def svg(self, label: str) -> str:
        """The figure as an inline <svg> (``label`` for screen readers); it scales down with the page."""
        w, h = num(self.width), num(self.height)
        return (f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" '
                f'role="img" aria-label="{esc(label)}" font-family="{FONT}" fill="{TEXT}">'
                f'<rect width="{w}" height="{h}" fill="white"/>{"".join(self.parts)}</svg>')


@dataclass
class Axes:
    """A plotting box (``left``, ``top``, ``width``, ``height`` px) on ``canvas`` with data limits."""

    canvas: Canvas
    left: float
    top: float
    width: float
    height: float
    xlim: tuple[float, float]
    ylim: tuple[float, float]  # with ``log_y``: positive, the values' range (not their logarithms)
    log_y: bool = False

    def x(self, v: float | np.ndarray) -> np.ndarray:
        lo, hi = self.xlim
        return self.left + (np.asarray(v, dtype=np.float64) - lo) / ((hi - lo) or 1.0) * self.width

    def y(self, v: float | np.ndarray) -> np.ndarray:
        lo, hi = self.ylim
        val = np.asarray(v, dtype=np.float64)
        if self.log_y:  # values at or below the range's floor sit on the bottom edge
            lo, hi = math.log10(lo), math.log10(hi)
            val = np.log10(np.maximum(val, 10.0 ** lo))
        return self.top + self.height - (val - lo) / ((hi - lo) or 1.0) * self.height

    @property
    def right(self) -> float:
        return self.left + self.width

    @property
    def bottom(self) -> float:
        return self.top + self.height

    def frame(self) -> None:
        self.canvas.rect(self.left, self.top, self.width, self.height, fill="none", stroke="#444", width=0.8)

    def xticks(self, ticks: Sequence[float] | np.ndarray, labels: Sequence[str] | None = None, size: float = 9,
               grid: bool = False, rotate: bool = False) -> None:
        labels = tick_labels(np.asarray(ticks)) if labels is None else labels
        for t, s in zip(ticks, labels):
            px = float(self.x(t))
            if grid:
                self.canvas.line(px, self.top, px, self.bottom, GRID)
            self.canvas.line(px, self.bottom, px, self.bottom + 4, "#444", 0.8)
            if rotate:
                self.canvas.text(px + size * 0.35, self.bottom + 7, s, size, anchor="end", rotate=-90)
            else:
                self.canvas.text(px, self.bottom + 6 + size, s, size)

    def yticks(self, ticks: Sequence[float] | np.ndarray, labels: Sequence[str] | None = None, size: float = 9,
               grid: bool = False, colours: Sequence[str] | None = None) -> None:
        labels = tick_labels(np.asarray(ticks)) if labels is None else labels
        for k, (t, s) in enumerate(zip(ticks, labels)):
            py = float(self.y(t))
            if grid:
                self.canvas.line(self.left, py, self.right, py, GRID)
            self.canvas.line(self.left - 4, py, self.left, py, "#444", 0.8)
            self.canvas.text(self.left - 6, py + size * 0.35, s, size, anchor="end",
                             colour=colours[k] if colours else TEXT)

    def xlabel(self, s: str, offset: float = 30, size: float = 10) -> None:
        self.canvas.text(self.left + self.width / 2, self.bottom + offset, s, size)

    def ylabel(self, s: str, offset: float = 40, size: float = 10) -> None:
        x, y = self.left - offset, self.top + self.height / 2
        self.canvas.text(x, y, s, size, rotate=-90)

    def title(self, s: str, size: float = 11) -> None:
        self.canvas.text(self.left + self.width / 2, self.top - 8, s, size)


@dataclass(frozen=True)
class LegendItem:
    label: str
    colour: str
    kind: str = "patch"  # "patch" (a filled square), "line", or a marker shape ("o", "^", ...)
    edge: str | None = None


def legend(canvas: Canvas, items: Sequence[LegendItem], right: float, top: float, size: float = 8) -> None:
    """A framed legend whose top-right corner is at (right, top) px."""
    row = size * 1.6
    width = max(text_width(i.label, size) for i in items) + 30
    left = right - width
    canvas.rect(left, top, width, row * len(items) + 6, fill="white", stroke="#ccc", width=0.8)
    for k, item in enumerate(items):
        cy = top + 3 + row * (k + 0.5)
        if item.kind == "patch":
            canvas.rect(left + 6, cy - size / 2, 14, size, fill=item.colour, stroke="#333", width=0.6)
        elif item.kind == "line":
            canvas.line(left + 5, cy, left + 21, cy, item.colour, 1.8)
        else:
            canvas.markers(item.kind, [left + 13], [cy], size * 0.45, fill=item.colour, stroke=item.edge)
        canvas.text(left + 25, cy + size * 0.35, item.label, size, anchor="start")


@dataclass(frozen=True)
class BoxStats:
    """matplotlib's boxplot statistics: quartiles (linear interpolation), whiskers at the furthest data
    within 1.5 IQR of the box, the points beyond them."""

    q1: float
    median: float
    q3: float
    low: float
    high: float
    fliers: np.ndarray

    @classmethod
    def of(cls, data: np.ndarray, whis: float = 1.5) -> BoxStats:
        d = np.asarray(data, dtype=np.float64)
        d = d[np.isfinite(d)]
        q1, median, q3 = (float(v) for v in np.percentile(d, [25, 50, 75]))
        iqr = q3 - q1
        inside = d[(d >= q1 - whis * iqr) & (d <= q3 + whis * iqr)]
        low = float(inside.min()) if len(inside) else q1
        high = float(inside.max()) if len(inside) else q3
        return cls(q1, median, q3, min(low, q1), max(high, q3), d[(d < low) | (d > high)])


def boxplot(ax: Axes, stats: BoxStats, x: float, width: float, colour: str, tip: str) -> None:
    """One box at data x (width in data units): filled box, black median, whiskers with caps, open circles."""
    c = ax.canvas
    x0, x1, xc = float(ax.x(x - width / 2)), float(ax.x(x + width / 2)), float(ax.x(x))
    cap = (x1 - x0) / 4
    for a, b in ((stats.low, stats.q1), (stats.q3, stats.high)):
        c.line(xc, float(ax.y(a)), xc, float(ax.y(b)), "#333", 0.9)
    for v in (stats.low, stats.high):
        c.line(xc - cap, float(ax.y(v)), xc + cap, float(ax.y(v)), "#333", 0.9)
    c.rect(x0, float(ax.y(stats.q3)), x1 - x0, float(ax.y(stats.q1) - ax.y(stats.q3)), fill=colour, stroke="#333",
           width=0.9, tip=tip)
    c.line(x0, float(ax.y(stats.median)), x1, float(ax.y(stats.median)), "black", 1.5)
    if len(stats.fliers):
        c.markers("o", np.full(len(stats.fliers), xc), ax.y(stats.fliers), 2.2, fill="none", stroke="#333")


# ColorBrewer RdGy (11 classes), the stops of matplotlib's "RdGy": reversed, −1 is dark grey and +1 red
RDGY = ("#67001f", "#b2182b", "#d6604d", "#f4a582", "#fddbc7", "#ffffff", "#e0e0e0", "#bababa", "#878787",
        "#4d4d4d", "#1a1a1a")


def rdgy_r(v: float) -> str:
    """The colour of ``v`` in [−1, 1] on RdGy reversed (linear between the stops, as matplotlib's map)."""
    stops = np.array([[int(h[i:i + 2], 16) for i in (1, 3, 5)] for h in RDGY[::-1]], dtype=np.float64)
    t = (min(max(v, -1.0), 1.0) + 1) / 2 * (len(stops) - 1)
    k = min(int(t), len(stops) - 2)
    rgb = stops[k] + (t - k) * (stops[k + 1] - stops[k])
    return "#" + "".join(f"{int(round(c)):02x}" for c in rgb)


def view_basis(azim_deg: float = -60.0, elev_deg: float = 30.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Screen right, screen up and towards-the-viewer unit vectors of an orthographic 3-D view (matplotlib's
    default azimuth and elevation)."""
    a, e = math.radians(azim_deg), math.radians(elev_deg)
    right = np.array([-math.sin(a), math.cos(a), 0.0])
    up = np.array([-math.sin(e) * math.cos(a), -math.sin(e) * math.sin(a), math.cos(e)])
    towards = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    return right, up, towards


def estimate_bars(rows: Sequence[dict]) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, np.ndarray, np.ndarray]:
    """The estimates panel of one unit, the same in report.html and estimates.png: estimates and 2σ
    (×1000: mm or mrad), which rows are unobservable (no bar drawn into the axis limit), the symmetric
    axis limit, and the left/right bar lengths cut at the plot's edges."""
    est = np.array([r["estimate"] for r in rows]) * 1000
    err = 2 * np.array([r["sigma"] for r in rows]) * 1000
    weak = np.array([r["unobservable"] for r in rows])
    span = np.abs(est) + np.where(weak, 0.0, err)
    lim = 1.3 * float(max(np.max(span, initial=0.0), 1e-6))
    return est, err, weak, lim, np.minimum(err, est + lim), np.minimum(err, lim - est)
