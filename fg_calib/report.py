"""report.html and its PNG plots (matplotlib, headless): the thesis's figures and ours."""

from __future__ import annotations

import html
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fg_calib import calibration_file

if TYPE_CHECKING:
    from fg_calib.results import RunResult


def pyplot() -> Any:
    """matplotlib.pyplot on the headless Agg backend (no display on CI or robots)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _boxplots(run: RunResult, path: Path, by: str) -> None:
    plt = pyplot()
    prep = run.prepared
    groups: dict[str, list[int]] = {}
    for i, lm in enumerate(prep.assoc.landmarks):
        scene = prep.data.scenes[lm.scene]
        key = f"s{scene.index}" if by == "scene" else (scene.group or "all")
        groups.setdefault(key, []).append(i)
    names = sorted(groups, key=lambda k: (len(k), k))
    fig, ax = plt.subplots(figsize=(max(5, 0.6 * len(names) + 2), 3.5))
    pos = np.arange(len(names))
    b = [run.cross_before[groups[n]] * 1000 for n in names]
    a = [run.cross_after[groups[n]] * 1000 for n in names]
    ax.boxplot(b, positions=pos - 0.18, widths=0.3, patch_artist=True, boxprops={"facecolor": "#f4a582"})
    ax.boxplot(a, positions=pos + 0.18, widths=0.3, patch_artist=True, boxprops={"facecolor": "#92c5de"})
    ax.set_xticks(pos, names)
    ax.set_ylabel("cross-camera distance (mm)")
    ax.set_title(f"before (orange) / after (blue) calibration, per {by}")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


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
        for mask, colour in ((~weak, "C0"), (weak, "0.6")):
            if mask.any():
                ax.errorbar(est[mask], y[mask], xerr=[lo[mask], hi[mask]], fmt="o", capsize=3, color=colour)
        cut = err > np.minimum(lo, hi) + 1e-12
        ax.plot(np.full(int(cut.sum()), lim), y[cut], ">", color="0.6", clip_on=False)
        ax.plot(np.full(int(cut.sum()), -lim), y[cut], "<", color="0.6", clip_on=False)
        ax.axvline(0, color="grey", lw=0.5)
        ax.set_xlim(-lim, lim)
        ax.set_yticks(y, [r["name"] + (" *" if r["unobservable"] else "") for r in rs], fontsize=7)
        for label, r in zip(ax.get_yticklabels(), rs):
            label.set_color("0.5" if r["unobservable"] else "black")
        ax.set_xlabel(f"estimate ± 2σ ({'mm' if unit == 'm' else 'mrad'})")
    if any(r["unobservable"] for r in rows):
        fig.suptitle("* on an unobservable direction (the prior decides it); ▸ ±2σ beyond the plot", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def correlation_matrix(doc: dict[str, Any]) -> tuple[list[str], np.ndarray]:
    """What correlation.png draws: calibration.yaml's correlation (a hold-mode recalibration's includes
    the held parameters, as its covariance does)."""
    corr = doc["correlation"]
    return list(corr["names"]), np.asarray(corr["matrix"], dtype=np.float64)


def plot_correlation(names: list[str], c: np.ndarray, path: Path) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(0.3 * len(names) + 2.5, 0.3 * len(names) + 2))
    im = ax.imshow(c, vmin=-1, vmax=1, cmap="RdBu_r")
    ax.set_xticks(range(len(names)), names, rotation=90, fontsize=6)
    ax.set_yticks(range(len(names)), names, fontsize=6)
    fig.colorbar(im, ax=ax, shrink=0.8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _residuals(run: RunResult, path: Path) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 3))
    hi = max(float(np.percentile(run.residual_before, 99)) * 1000, 1e-3)
    bins = np.linspace(0, hi, 40)
    ax.hist(run.residual_before * 1000, bins=bins, alpha=0.6, label="before")
    ax.hist(run.residual_after * 1000, bins=bins, alpha=0.6, label="after")
    ax.set_xlabel("observation residual (mm)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _scene3d(run: RunResult, path: Path) -> None:
    plt = pyplot()
    prep = run.prepared
    fig = plt.figure(figsize=(5, 5))
    ax = fig.add_subplot(projection="3d")
    pts = run.problem.landmark_positions(run.solution.values)
    ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=8, c="tab:red", label="landmarks")
    for c, cam in enumerate(prep.data.cameras):
        views = [v for v in prep.data.views if v.camera == c]
        seen = set()
        for v in views:
            key = tuple(np.round(v.q, 3))
            if key in seen:
                continue
            seen.add(key)
            q = dict(zip(cam.joints, v.q))
            t = prep.tree.fk(cam.frame, q, run.offsets)
            ax.scatter(*t[:3, 3], s=20, marker="^", c=f"C{c}")
            # the kinematic chain to the camera: one polyline through every joint frame
            chain = np.array([[0.0, 0.0, 0.0]] + [prep.tree.fk(j.child, q, run.offsets)[:3, 3]
                                                  for j in prep.tree.chain(cam.frame)])
            ax.plot(chain[:, 0], chain[:, 1], chain[:, 2], c="grey", lw=0.6, alpha=0.6)
            ax.plot(*np.stack([t[:3, 3], t[:3, 3] + 0.1 * t[:3, 0]]).T, c=f"C{c}", lw=1)
    ax.scatter(0, 0, 0, c="k", s=30, label=prep.tree.base_frame)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def write_report(run: RunResult, doc: dict[str, Any], out: Path) -> None:
    plots = {
        "cross_camera_per_scene.png": lambda p: _boxplots(run, p, "scene"),
        "cross_camera_per_group.png": lambda p: _boxplots(run, p, "group"),
        "estimates.png": lambda p: _estimates(doc, p),
        "correlation.png": lambda p: plot_correlation(*correlation_matrix(doc), p),
        "residuals.png": lambda p: _residuals(run, p),
        "scene3d.png": lambda p: _scene3d(run, p),
    }
    for name, fn in plots.items():
        fn(out / name)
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
                    + (f"<br><b>fix:</b> {html.escape(d['suggestion'])}" if d.get("suggestion") else "") + "</li>"
                    for d in doc["unobservable"]) or "<li>none: the data determines every configured axis</li>"
    res = doc["residuals"]
    cams = "".join(f"<tr><td>{html.escape(n)}</td><td>{c['observations']}</td><td>{c['rms'] * 1000:.2f} mm</td>"
                   f"<td>{c['whitened_rms']:.2f}</td></tr>" for n, c in res.get("per_camera", {}).items())
    worst = "".join(f"<tr><td>{w['scene']}</td><td>{w['landmark']}</td><td>{html.escape(w['camera'])}</td>"
                    f"<td>{html.escape(w['label'])}</td><td>{w['whitened_norm']:.1f}</td>"
                    f"<td>{w['residual'] * 1000:.1f} mm</td></tr>" for w in res.get("worst_views", []))
    down = res.get("downweighted")
    kernel = (f"<p>The robust kernel down-weighted {down['count']} of {down['of']} views (whitened norm beyond "
              f"{down['threshold']:g}).</p>" if down else "")
    residual_html = (f"<h2>Residuals</h2><table><tr><th>camera</th><th>views</th><th>RMS</th>"
                     f"<th>whitened RMS (σ)</th></tr>{cams}</table>{kernel}<h3>worst views</h3>"
                     f"<table><tr><th>scene</th><th>landmark</th><th>camera</th><th>label</th><th>whitened norm</th>"
                     f"<th>residual</th></tr>{worst}</table>")
    imgs = "".join(f'<h3>{n[:-4].replace("_", " ")}</h3><img src="{n}">' for n in plots)
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>fg_calib report</title>
<style>body{{font-family:sans-serif;max-width:1000px;margin:auto}}
td,th{{padding:2px 8px;font-size:12px;text-align:right}}
td:first-child,th:first-child{{text-align:left}}tr.weak{{color:#888}}</style>
</head><body><h1>fg_calib calibration report</h1>
<p>Robot {html.escape(doc['robot']['name'])}; {doc['data']['scenes']} scenes, {doc['data']['landmarks']} landmarks,
{doc['data']['observations']} observations. Solver {doc['solver']['method']}: {doc['solver']['status']} after
{doc['solver']['iterations']} iterations ({doc['solver']['time_s']:.2f} s).</p>
<p>Median cross-camera distance: {cc['before']['median'] * 1000:.1f} mm before, {cc['after']['median'] * 1000:.1f} mm
after. Variance factor {doc['residuals']['variance_factor']:.2f}.</p>
<h2>Unobservable directions</h2><ul>{unobs}</ul>
<h2>Parameters</h2><p>Shrinkage = 1 − posterior σ / prior σ: near 1, the data decided; near 0, the prior did.</p>
<table><tr><th>axis</th><th>estimate</th><th>σ</th><th>prior σ</th><th>shrinkage</th><th></th></tr>{rows}</table>
{residual_html}
{imgs}</body></html>"""
    (out / "report.html").write_text(page, encoding="utf-8")
