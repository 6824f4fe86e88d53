"""report.html and its PNG plots (matplotlib, headless): the thesis's figures and ours.

Read at a glance (docs/outputs.md, "report.html"): the verdict first, then the figures with captions,
then the tables. One palette for every figure (BEFORE, AFTER, HELD_OUT), so that a colour means the same
thing everywhere. The page is one self-contained file (the PNGs embedded as data URIs) that can be
mailed; the PNGs are written beside it too.
"""

from __future__ import annotations

import base64
import html
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fg_calib import calibration_file, noise_model, verdict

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
UNOBSERVABLE = "0.6"  # grey: the prior, not the data, decides it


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


def _legend(ax: Any, series: list[Series], **kw: Any) -> None:
    from matplotlib.patches import Patch

    ax.legend(handles=[Patch(facecolor=s.colour, label=s.label) for s in series], fontsize=8, **kw)


def boxplots(run: RunResult, doc: dict[str, Any], path: Path, by: str) -> None:
    """Per scene (or group): nominal / calibrated in-sample / held out (with a self-check)."""
    plt = pyplot()
    prep = run.prepared
    groups: dict[str, list[int]] = {}
    index: dict[str, int] = {}
    for i, lm in enumerate(prep.assoc.landmarks):
        scene = prep.data.scenes[lm.scene]
        key = f"s{scene.index}" if by == "scene" else (scene.group or "all")
        groups.setdefault(key, []).append(i)
        index[key] = scene.index
    names = sorted(groups, key=lambda k: (len(k), k))
    held = held_out_groups(run, doc, groups, index, by)
    series = [BEFORE, AFTER] + ([HELD_OUT] if held else [])
    width = 0.8 / len(series)
    fig, ax = plt.subplots(figsize=(max(5, 0.25 * len(series) * len(names) + 2.5), 3.5))
    pos = np.arange(len(names))
    at = [pos + (k - (len(series) - 1) / 2) * width for k in range(len(series))]
    for k, (s, data) in enumerate(((BEFORE, run.cross_before), (AFTER, run.cross_after))):
        ax.boxplot([data[groups[n]] * 1000 for n in names], positions=at[k], widths=0.85 * width,
                   patch_artist=True, boxprops={"facecolor": s.colour}, medianprops={"color": "black"})
    if held:
        boxes = [(p, v) for p, n in zip(at[2], names) if isinstance(v := held.get(n), np.ndarray)]
        if boxes:
            ax.boxplot([v * 1000 for _, v in boxes], positions=[p for p, _ in boxes], widths=0.85 * width,
                       patch_artist=True, boxprops={"facecolor": HELD_OUT.colour}, medianprops={"color": "black"})
        for p, n in zip(at[2], names):  # a scene summarised by its median (and p90): a marker, a line up
            if isinstance(v := held.get(n), tuple):
                median, p90 = v
                if p90 is not None:
                    ax.plot([p, p], [median * 1000, p90 * 1000], color=HELD_OUT.colour, lw=2)
                ax.plot(p, median * 1000, "D", color=HELD_OUT.colour, markeredgecolor="black")
    ax.set_xticks(pos, names)
    ax.set_xlim(-0.6, len(names) - 0.4)
    ax.set_ylabel("cross-camera distance (mm)")
    ax.set_title(f"cross-camera distance per {by}")
    _legend(ax, series, loc="upper right")
    save(plt, fig, path)


WEAK_ROW = ' class="weak"'


def _estimates(doc: dict[str, Any], path: Path) -> None:
    """Translations (mm) and angles (mrad) on their own axes. Axes on an unobservable direction are grey
    and starred; their ±2σ (nearly the prior's) is cut at the observable ones' range, the cut ends marked."""
    plt = pyplot()
    rows = calibration_file.axis_rows(doc)
    panels = [(u, rs) for u in ("m", "rad") if (rs := [r for r in rows if r["unit"] == u])]
    height = 0.32 * max(len(rs) for _, rs in panels) + 1.6
    fig, axes = plt.subplots(1, len(panels), figsize=(5.6 * len(panels), height), squeeze=False)
    for ax, (unit, rs) in zip(axes[0], panels):
        est = np.array([r["estimate"] for r in rs]) * 1000
        err = 2 * np.array([r["sigma"] for r in rs]) * 1000
        weak = np.array([r["unobservable"] for r in rs])
        span = np.abs(est) + np.where(weak, 0.0, err)
        lim = 1.3 * float(max(np.max(span, initial=0.0), 1e-6))
        lo, hi = np.minimum(err, est + lim), np.minimum(err, lim - est)  # bars stop at the plot's edges
        y = np.arange(len(rs))
        for mask, colour in ((~weak, AFTER.colour), (weak, UNOBSERVABLE)):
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
    save(plt, fig, path)


