"""``fgcalib plan --objects N``: object placements on the table region planned with the poses
(docs/outputs.md, "Planning object placements").

Without ``--objects`` a candidate pose's information is the expected one of the scenario's objects
placed uniformly on ``objects.region`` (plan.py). With it, every pose gets N objects of its own on the
region's 5 × 6 grid (each grid point has its class, plan.region_grid), and the information is that of
exactly those N objects: one group of views per (pose, grid point), ``plan.build_views(per_point=True)``.

Selection (greedy, D / A / error as plan.py): each round, for each candidate pose, its N objects are
chosen greedily one after the other (the best addition to the information so far, at least
``objects.min_separation`` from those already placed, and seen by every camera with a margin: 90 % of
the field of view and 5 % inside the range, so that the true robot's few-cm / mrad offsets keep them in
view when ``fgcalib simulate --poses plan.yaml`` records them); the pose whose placement scores best is
added. To keep a round cheap only the ``SHORTLIST`` candidates with the best expected-layout gain are
placed. A plan.yaml written so lists each pose's objects, and ``simulate --poses`` puts exactly those
objects on the table for that pose's scene. Lengths m.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from fg_calib import analysis, collision, se3
from fg_calib.config import Config
from fg_calib.errors import PlanError
from fg_calib.plan import Plan, Score, Setup, build_views, prepare, remaining_directions, unit
from fg_calib.sim.plan import in_view
from fg_calib.sim.scenario import Scenario

SHORTLIST = 40  # candidates placed per round (by their expected-layout gain)
FOV_MARGIN = 0.9  # share of the field of view a planned object must be inside
RANGE_MARGIN = 0.05  # relative margin inside the camera's range


def placeable(st: Setup, sc: Scenario) -> list[np.ndarray]:
    """Per feasible candidate, the grid points every camera sees with the margins above."""
    out = []
    for i in st.feasible:
        poses = st.candidates[i].q
        ok = np.ones(len(st.grid), dtype=bool)
        for cam in sc.cameras:
            tight = replace(cam, fov=tuple(FOV_MARGIN * f for f in cam.fov),
                            range=(cam.range[0] * (1 + RANGE_MARGIN), cam.range[1] * (1 - RANGE_MARGIN)))
            frame = st.tree.fk(cam.frame, poses)
            ok &= in_view(tight, se3.apply(se3.inverse(frame), st.grid))
        out.append(ok)
    return out


def point_informations(cfg: Config, sc: Scenario, st: Setup) -> list[dict[int, np.ndarray]]:
    """Per feasible candidate, {grid point: the information of one object there} (over ``st.axes``)."""
    cands = [st.candidates[i] for i in st.feasible]
    masks = placeable(st, sc)
    views = build_views(cfg, st.tree, sc, cands, st.grid, st.labels, masks, per_point=True)
    problem = views.problem
    axes = analysis.calibration_axes(problem)
    order = [a.name for a in axes]
    index = [order.index(a.name) if a.name in order else -1 for a in st.axes]
    if min(index) < 0:
        missing = [a.name for a, i in zip(st.axes, index) if i < 0]
        raise PlanError(f"--objects: the placeable grid points give no view of {', '.join(missing)}: "
                        "enlarge objects.region or give other candidates")
    nonempty = [g for g, rows in enumerate(views.groups) if rows]
    infos = analysis.group_information(problem, problem.initial, axes, [views.groups[g] for g in nonempty])
    out: list[dict[int, np.ndarray]] = [{} for _ in cands]
    n = len(st.grid)
    for g, h in zip(nonempty, infos):
        out[g // n][g % n] = h[np.ix_(index, index)]
    return out


def place(points: dict[int, np.ndarray], h: np.ndarray, n: int, score: Score, grid: np.ndarray,
          separation: float) -> tuple[list[int], np.ndarray] | None:
    """``n`` grid points chosen greedily for one pose (each the best addition, at least ``separation``
    apart in x-y), and the information with them; None when fewer than ``n`` fit."""
    chosen: list[int] = []
    for _ in range(n):
        best: tuple[float, int] | None = None
        for g, info in points.items():
            if g in chosen or any(np.linalg.norm(grid[g, :2] - grid[c, :2]) < separation for c in chosen):
                continue
            v = score(h + info)
            if best is None or v > best[0]:
                best = (v, g)
        if best is None:
            return None
        chosen.append(best[1])
        h = h + points[best[1]]
    return chosen, h


def make_plan(cfg: Config, sc: Scenario, raw: Sequence[tuple[str, dict[str, float]]], k: int, n_objects: int,
              criterion: str = "D", parameters: Sequence[str] = (), result: Path | None = None,
              reset: Sequence[str] = (), collider: collision.Checker | None = None) -> Plan:
    """Choose ``k`` of the candidates ``raw`` and ``n_objects`` object placements for each."""
    if n_objects < max(1, sc.scenes.min_visible):
        raise PlanError(f"--objects {n_objects}: every camera must see at least scenes.min_visible = "
                        f"{sc.scenes.min_visible} objects from every pose: give at least that many")
    st = prepare(cfg, sc, raw, k, criterion, parameters, result, reset, collider)
    points = point_informations(cfg, sc, st)
    sep = sc.objects.min_separation
    h = st.h0.copy()
    base = st.score(h)
    chosen: list[int] = []
    layouts: list[list[int]] = []
    gains: list[float] = []
    for _rnd in range(k):
        rest = [i for i in range(len(st.infos)) if i not in chosen]
        rest.sort(key=lambda i: st.score(h + st.infos[i]), reverse=True)
        best: tuple[float, int, list[int], np.ndarray] | None = None
        for i in rest[:SHORTLIST]:
            got = place(points[i], h, n_objects, st.score, st.grid, sep)
            if got is not None and (best is None or st.score(got[1]) > best[0]):
                best = (st.score(got[1]), i, got[0], got[1])
        if best is None:
            raise PlanError(f"--objects {n_objects}: no candidate pose sees {n_objects} grid points of objects.region "
                            f"at least objects.min_separation = {sep:g} m apart (with a margin inside every camera's "
                            "view): fewer objects, or more candidates")
        value, i, layout, h = best
        chosen.append(i)
        layouts.append(layout)
        gains.append(value - base)
        base = value
    cov0, cov1 = np.linalg.inv(st.h0), np.linalg.inv(h)
    error_after = 1000.0 * math.sqrt(max(float(np.trace(cov1 @ st.metric)), 0.0))
    picked = [st.candidates[st.feasible[i]] for i in chosen]
    masks = [np.isin(np.arange(len(st.grid)), lay) for lay in layouts]
    remaining = remaining_directions(cfg, st.tree, sc, picked, st.grid, st.labels, masks)
    objects = [[{"label": st.labels[g], "xyz": [round(float(v), 6) for v in st.grid[g]]} for g in lay]
               for lay in layouts]
    return Plan(criterion, [a.name for a in st.axes], [unit(a.name) for a in st.axes],
                [st.feasible[i] for i in chosen], gains, st.candidates,
                np.sqrt(np.diag(cov0)), np.sqrt(np.diag(cov1)), st.error_mm([]), error_after,
                remaining, st.collider.note(), st.joints, objects)
