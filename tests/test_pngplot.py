"""pngplot: the PNG figures drawn in a spawned worker process are the ones drawn in-process, a failure
there is one FigureError, and leaving the Renderer ends the worker."""

from __future__ import annotations

import multiprocessing
import struct

import numpy as np
import pytest

from fg_calib import pngplot
from fg_calib.pngplot import Boxes, FigureData, Palette, Renderer, Series

PALETTE = Palette(Series("nominal URDF", "#E69F00"), Series("calibrated (in-sample)", "#0072B2"),
                  Series("calibrated, scene held out", "#009E73"))


def figures() -> tuple[FigureData, FigureData]:
    rng = np.random.default_rng(3)
    rows = [{"name": f"j{k}.{a}", "unit": u, "estimate": float(rng.normal(0, 1e-3)), "sigma": 2e-4,
             "unobservable": k == 1} for k in range(3) for a, u in (("x", "m"), ("roll", "rad"))]
    early = FigureData(PALETTE, {"residuals.png": (rng.gamma(2, 3, 300), rng.gamma(2, 1, 300)),
                                 "estimates.png": rows})
    boxes = Boxes("scene", ["s0", "s1"], [rng.gamma(2, 5, 9) for _ in range(2)], [rng.gamma(2, 1, 9) for _ in range(2)],
                  {"s0": rng.gamma(2, 1.5, 9), "s1": (2.5, 4.0)})
    return early, FigureData(PALETTE, {"cross_camera_per_scene.png": boxes})


def png_size(png: bytes) -> tuple[int, int]:
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = struct.unpack(">II", png[16:24])
    return w, h


def workers() -> list[multiprocessing.process.BaseProcess]:
    return [p for p in multiprocessing.active_children() if p.name.startswith("SpawnPoolWorker")]


def test_the_worker_draws_what_is_drawn_in_process():
    early, late = figures()
    with Renderer(processes=1) as pngs:
        assert len(workers()) == 1
        pngs.start(early)
        assert pngs.done == {"residuals.png", "estimates.png"}
        drawn = pngs.finish(late)
    assert not workers()
    inline = Renderer(processes=0).finish(FigureData(PALETTE, {**early.figures, **late.figures}))
    assert drawn == inline and set(drawn) == {"residuals.png", "estimates.png", "cross_camera_per_scene.png"}
    assert png_size(drawn["residuals.png"]) == (5 * pngplot.DPI, 3 * pngplot.DPI)


def test_a_failure_in_the_worker_is_one_figure_error_and_ends_it():
    failed = r"drawing the PNG figures failed \((TypeError|ValueError|IndexError)"
    with pytest.raises(pngplot.FigureError, match=failed), Renderer(processes=1) as pngs:
        pngs.start(FigureData(PALETTE, {"residuals.png": "not numbers"}))
        pngs.finish(FigureData(PALETTE))
    assert not workers()


def test_an_interrupt_ends_the_worker():
    with pytest.raises(KeyboardInterrupt), Renderer(processes=1) as pngs:
        pngs.start(figures()[0])
        raise KeyboardInterrupt
    assert not workers()


def test_a_worker_killed_while_drawing_is_one_figure_error_not_a_hang():
    """A worker that dies while drawing (SIGKILL: the OOM killer; a segfault) takes its task with it; the Pool
    starts another worker, so without a watch the result would never come and `fgcalib run` would wait
    forever."""
    import os
    import signal
    import time

    early, _ = figures()
    rows = [{"name": f"joint{k}.roll", "unit": "rad", "estimate": 1e-3 * k, "sigma": 2e-4, "unobservable": False}
            for k in range(400)]  # a figure that takes the worker a while
    start = time.monotonic()
    with pytest.raises(pngplot.FigureError, match=r"PNG worker process ended while drawing \(killed by signal 9"), \
            Renderer(processes=1) as pngs:
        [worker] = workers()
        pngs.start(early)
        while not pngs.pending[0].ready():  # the worker is up and drawing
            time.sleep(0.01)
        pngs.start(FigureData(PALETTE, {"estimates.png": rows}))
        time.sleep(0.2)
        os.kill(worker.pid, signal.SIGKILL)
        pngs.finish(FigureData(PALETTE))
    assert time.monotonic() - start < 60
    assert not workers()
