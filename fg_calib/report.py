"""report.html and its SVG figures (svgplot, no matplotlib): the thesis's figures and ours.

Read at a glance (docs/outputs.md, "report.html"): the verdict first, then the figures with captions,
then the tables. One palette for every figure (BEFORE, AFTER, HELD_OUT), so that a colour means the same
thing everywhere. The page is one self-contained file (the figures inline as <svg>) that can be mailed;
each figure is written beside it too, as a standalone .svg. Vector figures written as text take a few
milliseconds where matplotlib takes ≈ 1.3 s (its import and rasterising text): the PNGs of the same
figures are drawn by pngplot in a worker process (report_png). ``pyplot``/``save`` are the
headless-matplotlib switch the experiments' plots use.
"""

from __future__ import annotations

import html
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fg_calib import analysis, calibration_file, noise_model, svgplot, verdict

if TYPE_CHECKING:
    from fg_calib.results import RunResult


@dataclass(frozen=True)
class Series:
    label: str
    colour: str


# Okabe-Ito colours (told apart with the common colour-vision deficiencies)
BEFORE = Series("nominal URDF", "#E69F00")
AFTER = Series("calibrated (in-sample)", "#0072B2")
HELD_OUT = Series("calibrated, scene held out", "#009E73")
UNOBSERVABLE = "#999999"  # grey: the prior, not the data, decides it


