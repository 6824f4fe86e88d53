"""Held-out self-check (docs/model.md, "Held-out self-check"): does the calibration predict scenes it
was not fitted to?

The scenes are independent experiments, so they can be held out: the scenes with landmarks are dealt
round-robin into K folds (K = min(MAX_FOLDS, scenes); with ≤ MAX_FOLDS scenes every scene is its own
fold: leave-one-scene-out). Each fold is calibrated on the other scenes (the same graph, warm-started
from the full solution; just the solve, no covariance), then predicts its own scenes: each camera's
estimate of each left-out object under the fold's calibration, and the distance between the cameras'
estimates (association.cross_camera_distances, the in-sample metric). Every landmark is predicted once.
The folds train on the landmarks the run kept, and predict the scenes *as recorded*
(``RunResult.recorded``): views the run's second look rejected (a camera biased in one scene, a wrong
match) are left out of every calibration but still count in the scene's held-out figure, so such a
scene is named here as well as in the rejected-views list.

After the pipeline in the stage order: it re-runs the pipeline's build and solve stages.
"""

from __future__ import annotations

import dataclasses
import time
from collections import Counter
from collections.abc import Callable, Sequence

import numpy as np

from fg_calib.association import Association, Landmark, class_radius, cross_camera_distances
from fg_calib.graph import build_problem
from fg_calib.pipeline import offsets_from, radii_from, solved_data
from fg_calib.results import Figure, RunResult, SceneCheck, SelfCheck
from fg_calib.solve import solve

MIN_SCENES = 3  # fewest scenes with landmarks the check runs on (every fold then trains on ≥ 2 scenes)
MAX_FOLDS = 5  # k of the k-fold; fewer scenes: leave-one-scene-out
# The rule, tuned on docs/model.md's cases (clean demo and simulations, a scene with a camera biased
# 3 cm, every axis free with 3 scenes) with margin on both sides:
GENERALISES_RATIO = 1.3  # generalises when held-out median ≤ this × in-sample median
OUTLIER_RATIO = 2.5  # an outlier scene's held-out median exceeds this × the other scenes' median ...
OUTLIER_MADS = 5.0  # ... and their median + this × their MAD (scaled to σ: 1.4826)
OUTLIER_MIN_OTHERS = 3  # scenes to compare with before one is named (2 others do not make a majority)


def fold_of_scenes(scenes: list[int], k: int) -> dict[int, int]:
    """Scene -> fold, round-robin in scene order: deterministic, and neighbouring scenes (often the same
    setup recorded one after another) land in different folds."""
    return {s: i % k for i, s in enumerate(sorted(scenes))}


def outlying(medians: dict[int, float], s: int, value: float) -> bool:
    """Whether scene ``s``'s held-out median ``value`` is far above the other scenes' medians."""
    rest = np.array([v for t, v in medians.items() if t != s])
    if len(rest) < OUTLIER_MIN_OTHERS:
        return False
    centre = float(np.median(rest))
    mad = 1.4826 * float(np.median(np.abs(rest - centre)))
    return value > max(OUTLIER_RATIO * centre, centre + OUTLIER_MADS * mad)


def reading(held: Figure, in_sample: Figure, ratio_ok: bool, outlier: tuple[int, ...],
            medians: dict[int, float]) -> str:
    head = f"held-out {held.median * 1000:.1f} mm vs in-sample {in_sample.median * 1000:.1f} mm"
    if ratio_ok and not outlier:
        return f"{head}: the calibration generalises"
    if outlier:
        rest = float(np.median([v for s, v in medians.items() if s not in outlier]))
        named = ", ".join(f"scene {s} ({medians[s] * 1000:.1f} mm held out)" for s in outlier)
        verb = "disagrees" if len(outlier) == 1 else "disagree"
        return (f"{head}: {'over-fitted' if not ratio_ok else 'does not generalise'} — {named} {verb} with the "
                f"others ({rest * 1000:.1f} mm): check {'its' if len(outlier) == 1 else 'their'} data, or drop "
                f"{'it' if len(outlier) == 1 else 'them'} and rerun")
    return (f"{head}: over-fitted — the data do not pin the parameters down: record more scenes or free "
            "fewer parameters")


class Folds:
    """The full run's data with every landmark warm-started at the full solution, solved without some
    scenes: the folds take a few iterations each."""

    def __init__(self, run: RunResult) -> None:
        self.run = run
        prep = run.prepared
        values = run.solution.values
        self.warm_params = {s.name: s.local(values) for s in prep.specs}
        positions = run.problem.landmark_positions(values)
        self.landmarks = [dataclasses.replace(lm, initial=p) for lm, p in zip(prep.assoc.landmarks, positions)]
        self.iterations: list[int] = []

    def predict(self, left_out: set[int], test: Sequence[Landmark]) -> np.ndarray:
        """Calibrate without the scenes ``left_out``; the cross-camera distances of the landmarks
        ``test`` (of those scenes, as recorded) under that calibration (m)."""
        run, prep = self.run, self.run.prepared
        train = Association([lm for lm in self.landmarks if lm.scene not in left_out], Counter(),
                            [t for t in prep.assoc.targets if t.scene not in left_out])
        problem = build_problem(prep.cfg, prep.tree, prep.data, train, prep.specs, initial_locals=self.warm_params)
        result = solve(problem.graph, problem.initial, prep.cfg.solver, None, problem.settled)
        self.iterations.append(result.iterations)
        # a class seen only in the left-out scenes keeps the full solution's radius
        radii = {**recorded_radii(run), **radii_from(problem, result.values)}
        # the fold's own refined intrinsics: its rays are those of its calibration, not the recorded CameraInfo
        return cross_camera_distances(solved_data(prep.data, problem, result.values),
                                      Association(list(test), Counter()), prep.tree,
                                      offsets_from(result.values, prep.specs), radii)