def correlation_matrix(doc: dict[str, Any]) -> tuple[list[str], np.ndarray]:
    """What correlation.png draws: calibration.yaml's correlation (a hold-mode recalibration's includes
    the held parameters, as its covariance does)."""
    corr = doc["correlation"]
    return list(corr["names"]), np.asarray(corr["matrix"], dtype=np.float64)


def plot_correlation(names: list[str], c: np.ndarray, path: Path) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(0.3 * len(names) + 2.5, 0.3 * len(names) + 2))
    # red / grey, not blue / orange: those are the palette's calibrated / nominal
    im = ax.imshow(c, vmin=-1, vmax=1, cmap="RdGy_r")
    ax.set_xticks(range(len(names)), names, rotation=90, fontsize=6)
    ax.set_yticks(range(len(names)), names, fontsize=6)
    fig.colorbar(im, ax=ax, shrink=0.8)
    save(plt, fig, path)


def _residuals(run: RunResult, path: Path) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 3))
    hi = max(float(np.percentile(run.residual_before, 99)) * 1000, 1e-3)
    bins = np.linspace(0, hi, 40)
    for s, r in ((BEFORE, run.residual_before), (AFTER, run.residual_after)):
        # a light fill where they overlap, the outline in the palette's own colour
        ax.hist(r * 1000, bins=bins, histtype="stepfilled", alpha=0.3, color=s.colour)
        ax.hist(r * 1000, bins=bins, histtype="step", lw=1.6, color=s.colour, label=s.label)
    ax.set_xlabel("observation residual (mm)")
    ax.set_ylabel("observations")
    ax.legend(fontsize=8)
    save(plt, fig, path)


CAMERA_MARKERS = ("^", "s", "D", "v", "P", "X")



def _scene3d(run: RunResult, path: Path) -> None:
    plt = pyplot()
    prep = run.prepared
    fig = plt.figure(figsize=(5, 5))
    ax = fig.add_subplot(projection="3d")
    pts = run.problem.landmark_positions(run.solution.values)
    # all of it the calibrated model (AFTER's colour); cameras told apart by their marker
    ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=8, c="0.25", label="landmarks")
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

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
        if not poses:
            continue
        # one artist per kind and camera, not per pose: drawing time grows with artists, not points
        ax.add_collection3d(Line3DCollection(chains, colors="grey", linewidths=0.6, alpha=0.6))
        ax.add_collection3d(Line3DCollection(axes, colors=AFTER.colour, linewidths=1))
        p = np.array(poses)
        ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=20, marker=CAMERA_MARKERS[c % len(CAMERA_MARKERS)],
                   c=AFTER.colour, depthshade=False, label=f"{cam.name} camera")
    ax.scatter(0, 0, 0, c="k", s=30, label=prep.tree.base_frame)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(fontsize=7)
    save(plt, fig, path)


@dataclass(frozen=True)
class Figure:
    name: str  # the PNG beside report.html
    caption: str  # HTML
    draw: Callable[[Path], None]


def swatch(s: Series) -> str:
    return f'<span class="sw" style="background:{s.colour}"></span>{html.escape(s.label)}'


def figures(run: RunResult, doc: dict[str, Any]) -> list[Figure]:
    per_landmark = held_out_landmarks(run) is not None
    held = ("; " + swatch(HELD_OUT) + ": calibrated on the other scenes, this one left out (the self-check)"
            if per_landmark or held_out_by_scene(doc) else " (no held-out self-check in this result)")
    return [
        Figure("cross_camera_per_scene.png",
               "Cross-camera distance per scene: how far apart the cameras place the same object (mm; boxes: "
               f"quartiles, whiskers 1.5 IQR). {swatch(BEFORE)}; {swatch(AFTER)}{held}.",
               lambda p: boxplots(run, doc, p, "scene")),
        Figure("cross_camera_per_group.png", f"The same per bag group: {swatch(BEFORE)}; {swatch(AFTER)}"
                                             + (f"; {swatch(HELD_OUT)}." if per_landmark else "."),
               lambda p: boxplots(run, doc, p, "group")),
        Figure("residuals.png", "Observation residuals (mm): where a camera saw a landmark against where the "
                                f"model puts it. {swatch(BEFORE)}; {swatch(AFTER)}.",
               lambda p: _residuals(run, p)),
        Figure("estimates.png", f"Estimates ± 2σ ({swatch(AFTER)}), translations in mm, angles in mrad; grey "
                                "and starred: on an unobservable direction (the prior decides it), its bar cut "
                                "at the plot's edge (▸).",
               lambda p: _estimates(doc, p)),
        Figure("correlation.png", "Correlation of the estimates (−1 dark grey … +1 red): strongly correlated "
                                  "axes trade off against each other.",
               lambda p: plot_correlation(*correlation_matrix(doc), p)),
        Figure("scene3d.png", f"The calibrated model in 3-D ({swatch(AFTER)}): each camera per pose (one marker "
                              "per camera) with its x axis, the kinematic chain to it (grey), the landmarks (dark "
                              "grey), the base frame (black).",
               lambda p: _scene3d(run, p)),
    ]


