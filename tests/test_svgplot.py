"""svgplot draws what matplotlib drew: the same box statistics and the same colour map; round ticks;
markers, tooltips and the SVG text well-formed."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from fg_calib import svgplot


@pytest.mark.parametrize("seed", range(4))
def test_box_stats_equal_matplotlibs(seed):
    from matplotlib import cbook

    rng = np.random.default_rng(seed)
    data = np.concatenate([rng.normal(5, 1, 40 + 7 * seed), rng.normal(12, 0.5, seed)])  # outliers from seed 1
    ours, ref = svgplot.BoxStats.of(data), cbook.boxplot_stats(data)[0]
    for a, b in (("q1", "q1"), ("median", "med"), ("q3", "q3"), ("low", "whislo"), ("high", "whishi")):
        assert getattr(ours, a) == pytest.approx(ref[b], abs=1e-12), a
    np.testing.assert_allclose(np.sort(ours.fliers), np.sort(ref["fliers"]))
    assert bool((ours.fliers > 10).any()) == (seed > 0)


def test_colour_map_is_matplotlibs_rdgy_r():
    import matplotlib

    cmap = matplotlib.colormaps["RdGy_r"]
    for v in np.linspace(-1, 1, 17):
        want = np.array(cmap((v + 1) / 2)[:3]) * 255
        got = np.array([int(svgplot.rdgy_r(float(v))[i:i + 2], 16) for i in (1, 3, 5)])
        assert np.max(np.abs(got - want)) <= 4, (v, got, want)  # matplotlib looks up 256 levels
    assert svgplot.rdgy_r(-1.0) == "#1a1a1a" and svgplot.rdgy_r(1.0) == "#67001f"


def test_ticks_are_round_and_inside():
    for lo, hi in ((0.0, 47.3), (-13.1, 13.1), (0.0, 0.0021), (3.0, 4.0)):
        t = svgplot.nice_ticks(lo, hi)
        assert 3 <= len(t) <= 11 and t[0] >= lo - 1e-12 and t[-1] <= hi + 1e-12, (lo, hi, t)
        step = np.diff(t)
        assert np.allclose(step, step[0])
        assert np.min(np.abs(step[0] / 10 ** np.floor(np.log10(step[0])) - np.array([1, 2, 2.5, 5]))) < 1e-9
    assert svgplot.tick_labels(np.array([0.0, 2.5, 5.0])) == ["0.0", "2.5", "5.0"]
    assert svgplot.tick_labels(np.array([-20.0, 0.0, 20.0])) == ["-20", "0", "20"]


def test_canvas_is_well_formed_svg_with_tooltips():
    c = svgplot.Canvas(200, 100)
    ax = svgplot.Axes(c, 30, 10, 160, 70, (0.0, 1.0), (0.0, 10.0))
    svgplot.boxplot(ax, svgplot.BoxStats.of(np.array([1.0, 2, 3, 4, 30])), 0.5, 0.2, "#0072B2", "a <box> & more")
    for shape in "osD^v><PX":
        c.markers(shape, [50.0, 60.0], [50.0, 40.0], 3, fill="#E69F00")
    ax.xticks(svgplot.nice_ticks(0, 1))
    ax.yticks([2.0, 8.0], ["a", "b"], colours=["black", "#808080"])
    svgplot.legend(c, [svgplot.LegendItem("x", "#009E73"), svgplot.LegendItem("y", "#000", "line")], 190, 10)
    root = ET.fromstring(c.svg("test"))
    ns = "{http://www.w3.org/2000/svg}"
    assert root.tag == ns + "svg" and root.get("viewBox") == "0 0 200 100"
    assert [t.text for t in root.iter(ns + "title")] == ["a <box> & more"]
    assert len(root.findall(f".//{ns}circle")) == 0 and len(root.findall(f"{ns}path")) >= 9
    with pytest.raises(ValueError):
        svgplot.marker_path("?", 0, 0, 1)


def test_a_box_figure_whose_nominal_dwarfs_the_calibrated_draws_on_a_log_scale(tmp_path):
    """industrial_calibration: nominal 136 mm, calibrated 0.46 mm; on a linear axis the calibrated boxes are flat
    lines at zero. Above svgplot.LOG_SPAN x the figure (SVG and PNG alike) is on a log scale, and the calibrated
    box then spans a visible height; the demo's ratio (about 5x) stays linear."""
    from fg_calib import pngplot, report
    from fg_calib.pngplot import Boxes, FigureData, Palette, Series

    rng = np.random.default_rng(1)
    nominal, calibrated = [rng.uniform(120, 150, 50)], [rng.uniform(0.2, 0.6, 50)]
    assert svgplot.wants_log(nominal, calibrated)
    assert not svgplot.wants_log([rng.uniform(5, 50, 50)], [rng.uniform(1, 9.5, 50)])
    assert not svgplot.wants_log([np.array([])], calibrated)
    np.testing.assert_allclose(svgplot.log_ticks(0.1, 200), [0.1, 1, 10, 100])

    for log in (True, False):
        before, after = (nominal, calibrated) if log else ([rng.uniform(5, 50, 50)], [rng.uniform(1, 9.5, 50)])
        report.box_figure(tmp_path / "f.svg", ["s0"], before, after, {}, "difference (mm)", "per scene")
        svg = (tmp_path / "f.svg").read_text(encoding="utf-8")
        assert ("(log scale)" in svg) == log
        rects = ET.fromstring(svg).iter("{http://www.w3.org/2000/svg}rect")
        heights = sorted(float(r.get("height", 0)) for r in rects if r.get("fill") == report.AFTER.colour)
        if log:  # the calibrated box (the legend's swatch is 8 px): ~0.3 px on a linear axis up to 150 mm
            assert heights[-1] > 10

    palette = Palette(Series("nominal", "#E69F00"), Series("calibrated", "#0072B2"), Series("held out", "#009E73"))
    name = "target_residuals_position_mm.png"
    png = pngplot.draw(FigureData(palette, {name: Boxes("scene", ["s0"], nominal, calibrated, {})}))[name]
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
