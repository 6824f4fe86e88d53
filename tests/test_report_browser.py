"""report.html of a demo run: self-contained, the verdict first, one palette, held-out boxes beside the
in-sample ones; and in a real headless browser (Debian's chromium): no console or JavaScript error,
every figure decoded and laid out with a non-zero size; a screenshot of the whole page is kept as a
test artifact (tmp_path, and $FG_CALIB_ARTIFACTS when set).

Dependency-free: no DevTools client. A copy of the page gets a probe script first in <head> that
records error events (a resource that fails to load, an uncaught exception) and console.error/warn
calls, and on load writes them with every figure's sizes into a <pre>, which --dump-dom prints;
chromium's own log (--enable-logging=stderr) must show no console message either (the report has no
script: any message is a fault). Skipped where chromium is not installed (it is optional: README).
"""

from __future__ import annotations

import html
import json
import os
import re
import shutil
import struct
import subprocess
import types
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import yaml

from fg_calib import report
from fg_calib.cli import main

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
WIDTH = 1100  # px: the page's max-width (1000) and its margins

needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="chromium is not installed (optional; Debian: apt-get install -y chromium): "
                             "report.html is not checked in a browser")

PROBE = """<script>
window.fgProbe = {errors: []};
addEventListener("error", e => fgProbe.errors.push((e.message
    || "failed to load " + (e.target && (e.target.currentSrc || e.target.src || e.target.href || e.target.tagName)))
  .slice(0, 200)), true);
for (const level of ["error", "warn"]) {
  const original = console[level];
  console[level] = (...args) => { fgProbe.errors.push(level + ": " + args.join(" ")); original.apply(console, args); };
}
addEventListener("load", () => {
  const figures = [...document.querySelectorAll("figure")].map(f => {
    const img = f.querySelector("img, svg");
    const box = (img || f).getBoundingClientRect();
    return {id: f.id, tag: img ? img.tagName : null, complete: img && img.tagName === "IMG" ? img.complete : true,
            natural: img && img.tagName === "IMG" ? [img.naturalWidth, img.naturalHeight] : null,
            rendered: [box.width, box.height], caption: (f.querySelector("figcaption") || {}).textContent || ""};
  });
  const out = document.createElement("pre");
  out.id = "fg-probe";
  out.textContent = JSON.stringify({errors: fgProbe.errors, figures: figures,
                                    height: document.documentElement.scrollHeight, title: document.title});
  document.body.appendChild(out);
});
</script>"""


def chromium(profile: Path, *args: str) -> subprocess.CompletedProcess[str]:
    assert CHROMIUM is not None
    return subprocess.run(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-extensions", "--hide-scrollbars", f"--user-data-dir={profile}", "--enable-logging=stderr",
         "--v=0", *args],
        capture_output=True, text=True, timeout=120, check=False)


def console_messages(stderr: str) -> list[str]:
    """chromium's log lines of the page's console (it logs every level as INFO:CONSOLE)."""
    return [line for line in stderr.splitlines() if ":CONSOLE" in line]


def probe(page: str, tmp: Path) -> tuple[dict, list[str]]:
    """The probe's findings on ``page`` and chromium's console lines."""
    probed = tmp / "probed.html"
    probed.write_text(page.replace("<head>", "<head>" + PROBE, 1), encoding="utf-8")
    dump = chromium(tmp / "profile", "--dump-dom", probed.as_uri())
    found = re.search(r'<pre id="fg-probe">(.*?)</pre>', dump.stdout, re.S)
    assert found, f"chromium printed no probe (exit {dump.returncode}):\n{dump.stderr[-3000:]}"
    return json.loads(html.unescape(found.group(1))), console_messages(dump.stderr)


def png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    w, h = struct.unpack(">II", head[16:24])
    return w, h


def png_has_colour(png: Path, colour: str, tol: int = 24) -> bool:
    """Whether some pixel of ``png`` is within ``tol`` (0-255 per channel) of ``colour`` (#rrggbb)."""
    import matplotlib.image

    rgb = np.asarray(matplotlib.image.imread(png))[..., :3] * 255
    want = np.array([int(colour[i:i + 2], 16) for i in (1, 3, 5)])
    return bool(np.any(np.all(np.abs(rgb - want) <= tol, axis=-1)))