def embedded(path: Path) -> str | None:
    """The PNG as a data URI (the page travels alone); None when nothing was drawn there."""
    if not path.is_file():
        return None
    return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode("ascii")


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
            f"{row(BEFORE, 'nominal')}{row(AFTER, 'in_sample')}{row(HELD_OUT, 'held_out')}</table>")


STYLE = """body{font-family:sans-serif;max-width:1000px;margin:auto;padding:0 12px;color:#222}
td,th{padding:2px 8px;font-size:12px;text-align:right}
td:first-child,th:first-child{text-align:left}tr.weak{color:#888}
.verdict{border-left:6px solid #444;background:#f4f4f4;padding:6px 14px;margin:12px 0}
.verdict.attention{border-left-color:#c00}
.verdict .headline{font-size:17px;font-weight:bold;margin:6px 0}.verdict li{font-size:13px}
.sw{display:inline-block;width:11px;height:11px;margin-right:4px;vertical-align:-1px;border:1px solid #333}
figure{margin:18px 0}figure img{max-width:100%;height:auto;display:block}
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

    rows = "".join(
        f"<tr><td>{html.escape(n)}</td><td>{c['views']}</td><td>{c['range_m']:.2f} m</td>"
        + "".join(f"<td>{mm(c[k])}</td>" for k in ("iid_sigma_along", "iid_sigma_across", "static_sigma_along",
                                                  "static_sigma_across"))
        + f"<td>{share(c['static_share_along'])}</td><td>{share(c['static_share_across'])}</td></tr>"
        if c["estimated"] else f"<tr><td>{html.escape(n)}</td><td colspan=\"9\">as configured</td></tr>"
        for n, c in est["per_camera"].items())
    state = "converged" if est["converged"] else f"not converged (last change {est['change']:.1%})"
    return (f"<h3>Noise estimated from the data</h3><p>{est['rounds']} estimates, {state}. Per frame, the i.i.d. "
            "part (from the frames' scatter within views); per view, the static part (from the residuals); "
            "along the ray at the camera's median range. ± one standard error.</p>"
            "<table><tr><th>camera</th><th>views</th><th>range</th><th>i.i.d. σ along</th><th>i.i.d. σ across</th>"
            "<th>static σ along</th><th>static σ across</th><th>static share along</th><th>static share across</th>"
            f"</tr>{rows}</table>")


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
              f"{down['threshold']:g}).</p>" if down else "")
    residual_html = (f"<h2>Residuals</h2><table><tr><th>camera</th><th>views</th><th>RMS</th>"
                     f"<th>whitened RMS (σ)</th><th>along the ray</th><th>across it</th></tr>{cams}</table>"
                     "<p>Whitened RMS near 1 along the viewing ray and across it: the noise settings fit that camera; "
                     f"a ratio beyond {noise_model.RAY_MISFIT_RATIO:g} is a warning.</p>"
                     f"{kernel}{noise_estimate_html(doc)}<h3>worst views</h3>"
                     f"<table><tr><th>scene</th><th>landmark</th><th>camera</th><th>label</th><th>whitened norm</th>"
                     f"<th>residual</th></tr>{worst}</table>")
    imgs = "".join(f'<figure id="{f.name[:-4]}"><img src="{uri}" alt="{f.name}"><figcaption>{f.caption}'
                   "</figcaption></figure>" for f in figs if (uri := embedded(out / f.name)) is not None)
    robot = html.escape(doc["robot"]["name"])
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>fg_calib report: {robot}</title>
<style>{STYLE}</style>
</head><body><h1>fg_calib calibration report: {robot}</h1>
{verdict_html(doc)}
<p class="key">Colours, the same in every figure: {swatch(BEFORE)} &nbsp; {swatch(AFTER)} &nbsp; {swatch(HELD_OUT)}</p>
<p>{doc['data']['scenes']} scenes, {doc['data']['landmarks']} landmarks, {doc['data']['observations']} observations.
Solver {doc['solver']['method']}: {doc['solver']['status']} after {doc['solver']['iterations']} iterations
({doc['solver']['time_s']:.2f} s). Median cross-camera distance: {cc['before']['median'] * 1000:.1f} mm before,
{cc['after']['median'] * 1000:.1f} mm after (in-sample). Variance factor {doc['residuals']['variance_factor']:.2f}.</p>
{imgs}
{self_check_html(doc)}
<h2>Unobservable directions</h2><ul>{unobs}</ul>
{weak_html}
<h2>Parameters</h2><p>Shrinkage = 1 − posterior σ / prior σ: near 1, the data decided; near 0, the prior did.</p>
<table><tr><th>axis</th><th>estimate</th><th>σ</th><th>prior σ</th><th>shrinkage</th><th></th></tr>{rows}</table>
{residual_html}
</body></html>"""
    (out / "report.html").write_text(page, encoding="utf-8")