def pyplot() -> Any:
    """matplotlib.pyplot on the headless Agg backend (no display on CI or robots)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt

def save(plt: Any, fig: Any, path: Path) -> None:
    """Every figure of the report: laid out, written at one resolution, closed (pyplot keeps figures)."""
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def held_out_by_scene(doc: dict[str, Any]) -> dict[int, np.ndarray | tuple[float, float | None]]:
    """self_check.scenes' held-out cross-camera distances (m) per scene index: the distances when the
    entry lists them (``held_out: [...]``), else its (median, p90) (``held_out: {median, p90}``, or
    ``held_out_median`` and an optional ``held_out_p90``). Empty without a self-check (older results,
    --no-check)."""
    sc = doc.get("self_check")
    out: dict[int, np.ndarray | tuple[float, float | None]] = {}
    for e in (sc.get("scenes") or []) if isinstance(sc, dict) else []:
        if not isinstance(e, dict) or not isinstance(e.get("scene"), int):
            continue
        ho = e.get("held_out")
        if ho is None and isinstance(e.get("held_out_median"), (int, float)):
            ho = {"median": e["held_out_median"], "p90": e.get("held_out_p90")}
        if isinstance(ho, list) and ho:
            out[e["scene"]] = np.asarray(ho, dtype=np.float64)
        elif isinstance(ho, dict) and isinstance(ho.get("median"), (int, float)):
            p90 = ho.get("p90")
            out[e["scene"]] = (float(ho["median"]), float(p90) if isinstance(p90, (int, float)) else None)
        elif isinstance(ho, (int, float)) and not isinstance(ho, bool):
            out[e["scene"]] = (float(ho), None)
    return out


def held_out_landmarks(run: RunResult) -> np.ndarray | None:
    """The run's self-check distances per landmark (m, association order), when the run carries them
    (``RunResult.self_check.held_out_distances``): boxes per scene and per group, not only medians."""
    d = getattr(getattr(run, "self_check", None), "held_out_distances", None)
    if d is None or len(d) != len(run.prepared.assoc.landmarks):
        return None
    return np.asarray(d, dtype=np.float64)


def held_out_groups(run: RunResult, doc: dict[str, Any], groups: dict[str, list[int]], index: dict[str, int],
                    by: str) -> dict[str, np.ndarray | tuple[float, float | None]]:
    """Per box group: the held-out distances (the run's, per landmark), else (per scene) the document's."""
    d = held_out_landmarks(run)
    if d is not None:
        return {n: v for n, i in groups.items() if len(v := d[i][np.isfinite(d[i])])}
    per_scene = held_out_by_scene(doc) if by == "scene" else {}
    return {n: per_scene[index[n]] for n in groups if index[n] in per_scene}


def _write(canvas: svgplot.Canvas, path: Path, label: str) -> None:
    """Every figure of the report: one standalone SVG file (report.html holds the same text inline)."""
    path.write_text(canvas.svg(label), encoding="utf-8")


def _box_tip(name: str, s: Series, b: svgplot.BoxStats, n: int, unit: str = "mm", noun: str = "landmarks") -> str:
    return (f"{name}, {s.label}: median {b.median:.2f} {unit}, quartiles {b.q1:.2f}–{b.q3:.2f} {unit}, "
            f"whiskers {b.low:.2f}–{b.high:.2f} {unit}, {n} {noun}")


def landmark_groups(run: RunResult, by: str) -> tuple[dict[str, list[int]], dict[str, int], list[str]]:
    """The boxplots' boxes: landmark indices per scene (``s3``) or per bag group (``by``), a scene index per
    box, and the boxes in display order (shorter names first, so ``s2`` comes before ``s10``)."""
    prep = run.prepared
    groups: dict[str, list[int]] = {}
    index: dict[str, int] = {}
    for i, lm in enumerate(prep.assoc.landmarks):
        scene = prep.data.scenes[lm.scene]
        key = f"s{scene.index}" if by == "scene" else (scene.group or "all")
        groups.setdefault(key, []).append(i)
        index[key] = scene.index
    return groups, index, sorted(groups, key=lambda k: (len(k), k))


def boxplots(run: RunResult, doc: dict[str, Any], path: Path, by: str) -> None:
    """Per scene (or group): nominal / calibrated in-sample / held out (with a self-check)."""
    groups, index, names = landmark_groups(run, by)
    held = held_out_groups(run, doc, groups, index, by)
    box_figure(path, names, [np.asarray(run.cross_before[groups[n]], dtype=np.float64) * 1000 for n in names],
               [np.asarray(run.cross_after[groups[n]], dtype=np.float64) * 1000 for n in names],
               {n: v * 1000 if isinstance(v, np.ndarray) else (v[0] * 1000, None if v[1] is None else v[1] * 1000)
                for n, v in held.items()},
               "cross-camera distance (mm)", f"cross-camera distance per {by}")


def box_figure(path: Path, names: list[str], before: list[np.ndarray], after: list[np.ndarray],
               held: dict[str, np.ndarray | tuple[float, float | None]], ylabel: str, title: str, unit: str = "mm",
               noun: str = "landmarks") -> None:
    """Boxes per name: nominal / calibrated in-sample / held out (values in ``unit``; a held-out name known only by
    its median and p90: a marker and a line up)."""
    series = [BEFORE, AFTER] + ([HELD_OUT] if held else [])
    width = 0.8 / len(series)
    pos = np.arange(len(names))
    at = [pos + (k - (len(series) - 1) / 2) * width for k in range(len(series))]
    # (series, x, data) per box; a held-out scene known only by its median (and p90): a marker
    boxes: list[tuple[Series, float, str, np.ndarray]] = []
    for k, (s, data) in enumerate(((BEFORE, before), (AFTER, after))):
        boxes += [(s, float(x), n, d) for x, n, d in zip(at[k], names, data)]
    marks: list[tuple[float, float, float | None]] = []
    if held:
        for x, n in zip(at[2], names):
            v = held.get(n)
            if isinstance(v, np.ndarray):
                boxes.append((HELD_OUT, float(x), n, v))
            elif isinstance(v, tuple):
                marks.append((float(x), v[0], v[1]))
    stats = [(s, x, n, svgplot.BoxStats.of(d), int(np.isfinite(d).sum())) for s, x, n, d in boxes
             if np.isfinite(d).any()]
    top = max([b.high for *_, b, _ in stats] + [float(b.fliers.max()) for *_, b, _ in stats if len(b.fliers)]
              + [m for _, med, p90 in marks for m in (med, p90) if m is not None] + [1e-3])
    label_w = max(svgplot.text_width(n, 9) for n in names)
    plot_w = max(450, 22.5 * len(series) * len(names) + 225) - 75  # the old figure's width at 90 dpi
    rotate = label_w > 0.9 * plot_w / len(names)
    canvas = svgplot.Canvas(plot_w + 75, 315 + (label_w if rotate else 0))
    xlim = (-0.6, len(names) - 0.4)
    if svgplot.wants_log(before, after + [v for v in held.values() if isinstance(v, np.ndarray)]):
        positive = [v for *_, b, _ in stats for v in (b.low, *b.fliers) if v > 0] + [m for _, m, _ in marks if m > 0]
        ylim = (0.8 * min(positive), 1.25 * top)
        ax = svgplot.Axes(canvas, 60, 26, plot_w, 315 - 26 - 45, xlim, ylim, log_y=True)
        ticks = svgplot.log_ticks(*ylim)
        ax.yticks(ticks, [f"{t:g}" for t in ticks], grid=True)
        ylabel += " (log scale)"
    else:
        ax = svgplot.Axes(canvas, 60, 26, plot_w, 315 - 26 - 45, xlim, (0.0, 1.05 * top))
        ax.yticks(svgplot.nice_ticks(0.0, 1.05 * top), grid=True)
    for s, x, n, b, count in stats:
        svgplot.boxplot(ax, b, x, 0.85 * width, s.colour, _box_tip(n, s, b, count, unit, noun))
    for x, median, p90 in marks:
        if p90 is not None:
            canvas.line(float(ax.x(x)), float(ax.y(median)), float(ax.x(x)), float(ax.y(p90)), HELD_OUT.colour, 2)
        canvas.markers("D", [float(ax.x(x))], [float(ax.y(median))], 4, fill=HELD_OUT.colour, stroke="black",
                       tip=f"{HELD_OUT.label}: median {median:.2f} {unit}"
                           + ("" if p90 is None else f", p90 {p90:.2f} {unit}"))
    ax.frame()
    ax.xticks(pos, names, rotate=rotate)
    ax.ylabel(ylabel)
    ax.title(title)
    svgplot.legend(canvas, [svgplot.LegendItem(s.label, s.colour) for s in series], ax.right - 6, ax.top + 6)
    _write(canvas, path, title)


# the fixed and attached landmarks' per-scene figures: one per measure (analysis.MEASURES)
TARGET_FIGURE = "target_residuals_{}"
TARGET_LABELS = {"point_mm": ("distance of a target point", "mm"), "pixel_px": ("target point reprojection", "px"),
                 "position_mm": ("target pose position difference", "mm"),
                 "orientation_deg": ("target pose orientation difference", "deg")}


@dataclass(frozen=True)
class TargetBoxes:
    """One measure's per-scene boxes (in its unit): names ``s<index>``, nominal, in-sample, held out."""

    measure: str
    unit: str
    names: list[str]
    before: list[np.ndarray]
    after: list[np.ndarray]
    held: dict[str, np.ndarray | tuple[float, float | None]]

    @property
    def ylabel(self) -> str:
        return f"{TARGET_LABELS.get(self.measure, (self.measure, ''))[0]} ({self.unit})"

    @property
    def title(self) -> str:
        # short enough for the narrowest figure (one scene); the caption says they are the landmarks'
        return f"{TARGET_LABELS.get(self.measure, (self.measure, ''))[0]} per scene"


def target_boxes(run: RunResult, doc: dict[str, Any]) -> list[TargetBoxes]:
    """Per measure of the fixed and attached landmarks' observations, their errors per scene: nominal and
    in-sample from the run, held out from its target check (each observation), else the document's
    ``self_check.targets.scenes`` medians; [] without such observations."""
    problem = run.problem
    if not problem.targets:
        return []
    before = analysis.target_errors(problem, problem.initial)
    after = analysis.target_errors(problem, run.solution.values)
    prep = run.prepared
    scene = np.array([prep.data.scenes[prep.data.views[v].scene].index for _, v in problem.target_observations])
    check = run.target_check
    listed = ((doc.get("self_check") or {}).get("targets") or {}).get("scenes") or []
    out = []
    for m in analysis.measures_of(problem):
        has = np.isfinite(after[m.name])
        index = sorted(set(scene[has].tolist()))
        names = [f"s{i}" for i in index]
        held: dict[str, np.ndarray | tuple[float, float | None]] = {}
        if check is not None and m.name in check.held_out_errors:
            held = {f"s{i}": check.held_out_errors[m.name][has & (scene == i)] for i in index}
        else:
            held = {f"s{e['scene']}": (float(e["held_out_median"][m.name]), None) for e in listed
                    if isinstance(e, dict) and isinstance(e.get("held_out_median"), dict)
                    and isinstance(e["held_out_median"].get(m.name), (int, float))}
        out.append(TargetBoxes(m.name, m.unit, names, [before[m.name][has & (scene == i)] for i in index],
                               [after[m.name][has & (scene == i)] for i in index], held))
    return out


def target_figures(run: RunResult, doc: dict[str, Any]) -> list[Figure]:
    """The per-scene figures of the fixed and attached landmarks' residuals (one per measure)."""
    held = " (no held-out self-check in this result)"
    out = []
    for b in target_boxes(run, doc):
        caption = (f"Fixed and attached landmarks, {TARGET_LABELS.get(b.measure, (b.measure, ''))[0]} per scene "
                   f"({b.unit}; boxes: quartiles, whiskers 1.5 IQR; per observation between what the camera measured "
                   f"and what the model predicts). {swatch(BEFORE)}; {swatch(AFTER)}"
                   + (f"; {swatch(HELD_OUT)}: calibrated without this observation's fold (the self-check)."
                      if b.held else f"{held}."))
        out.append(Figure(TARGET_FIGURE.format(b.measure) + ".svg", caption, draw_target_boxes(b)))
    return out


def draw_target_boxes(b: TargetBoxes) -> Callable[[Path], None]:
    def draw(path: Path) -> None:
        box_figure(path, b.names, b.before, b.after, b.held, b.ylabel, b.title, b.unit, "observations")
    return draw


WEAK_ROW = ' class="weak"'


def _estimates(doc: dict[str, Any], path: Path) -> None:
    """Translations (mm) and angles (mrad) on their own axes. Axes on an unobservable direction are grey
    and starred; their ±2σ (nearly the prior's) is cut at the observable ones' range, the cut ends marked."""
    rows = calibration_file.axis_rows(doc)
    panels = [(u, rs) for u in ("m", "rad") if (rs := [r for r in rows if r["unit"] == u])]
    starred = any(r["unobservable"] for r in rows)
    n_max = max(len(rs) for _, rs in panels)
    labels = {id(r): r["name"] + (" *" if r["unobservable"] else "") for r in rows}
    label_w = max(svgplot.text_width(s, 8) for s in labels.values()) + 12
    panel_w = 504.0
    top = 30.0 if starred else 12.0
    height = top + 18 * n_max + 12 + 42
    canvas = svgplot.Canvas(panel_w * len(panels), height)
    for p, (unit, rs) in enumerate(panels):
        est, err, weak, lim, lo, hi = svgplot.estimate_bars(rs)
        y = np.arange(len(rs))
        ax = svgplot.Axes(canvas, p * panel_w + label_w, top, panel_w - label_w - 14, 18 * n_max + 12, (-lim, lim),
                          (n_max - 0.5, -0.5))  # the first row on top, as in the table
        ax.xticks(svgplot.nice_ticks(-lim, lim, 6), grid=True)
        canvas.line(float(ax.x(0.0)), ax.top, float(ax.x(0.0)), ax.bottom, "grey", 0.5)
        unit_name = "mm" if unit == "m" else "mrad"
        for k, r in enumerate(rs):
            colour = UNOBSERVABLE if weak[k] else AFTER.colour
            py = float(ax.y(k))
            x0, x1 = float(ax.x(est[k] - lo[k])), float(ax.x(est[k] + hi[k]))
            canvas.line(x0, py, x1, py, colour, 1.3)
            for xe in (x0, x1):
                canvas.line(xe, py - 3, xe, py + 3, colour, 1.3)
            canvas.markers("o", [float(ax.x(est[k]))], [py], 3.5, fill=colour,
                           tip=f"{r['name']}: {est[k]:+.3f} {unit_name} ± {err[k]:.3f} (2σ)")
        cut = err > np.minimum(lo, hi) + 1e-12
        for side, shape in ((lim, ">"), (-lim, "<")):
            canvas.markers(shape, np.full(int(cut.sum()), float(ax.x(side))), ax.y(y[cut]), 4, fill=UNOBSERVABLE)
        ax.frame()
        ax.yticks(y, [labels[id(r)] for r in rs], size=8,
                  colours=["#808080" if r["unobservable"] else "black" for r in rs])
        ax.xlabel(f"estimate ± 2σ ({unit_name})")
    if starred:
        canvas.text(canvas.width / 2, 16, "* on an unobservable direction (the prior decides it); ▸ ±2σ beyond the "
                                         "plot", 9)
    _write(canvas, path, "estimates ± 2σ")


def correlation_matrix(doc: dict[str, Any]) -> tuple[list[str], np.ndarray]:
    """What correlation.svg draws: calibration.yaml's correlation (a hold-mode recalibration's includes
    the held parameters, as its covariance does)."""
    corr = doc["correlation"]
    return list(corr["names"]), np.asarray(corr["matrix"], dtype=np.float64)


def plot_correlation(names: list[str], c: np.ndarray, path: Path) -> None:
    # red / grey, not blue / orange: those are the palette's calibrated / nominal
    cell, size = 16.0, 8
    label_w = max([svgplot.text_width(n, size) for n in names] + [10]) + 8
    n = len(names)
    canvas = svgplot.Canvas(label_w + n * cell + 70, 10 + n * cell + label_w)
    ax = svgplot.Axes(canvas, label_w, 10, n * cell, n * cell, (-0.5, n - 0.5), (n - 0.5, -0.5))
    for i in range(n):
        for j in range(n):
            v = float(c[i, j])
            fill = svgplot.rdgy_r(v) if np.isfinite(v) else "#f0f0f0"
            canvas.rect(ax.left + j * cell, ax.top + i * cell, cell, cell, fill=fill,
                        tip=f"{names[i]} / {names[j]}: {v:+.2f}")
    ax.frame()
    ax.xticks(np.arange(n), names, size=size, rotate=True)
    ax.yticks(np.arange(n), names, size=size)
    # the colour bar: the map's stops as a gradient, ticks at −1 … 1
    bar = svgplot.Axes(canvas, ax.right + 14, ax.top, 12, ax.height, (0, 1), (-1.0, 1.0))
    stops = "".join(f'<stop offset="{k / (len(svgplot.RDGY) - 1):.2f}" stop-color="{h}"/>'
                    for k, h in enumerate(svgplot.RDGY))
    canvas.add(f'<defs><linearGradient id="fg-rdgy" x1="0" y1="0" x2="0" y2="1">{stops}</linearGradient></defs>')
    canvas.rect(bar.left, bar.top, bar.width, bar.height, fill="url(#fg-rdgy)", stroke="#444", width=0.8)
    for t in (-1.0, -0.5, 0.0, 0.5, 1.0):
        py = float(bar.y(t))
        canvas.line(bar.right, py, bar.right + 3, py, "#444", 0.8)
        canvas.text(bar.right + 5, py + 3, f"{t:g}", 8, anchor="start")
    _write(canvas, path, "correlation of the estimates")


def _residuals(run: RunResult, path: Path) -> None:
    hi = max(float(np.percentile(run.residual_before, 99)) * 1000, 1e-3)
    bins = np.linspace(0, hi, 40)
    counts = [(s, np.histogram(np.asarray(r) * 1000, bins=bins)[0]) for s, r in
              ((BEFORE, run.residual_before), (AFTER, run.residual_after))]
    top = 1.05 * max(max(int(h.max()) for _, h in counts), 1)
    canvas = svgplot.Canvas(450, 270)
    ax = svgplot.Axes(canvas, 62, 12, 450 - 62 - 14, 270 - 12 - 45, (0.0, hi), (0.0, top))
    ax.xticks(svgplot.nice_ticks(0.0, hi), grid=True)
    ax.yticks(svgplot.nice_ticks(0.0, top), grid=True)
    xs = ax.x(np.repeat(bins, 2))
    for s, h in counts:
        ys = ax.y(np.concatenate([[0.0], np.repeat(h, 2), [0.0]]))
        # a light fill where they overlap, the outline in the palette's own colour
        canvas.path(svgplot.points(xs, ys) + "Z", fill=s.colour, opacity=0.3)
        canvas.polyline(xs, ys, s.colour, 1.6)
    ax.frame()
    ax.xlabel("observation residual (mm)")
    ax.ylabel("observations", offset=48)
    svgplot.legend(canvas, [svgplot.LegendItem(s.label, s.colour, "line") for s, _ in counts], ax.right - 6,
                   ax.top + 6)
    _write(canvas, path, "observation residuals")


CAMERA_MARKERS = ("^", "s", "D", "v", "P", "X")


def camera_paths(run: RunResult) -> list[tuple[int, str, np.ndarray, list[np.ndarray], np.ndarray]]:
    """Per camera seen in the data: (index, name, its distinct positions (n, 3), the kinematic chain to it at
    each as a polyline through every joint frame, its optical x axis at each as 10 cm segments (n, 2, 3)),
    base frame, m, under the calibration. Both renderings of the 3-D view draw these."""
    prep = run.prepared
    cams: list[tuple[int, str, np.ndarray, list[np.ndarray], np.ndarray]] = []
    for c, cam in enumerate(prep.data.cameras):
        seen = set()
        poses, chains, axes = [], [], []
        for v in (v for v in prep.data.views if v.camera == c):
            key = tuple(np.round(v.q, 3))
            if key in seen:
                continue
            seen.add(key)
            q = dict(zip(cam.joints, v.q))
            t = prep.tree.fk(cam.frame, q, run.offsets)
            poses.append(t[:3, 3])
            # the kinematic chain to the camera: one polyline through every joint frame
            chains.append(np.array([[0.0, 0.0, 0.0]] + [prep.tree.fk(j.child, q, run.offsets)[:3, 3]
                                                        for j in prep.tree.chain(cam.frame)]))
            axes.append(np.stack([t[:3, 3], t[:3, 3] + 0.1 * t[:3, 0]]))
        if poses:
            cams.append((c, cam.name, np.array(poses), chains, np.array(axes)))
    return cams


def _scene3d(run: RunResult, path: Path) -> None:
    """An orthographic view from matplotlib's default angle (azimuth −60°, elevation 30°), equal scale on
    every axis, the data's bounding box with ticks on three of its edges."""
    prep = run.prepared
    pts = np.asarray(run.problem.landmark_positions(run.solution.values), dtype=np.float64).reshape(-1, 3)
    cams = camera_paths(run)
    every = np.vstack([pts, np.zeros((1, 3))] + [np.vstack([p, *ch, a.reshape(-1, 3)]) for _, _, p, ch, a in cams])
    every = every[np.all(np.isfinite(every), axis=1)]
    lo, hi = every.min(axis=0), every.max(axis=0)
    pad = 0.05 * float(max(np.max(hi - lo), 1e-3))
    lo, hi = lo - pad, hi + pad
    right, up, towards = svgplot.view_basis()
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    sx, sy = corners @ right, corners @ up
    size, margin = 450.0, 46.0
    scale = (size - 2 * margin) / float(max(np.ptp(sx), np.ptp(sy), 1e-9))
    cx, cy = (sx.max() + sx.min()) / 2, (sy.max() + sy.min()) / 2

    def px(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
        return size / 2 + (p @ right - cx) * scale, size / 2 - (p @ up - cy) * scale

    canvas = svgplot.Canvas(size, size)
    centre = (lo + hi) / 2
    for a in range(3):  # the box's 12 edges, light
        for b in ((0, 0), (0, 1), (1, 0), (1, 1)):
            e0, e1 = np.empty(3), np.empty(3)
            others = [k for k in range(3) if k != a]
            for k, side in zip(others, b):
                e0[k] = e1[k] = (lo, hi)[side][k]
            e0[a], e1[a] = lo[a], hi[a]
            xs, ys = px(np.stack([e0, e1]))
            canvas.polyline(xs, ys, "#d0d0d0", 0.8)
    # ticks on the edges nearest the viewer: x along y=min z=min, y along x=max z=min, z along x=min y=min
    for a, fixed, name in ((0, {1: lo[1], 2: lo[2]}, "x (m)"), (1, {0: hi[0], 2: lo[2]}, "y (m)"),
                           (2, {0: lo[0], 1: lo[1]}, "z (m)")):
        ticks = svgplot.nice_ticks(float(lo[a]), float(hi[a]), 4)
        mid = np.array([fixed.get(k, (lo[k] + hi[k]) / 2) for k in range(3)])
        mx, my = px(mid)
        ox, oy = px(centre)
        d = np.array([mx[0] - ox[0], my[0] - oy[0]])
        d = d / (float(np.linalg.norm(d)) or 1.0)  # outward, away from the box's centre
        for t, s in zip(ticks, svgplot.tick_labels(ticks)):
            p = mid.copy()
            p[a] = t
            tx, ty = px(p)
            canvas.line(float(tx[0]), float(ty[0]), float(tx[0] + 4 * d[0]), float(ty[0] + 4 * d[1]), "#888", 0.8)
            canvas.text(float(tx[0] + 14 * d[0]), float(ty[0] + 14 * d[1] + 3), s, 7, colour="#555")
        canvas.text(float(mx[0] + 32 * d[0]), float(my[0] + 32 * d[1] + 3), name, 9)
    order = np.argsort(pts @ towards)  # far landmarks first
    lx, ly = px(pts[order])
    canvas.markers("o", lx, ly, 1.8, fill="#404040")
    items = [svgplot.LegendItem("landmarks", "#404040", "o")]
    for c, cam_name, cam_poses, cam_chains, cam_axes in cams:
        # one element per kind and camera, not per pose: the file grows with points, not elements
        canvas.path("".join(svgplot.points(*px(ch)) for ch in cam_chains), stroke="grey", width=0.6,
                    stroke_opacity=0.6)
        canvas.path("".join(svgplot.points(*px(a)) for a in cam_axes), stroke=AFTER.colour, width=1)
        shape = CAMERA_MARKERS[c % len(CAMERA_MARKERS)]
        canvas.markers(shape, *px(cam_poses), 4, fill=AFTER.colour, tip=f"{cam_name} camera, {len(cam_poses)} poses")
        items.append(svgplot.LegendItem(f"{cam_name} camera", AFTER.colour, shape))
    bx, by = px(np.zeros(3))
    canvas.markers("o", bx, by, 3.5, fill="black", tip=prep.tree.base_frame)
    items.append(svgplot.LegendItem(prep.tree.base_frame, "black", "o"))
    svgplot.legend(canvas, items, size - 4, 4, size=7)
    _write(canvas, path, "the calibrated model in 3-D")


@dataclass(frozen=True)
class Figure:
    name: str  # the SVG beside report.html
    caption: str  # HTML
    draw: Callable[[Path], None]


def swatch(s: Series) -> str:
    return f'<span class="sw" style="background:{s.colour}"></span>{html.escape(s.label)}'


# the figures drawn from the free objects only (their cross-camera distances, residuals and positions):
# left out when a run has none (a rig whose cameras see only fixed or attached landmarks)
FREE_ONLY = ("cross_camera_per_scene", "cross_camera_per_group", "residuals", "scene3d")


def drawn(run: RunResult, name: str) -> bool:
    """Whether the figure ``name`` (file name, any extension) is drawn for ``run``."""
    if name.rsplit(".", 1)[0] == "residuals" and not len(run.residual_before):  # only 2-D views: px, not mm
        return False
    return bool(run.prepared.assoc.landmarks) or name.rsplit(".", 1)[0] not in FREE_ONLY


def targets_note(run: RunResult) -> str:
    """Where the observations of fixed and attached landmarks are shown (empty without them)."""
    problem = run.problem
    if not problem.targets:
        return ""
    names = sorted({lm.target or "" for lm in run.prepared.assoc.targets})
    return (f"{len(problem.targets)} observations of fixed or attached landmarks ({', '.join(names)}): their residuals "
            "per scene are the landmark figures; the cross-camera, residual and 3-D figures show the free objects "
            "only" + ("" if run.prepared.assoc.landmarks else " (this run has none, so those figures are left out)")
            + ".")


def pixels_note(run: RunResult) -> str:
    """The 2-D (pixel) observations: their residual RMS per camera (px), which the residuals figure (mm) leaves
    out (empty without them)."""
    problem = run.problem
    if not problem.pixels:
        return ""
    after = problem.pixel_residuals(run.solution.values)
    cams = np.array([run.prepared.data.views[v].camera for _, v in problem.pixel_observations], dtype=int)
    parts = [f"{cam.name} {int((cams == c).sum())} (RMS {float(np.sqrt(np.mean(after[cams == c] ** 2))):.2f} px)"
             for c, cam in enumerate(run.prepared.data.cameras) if (cams == c).any()]
    return (f"{len(problem.pixels)} 2-D (pixel) observations: {', '.join(parts)} after calibrating; the residuals "
            "figure shows the 3-D observations only" + ("" if len(problem.observations) else
                                                         " (this run has none, so it is left out)") + ".")


def figures(run: RunResult, doc: dict[str, Any]) -> list[Figure]:
    free = [f for f in all_figures(run, doc) if drawn(run, f.name)]
    # the landmarks' figures after the free objects' boxplots (first when there are none)
    at = next((i + 1 for i, f in enumerate(free) if f.name.startswith("cross_camera_per_group")), 0)
    return free[:at] + target_figures(run, doc) + free[at:]


def all_figures(run: RunResult, doc: dict[str, Any]) -> list[Figure]:
    per_landmark = held_out_landmarks(run) is not None
    held = ("; " + swatch(HELD_OUT) + ": calibrated on the other scenes, this one left out (the self-check)"
            if per_landmark or held_out_by_scene(doc) else " (no held-out self-check in this result)")
    return [
        Figure("cross_camera_per_scene.svg",
               "Cross-camera distance per scene: how far apart the cameras place the same object (mm; boxes: "
               f"quartiles, whiskers 1.5 IQR). {swatch(BEFORE)}; {swatch(AFTER)}{held}.",
               lambda p: boxplots(run, doc, p, "scene")),
        Figure("cross_camera_per_group.svg", f"The same per bag group: {swatch(BEFORE)}; {swatch(AFTER)}"
                                             + (f"; {swatch(HELD_OUT)}." if per_landmark else "."),
               lambda p: boxplots(run, doc, p, "group")),
        Figure("residuals.svg", "Observation residuals (mm): where a camera saw a landmark against where the "
                                f"model puts it. {swatch(BEFORE)}; {swatch(AFTER)}.",
               lambda p: _residuals(run, p)),
        Figure("estimates.svg", f"Estimates ± 2σ ({swatch(AFTER)}), translations in mm, angles in mrad; grey "
                                "and starred: on an unobservable direction (the prior decides it), its bar cut "
                                "at the plot's edge (▸).",
               lambda p: _estimates(doc, p)),
        Figure("correlation.svg", "Correlation of the estimates (−1 dark grey … +1 red): strongly correlated "
                                  "axes trade off against each other.",
               lambda p: plot_correlation(*correlation_matrix(doc), p)),
        Figure("scene3d.svg", f"The calibrated model in 3-D ({swatch(AFTER)}): each camera per pose (one marker "
                              "per camera) with its x axis, the kinematic chain to it (grey), the landmarks (dark "
                              "grey), the base frame (black).",
               lambda p: _scene3d(run, p)),
    ]


def embedded(path: Path) -> str | None:
    """The figure's <svg> element, to hold inline (the page travels alone); None when nothing was drawn."""
    if not path.is_file():
        return None
    return path.read_text(encoding="utf-8")


def verdict_html(doc: dict[str, Any]) -> str:
    v = verdict.verdict(doc)
    details = "".join(f"<li>{html.escape(d)}</li>" for d in v.details)
    return (f'<section id="verdict" class="verdict {"ok" if v.ok else "attention"}">'
            f'<p class="headline">{"" if v.ok else "<b>Needs attention:</b> "}{html.escape(v.headline)}</p>'
            f"<ul>{details}</ul></section>")


def self_check_html(doc: dict[str, Any]) -> str:
    sc = doc.get("self_check")
    if not isinstance(sc, dict):
        return ""
    targets = target_check_html(sc.get("targets"))
    if "held_out" not in sc:  # a rig with fixed or attached landmarks only
        return f"<h2>Held-out self-check</h2>{targets}"

    def row(series: Series, key: str) -> str:
        b = sc[key] if isinstance(sc.get(key), dict) else {}
        cells = "".join("<td>—</td>" if not isinstance(b.get(k), (int, float)) else f"<td>{b[k] * 1000:.2f} mm</td>"
                        for k in ("median", "p90"))
        return f"<tr><td>{swatch(series)}</td>{cells}</tr>"

    reading = f"<p>{html.escape(str(sc['reading']))}</p>" if sc.get("reading") else ""
    outliers = sc.get("outlier_scenes") or []
    named = (f"<p>Scenes whose left-out error is far above the others': {html.escape(', '.join(map(str, outliers)))}"
             "</p>" if outliers else "")
    how = ", ".join(f"{k} {html.escape(str(sc[k]))}" for k in ("method", "folds") if k in sc)
    return (f"<h2>Held-out self-check</h2>{reading}{named}<table><tr><th>cross-camera distance"
            f"{f' ({how})' if how else ''}</th><th>median</th><th>p90</th></tr>"
            f"{row(BEFORE, 'nominal')}{row(AFTER, 'in_sample')}{row(HELD_OUT, 'held_out')}</table>{targets}")


def target_check_html(t: Any) -> str:
    """``self_check.targets``: per measure its reading, and a table of the RMS nominal / in-sample / held out /
    expected (empty without it)."""
    if not isinstance(t, dict) or not isinstance(t.get("measures"), dict):
        return ""

    def rms(m: dict[str, Any], key: str) -> str:
        v = (m.get(key) or {}).get("rms") if key != "expected_rms" else m.get(key)
        return "—" if not isinstance(v, (int, float)) else f"{v:.3g} {html.escape(str(m.get('unit', '')))}"

    readings = "".join(f"<li>{html.escape(str(m.get('reading', '')))}</li>" for m in t["measures"].values())
    outliers = t.get("outlier_scenes") or []
    named = (f"<p>Scenes whose left-out landmark residuals are far above the others': "
             f"{html.escape(', '.join(map(str, outliers)))}</p>" if outliers else "")
    rows = "".join(f"<tr><td>{html.escape(TARGET_LABELS.get(n, (n, ''))[0])}</td><td>{m.get('observations', '—')}</td>"
                   + "".join(f"<td>{rms(m, k)}</td>" for k in ("nominal", "in_sample", "held_out", "expected_rms"))
                   + "</tr>" for n, m in t["measures"].items())
    how = ", ".join(f"{k} {html.escape(str(t[k]))}" for k in ("method", "folds") if k in t)
    return (f"<h3>Fixed and attached landmarks ({how})</h3><ul>{readings}</ul>{named}<table><tr><th>RMS per "
            f"observation</th><th>observations</th><th>{swatch(BEFORE)}</th><th>{swatch(AFTER)}</th>"
            f"<th>{swatch(HELD_OUT)}</th><th>expected from the noise and the covariance</th></tr>{rows}</table>")


STYLE = """body{font-family:sans-serif;max-width:1000px;margin:auto;padding:0 12px;color:#222}
td,th{padding:2px 8px;font-size:12px;text-align:right}
td:first-child,th:first-child{text-align:left}tr.weak{color:#888}
.verdict{border-left:6px solid #444;background:#f4f4f4;padding:6px 14px;margin:12px 0}
.verdict.attention{border-left-color:#c00}
.verdict .headline{font-size:17px;font-weight:bold;margin:6px 0}.verdict li{font-size:13px}
.sw{display:inline-block;width:11px;height:11px;margin-right:4px;vertical-align:-1px;border:1px solid #333}
figure{margin:18px 0}figure svg{max-width:100%;height:auto;display:block}
figcaption{font-size:13px;color:#333;margin-top:4px}.key{font-size:13px}"""


def ray(c: dict[str, Any], side: str) -> str:
    """A camera's whitened RMS along or across the ray ("—" in a result written before it existed)."""
    v = c.get(f"whitened_rms_{side}_ray")
    return "—" if v is None else f"{v:.2f}"


def noise_estimate_html(doc: dict[str, Any]) -> str:
    """calibration.yaml's ``noise_estimate`` as a table (empty without noise.estimate)."""
    est = doc.get("noise_estimate")
    if not est:
        return ""

    def mm(x: dict[str, float]) -> str:
        return f"{x['value'] * 1000:.2f} ± {x['se'] * 1000:.2f} mm"

    def share(x: dict[str, float]) -> str:
        return f"{x['value']:.2f} ± {x['se']:.2f}"

    def other(c: dict[str, Any]) -> str:  # a 2-D or pose camera: its own two σ's across the table
        if c["kind"] == "pixel":
            a, b = c["pixel_sigma"], c["pixel_view_sigma"]
            text = (f"pixel σ per frame {a['value']:.3f} ± {a['se']:.3f} px, per view {b['value']:.3f} ± "
                    f"{b['se']:.3f} px")
        else:
            a, b = c["pose_position"], c["pose_rotation"]
            text = (f"pose position σ {mm(a)}, rotation σ {b['value'] * 1000:.3f} ± {b['se'] * 1000:.3f} mrad")
        return f"<td colspan=\"7\">{text}</td>"

    rows = "".join(
        (f"<tr><td>{html.escape(n)}</td><td>{c['views']}</td><td>—</td>{other(c)}</tr>"
         if c.get("kind", "point") != "point" else
         f"<tr><td>{html.escape(n)}</td><td>{c['views']}</td><td>{c['range_m']:.2f} m</td>"
         + "".join(f"<td>{mm(c[k])}</td>" for k in ("iid_sigma_along", "iid_sigma_across", "static_sigma_along",
                                                   "static_sigma_across"))
         + f"<td>{share(c['static_share_along'])}</td><td>{share(c['static_share_across'])}</td></tr>")
        if c["estimated"] else f"<tr><td>{html.escape(n)}</td><td colspan=\"9\">as configured</td></tr>"
        for n, c in est["per_camera"].items())
    state = "converged" if est["converged"] else f"not converged (last change {est['change']:.1%})"
    return (f"<h3>Noise estimated from the data</h3><p>{est['rounds']} estimates, {state}. Per frame, the i.i.d. "
            "part (from the frames' scatter within views); per view, the static part (from the residuals); "
            "along the ray at the camera's median range. ± one standard error.</p>"
            "<table><tr><th>camera</th><th>views</th><th>range</th><th>i.i.d. σ along</th><th>i.i.d. σ across</th>"
            "<th>static σ along</th><th>static σ across</th><th>static share along</th><th>static share across</th>"
            f"</tr>{rows}</table>")


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def data_line(doc: dict[str, Any]) -> str:
    """The data's size: scenes, free landmarks and their observations."""
    d = doc["data"]
    return (f"{_count(d['scenes'], 'scene')}, {_count(d['landmarks'], 'landmark')}, "
            f"{_count(d['observations'], 'observation')}.")


def cross_camera_line(cc: dict[str, Any]) -> str:
    """The in-sample median cross-camera distance, before and after (mm), or why there is none."""
    before, after = cc.get("before", {}).get("median"), cc.get("after", {}).get("median")
    if before is None or after is None or not (np.isfinite(before) and np.isfinite(after)):
        return "No free objects seen by two cameras: no cross-camera distance."
    return f"Median cross-camera distance: {before * 1000:.1f} mm before, {after * 1000:.1f} mm after (in-sample)."


def write_report(run: RunResult, doc: dict[str, Any], out: Path) -> None:
    figs = figures(run, doc)
    for f in figs:
        f.draw(out / f.name)
    cc = doc["cross_camera"]
    def cell(v: float | None, unit: str, sign: bool = False) -> str:
        return "—" if v is None else f"{v * 1000:{'+' if sign else ''}.3f} {'mm' if unit == 'm' else 'mrad'}"

    rows = "".join(
        f"<tr{WEAK_ROW if r['unobservable'] else ''}><td>{html.escape(r['name'])}</td>"
        f"<td>{cell(r['estimate'], r['unit'], sign=True)}</td><td>{cell(r['sigma'], r['unit'])}</td>"
        f"<td>{cell(r['prior_sigma'], r['unit'])}</td>"
        f"<td>{'—' if r['shrinkage'] is None else format(r['shrinkage'], '.2f')}</td>"
        f"<td>{'unobservable' if r['unobservable'] else 'held' if r['held'] else ''}</td></tr>"
        for r in calibration_file.axis_rows(doc, radii=True))
    unobs = "".join(f"<li>{html.escape(d['direction'])} — {html.escape(d['note'])}"
                    + (f"<br><b>effect:</b> {html.escape(str(d['effect']))}" if d.get("effect") else "")
                    + (f"<br><b>fix:</b> {html.escape(d['suggestion'])}" if d.get("suggestion") else "") + "</li>"
                    for d in doc["unobservable"]) or "<li>none: the data determines every configured axis</li>"
    weak = "".join(f"<li>{html.escape(d['direction'])}"
                   + (f" (σ ratio {d['sigma_ratio']:.2f})" if isinstance(d.get("sigma_ratio"), float) else "")
                   + f" — {html.escape(str(d.get('note', '')))}"
                   + (f"<br><b>effect:</b> {html.escape(str(d['effect']))}" if d.get("effect") else "")
                   + (f"<br><b>fix:</b> {html.escape(d['suggestion'])}" if d.get("suggestion") else "") + "</li>"
                   for d in doc.get("weakly_observable") or [])
    weak_html = f"<h2>Weakly observable directions</h2><ul>{weak}</ul>" if weak else ""
    res = doc["residuals"]
    cams = "".join(f"<tr><td>{html.escape(n)}</td><td>{c['observations']}</td><td>{c['rms'] * 1000:.2f} mm</td>"
                   f"<td>{c['whitened_rms']:.2f}</td><td>{ray(c, 'along')}</td><td>{ray(c, 'across')}</td></tr>"
                   for n, c in res.get("per_camera", {}).items())
    worst = "".join(f"<tr><td>{w['scene']}</td><td>{w['landmark']}</td><td>{html.escape(w['camera'])}</td>"
                    f"<td>{html.escape(w['label'])}</td><td>{w['whitened_norm']:.1f}</td>"
                    f"<td>{w['residual'] * 1000:.1f} mm</td></tr>" for w in res.get("worst_views", []))
    down = res.get("downweighted")
    kernel = (f"<p>The robust kernel down-weighted {down['count']} of {down['of']} views (whitened norm beyond "
              f"{down['threshold']:g}).</p>" if down and down.get("of") else "")
    per_camera = (f"<table><tr><th>camera</th><th>views</th><th>RMS</th>"
                  f"<th>whitened RMS (σ)</th><th>along the ray</th><th>across it</th></tr>{cams}</table>"
                  "<p>Whitened RMS near 1 along the viewing ray and across it: the noise settings fit that camera; "
                  f"a ratio beyond {noise_model.RAY_MISFIT_RATIO:g} is a warning.</p>" if cams else
                  "<p>No views of free objects: the fixed and attached landmarks' residuals are in their figures above "
                  "and in calibration.yaml's <code>residuals.targets</code>.</p>")
    worst_html = (f"<h3>worst views</h3><table><tr><th>scene</th><th>landmark</th><th>camera</th><th>label</th>"
                  f"<th>whitened norm</th><th>residual</th></tr>{worst}</table>" if worst else "")
    residual_html = f"<h2>Residuals</h2>{per_camera}{kernel}{noise_estimate_html(doc)}{worst_html}"
    imgs = "".join(f'<figure id="{f.name[:-4]}">{svg}<figcaption>{f.caption}</figcaption></figure>'
                   for f in figs if (svg := embedded(out / f.name)) is not None)
    robot = html.escape(doc["robot"]["name"])
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>fg_calib report: {robot}</title>
<style>{STYLE}</style>
</head><body><h1>fg_calib calibration report: {robot}</h1>
{verdict_html(doc)}
<p class="key">Colours, the same in every figure: {swatch(BEFORE)} &nbsp; {swatch(AFTER)} &nbsp; {swatch(HELD_OUT)}</p>
<p>{data_line(doc)} Solver {doc['solver']['method']}: {doc['solver']['status']} after {doc['solver']['iterations']}
iterations ({doc['solver']['time_s']:.2f} s). {cross_camera_line(cc)} Variance factor
{doc['residuals']['variance_factor']:.2f}.</p>
{f"<p>{html.escape(note)}</p>" if (note := targets_note(run)) else ""}
{f"<p>{html.escape(note)}</p>" if (note := pixels_note(run)) else ""}
{imgs}
{self_check_html(doc)}
<h2>Unobservable directions</h2><ul>{unobs}</ul>
{weak_html}
<h2>Parameters</h2><p>Shrinkage = 1 − posterior σ / prior σ: near 1, the data decided; near 0, the prior did.</p>
<table><tr><th>axis</th><th>estimate</th><th>σ</th><th>prior σ</th><th>shrinkage</th><th></th></tr>{rows}</table>
{residual_html}
</body></html>"""
    (out / "report.html").write_text(page, encoding="utf-8")