def recorded_radii(run: RunResult) -> dict[str, float]:
    """The solved surface offset of every class, and the configured one of a class the second look left
    with no landmark (its views were all rejected)."""
    objects = run.prepared.cfg.objects
    labels = {lm.label for lm in (run.recorded or run.prepared.assoc).landmarks}
    return {**{lab: class_radius(lab, objects.surface_offset, objects.classes) for lab in labels}, **run.radii}


def recorded_distances(run: RunResult) -> tuple[np.ndarray, np.ndarray]:
    """Per landmark of the scenes as recorded (:attr:`RunResult.recorded`), the cross-camera distance
    under the calibration and under the nominal model (m): the run's own when nothing was rejected."""
    if run.recorded is None:
        return run.cross_after, run.cross_before
    prep = run.prepared
    radii = recorded_radii(run)
    before = {**radii, **radii_from(run.problem, run.problem.initial)}
    return (cross_camera_distances(solved_data(prep.data, run.problem, run.solution.values), run.recorded, prep.tree,
                                   run.offsets, radii),
            cross_camera_distances(solved_data(prep.data, run.problem, run.problem.initial), run.recorded, prep.tree,
                                   offsets_from(run.problem.initial, prep.specs), before))


def check(run: RunResult, status: Callable[[str], None] | None = None) -> SelfCheck | None:
    """The self-check of a solved run; None with fewer than MIN_SCENES scenes with landmarks. ``status``
    hears which fold is being solved (the terminal's status line)."""
    start = time.perf_counter()
    prep = run.prepared
    # train on the run's landmarks (what the second look kept), predict the scenes as recorded: a
    # scene whose views the run rejected is still compared with the others
    lms = (run.recorded or prep.assoc).landmarks
    after, before = recorded_distances(run)
    scenes = sorted({lm.scene for lm in lms})
    if len(scenes) < MIN_SCENES:
        return None
    k = min(MAX_FOLDS, len(scenes))
    fold = fold_of_scenes(scenes, k)
    solver = Folds(run)
    held = np.full(len(lms), np.nan)
    for f in range(k):
        if status is not None:
            status(f"self-check: calibrating without fold {f + 1} of {k}")
        test = [i for i, lm in enumerate(lms) if fold[lm.scene] == f]
        held[test] = solver.predict({s for s in scenes if fold[s] == f}, [lms[i] for i in test])
    of_scene = {s: [i for i, lm in enumerate(lms) if lm.scene == s] for s in scenes}
    medians = {s: float(np.median(held[of_scene[s]])) for s in scenes}
    # A bad scene also spoils the folds it trains: a scene that is the only other one covering the same
    # poses then looks bad too. Worst first, a candidate is named only if it still disagrees when the
    # scenes named before it are left out of its calibration as well (one more solve per candidate).
    named: list[int] = []
    rechecked: list[tuple[int, float]] = []
    for s in sorted((s for s in scenes if outlying(medians, s, medians[s])), key=lambda s: -medians[s]):
        again = medians[s] if not named else float(np.median(
            solver.predict({t for t in scenes if fold[t] == fold[s]} | set(named), [lms[i] for i in of_scene[s]])))
        if named:
            rechecked.append((prep.data.scenes[s].index, again))
        if outlying(medians, s, again):
            named.append(s)
    held_fig, in_fig = Figure.of(held), Figure.of(after)
    ratio_ok = held_fig.median <= GENERALISES_RATIO * in_fig.median
    index = {s: prep.data.scenes[s].index for s in scenes}
    per_scene = tuple(SceneCheck(index[s], prep.data.scenes[s].bag.name, len(of_scene[s]), medians[s],
                                 float(np.median(after[of_scene[s]])),
                                 float(np.median(before[of_scene[s]]))) for s in scenes)
    outlier = tuple(index[s] for s in sorted(named))
    by_index = {index[s]: medians[s] for s in scenes}
    return SelfCheck("leave-one-scene-out" if k == len(scenes) else "k-fold", k, held_fig, in_fig,
                     Figure.of(before), bool(ratio_ok and not outlier),
                     reading(held_fig, in_fig, ratio_ok, outlier, by_index), outlier, per_scene, held,
                     tuple(rechecked), tuple(solver.iterations), time.perf_counter() - start)