def has_colour(svg: Path, colour: str) -> bool:
    """Whether something in the figure ``svg`` is filled or stroked in ``colour`` (#rrggbb)."""
    return re.search(f'(fill|stroke)="{colour}"', svg.read_text(encoding="utf-8"), re.I) is not None


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """The result folder and calibration.yaml of `fgcalib run configs/demo.yaml`."""
    out = tmp_path_factory.mktemp("report") / "demo"
    assert main(["run", str(ROOT / "configs" / "demo.yaml"), "--out", str(out), "--quiet"]) == 0
    return yaml.safe_load((out / "calibration.yaml").read_text(encoding="utf-8")), out


def test_report_is_one_file_verdict_first_one_palette(demo):
    doc, out = demo
    page = (out / "report.html").read_text(encoding="utf-8")
    # self-contained: every figure embedded, nothing fetched from beside the page or the network
    assert not re.search(r"""(src|href)=["'](?!data:)""", page)
    assert page.count("<svg ") == 6
    for f in out.glob("*.svg"):  # each figure beside the page is a standalone SVG document, inline in the page
        svg = f.read_text(encoding="utf-8")
        assert ET.fromstring(svg).tag == "{http://www.w3.org/2000/svg}svg" and svg in page, f.name
    # title, then the verdict, then the figures (with captions), then the tables
    assert page.index("<h1>") < page.index('id="verdict"') < page.index("<figure") < page.index("<h2>Parameters")
    assert html.escape(doc["verdict"]["headline"]) in page
    assert page.count("<figcaption>") == 6
    # one palette: nominal and calibrated in the same colours in the boxplots and the residual histogram
    for name in ("cross_camera_per_scene.svg", "cross_camera_per_group.svg", "residuals.svg"):
        assert has_colour(out / name, report.BEFORE.colour) and has_colour(out / name, report.AFTER.colour), name
    # held out in its own colour, where (and only where) the run made a self-check
    assert has_colour(out / "cross_camera_per_scene.svg", report.HELD_OUT.colour) == ("self_check" in doc)
    assert not has_colour(out / "residuals.svg", report.HELD_OUT.colour)


def test_the_pngs_beside_the_report(demo):
    """The six figures as PNGs too (matplotlib, 90 dpi, drawn in the run's worker process), in the palette."""
    doc, out = demo
    sizes = {f.name: png_size(f) for f in out.glob("*.png")}
    assert set(sizes) == {f.name[:-4] + ".png" for f in out.glob("*.svg")} and len(sizes) == 6
    # figure sizes in inches (as drawn) at 90 dpi; the boxplots' width grows with the scenes
    assert sizes["residuals.png"] == (450, 270) and sizes["scene3d.png"] == (450, 450)
    assert sizes["cross_camera_per_scene.png"][0] > sizes["cross_camera_per_group.png"][0] >= 450
    assert all(w > 300 and h > 200 for w, h in sizes.values()), sizes
    for name in ("cross_camera_per_scene.png", "cross_camera_per_group.png", "residuals.png"):
        assert png_has_colour(out / name, report.BEFORE.colour) and png_has_colour(out / name, report.AFTER.colour)
    assert png_has_colour(out / "cross_camera_per_scene.png", report.HELD_OUT.colour) == ("self_check" in doc)
    assert not png_has_colour(out / "residuals.png", report.HELD_OUT.colour)
    assert png_has_colour(out / "estimates.png", report.AFTER.colour)


def fake_run(self_check=None):
    """What boxplots() reads of a run: 3 scenes in 2 groups, 4 landmarks each."""
    scenes = [types.SimpleNamespace(index=k, group="ab"[k % 2]) for k in range(3)]
    landmarks = [types.SimpleNamespace(scene=k) for k in range(3) for _ in range(4)]
    rng = np.random.default_rng(0)
    return types.SimpleNamespace(
        prepared=types.SimpleNamespace(assoc=types.SimpleNamespace(landmarks=landmarks),
                                       data=types.SimpleNamespace(scenes=scenes)),
        cross_before=0.02 + 0.01 * rng.random(12), cross_after=0.003 + 0.001 * rng.random(12),
        self_check=self_check)


def test_held_out_beside_in_sample(tmp_path):
    """With a self-check, each scene gets a third series in HELD_OUT's colour: boxes from the run's per
    landmark distances (per group too), else a marker at each scene's median from the document."""
    sc = {"method": "k-fold", "folds": 3, "held_out": {"median": 0.0036, "p90": 0.008},
          "in_sample": {"median": 0.0033, "p90": 0.007}, "nominal": {"median": 0.0197, "p90": 0.04},
          "generalises": True, "reading": "held-out 3.6 mm vs in-sample 3.3 mm: the calibration generalises",
          "outlier_scenes": [], "scenes": [{"scene": k, "held_out_median": 0.004 + 0.001 * k} for k in range(3)]}
    assert report.held_out_by_scene({"self_check": sc}) == {0: (0.004, None), 1: (0.005, None), 2: (0.006, None)}
    assert report.held_out_by_scene({"self_check": {"scenes": [{"scene": 1, "held_out": {"median": 0.02,
                                                                                          "p90": 0.03}}]}}) == {
        1: (0.02, 0.03)}
    assert report.held_out_by_scene({}) == {} and report.held_out_by_scene({"self_check": {"scenes": [1]}}) == {}

    run = fake_run()  # a result folder's document only: medians per scene
    report.boxplots(run, {"self_check": sc}, tmp_path / "scene.svg", "scene")
    report.boxplots(run, {"self_check": sc}, tmp_path / "group.svg", "group")
    assert has_colour(tmp_path / "scene.svg", report.HELD_OUT.colour)
    assert not has_colour(tmp_path / "group.svg", report.HELD_OUT.colour)
    report.boxplots(run, {}, tmp_path / "none.svg", "scene")
    assert not has_colour(tmp_path / "none.svg", report.HELD_OUT.colour)

    run = fake_run(types.SimpleNamespace(held_out_distances=np.full(12, 0.006)))  # the run's own distances
    assert report.held_out_landmarks(run) is not None
    report.boxplots(run, {"self_check": sc}, tmp_path / "group.svg", "group")
    assert has_colour(tmp_path / "group.svg", report.HELD_OUT.colour)
    table = report.self_check_html({"self_check": sc})
    assert sc["reading"] in table and "3.60 mm" in table and report.HELD_OUT.colour in table


@needs_chromium
def test_report_renders_in_a_browser(demo, tmp_path, capsys):
    _, out = demo
    page = (out / "report.html").read_text(encoding="utf-8")
    found, console = probe(page, tmp_path)
    assert found["errors"] == [] and console == []
    assert found["title"].startswith("fg_calib report")
    names = {f.name[:-4] for f in out.glob("*.svg")}
    assert {f["id"] for f in found["figures"]} == names and len(names) == 6
    for f in found["figures"]:
        assert f["tag"] == "svg", f  # inline vector figures, laid out within the page's width
        assert 0 < f["rendered"][0] <= WIDTH and f["rendered"][1] > 0, f
        assert f["caption"].strip(), f

    # the whole page, as a person sees it (the original page, not the probed copy)
    shot = tmp_path / "report.png"
    height = min(int(found["height"]) + 20, 16000)
    run = chromium(tmp_path / "profile", f"--window-size={WIDTH},{height}", f"--screenshot={shot}",
                   (out / "report.html").as_uri())
    assert shot.is_file(), f"no screenshot (exit {run.returncode}):\n{run.stderr[-3000:]}"
    assert console_messages(run.stderr) == []
    assert png_size(shot) == (WIDTH, height)
    kept = [shot]
    if os.environ.get("FG_CALIB_ARTIFACTS"):
        folder = Path(os.environ["FG_CALIB_ARTIFACTS"])
        folder.mkdir(parents=True, exist_ok=True)
        kept.append(Path(shutil.copy2(shot, folder / "report_browser.png")))
        shutil.copy2(out / "report.html", folder / "report_browser.html")
    with capsys.disabled():
        print(f"\nreport.html screenshot: {', '.join(map(str, kept))}")


@needs_chromium
def test_the_probe_sees_a_broken_page(tmp_path):
    """The check can fail: an image that does not decode, one that is missing, a script error."""
    page = ('<!doctype html><html><head><title>t</title></head><body><figure id="a"><img src="data:image/png;'
            'base64,AAAA"></figure><img src="missing.png"><script>notAFunction()</script></body></html>')
    found, console = probe(page, tmp_path)
    assert len(found["errors"]) == 3 and any("notAFunction" in e for e in found["errors"])
    assert found["figures"][0]["natural"] == [0, 0]
    assert any("notAFunction" in line for line in console)
