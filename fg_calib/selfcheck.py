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
from collections.abc import Callable, Sequence, Set
from typing import Literal

import numpy as np

from fg_calib import analysis, heldout
from fg_calib.association import Association, Landmark, class_radius, cross_camera_distances
from fg_calib.graph import Problem
from fg_calib.pipeline import offsets_from, radii_from, solved_data
from fg_calib.results import Figure, MeasureCheck, RunResult, SceneCheck, SelfCheck, TargetCheck, TargetScene
from fg_calib.solve import SolveResult

MIN_SCENES = 3  # fewest scenes with landmarks the check runs on (every fold then trains on ≥ 2 scenes)
MAX_FOLDS = 5  # k of the k-fold; fewer scenes: leave-one-scene-out
# The rule, tuned on docs/model.md's cases (clean demo and simulations, a scene with a camera biased
# 3 cm, every axis free with 3 scenes) with margin on both sides:
GENERALISES_RATIO = 1.3  # generalises when held-out median ≤ this × in-sample median
OUTLIER_RATIO = 2.5  # an outlier scene's held-out median exceeds this × the other scenes' median ...
OUTLIER_MADS = 5.0  # ... and their median + this × their MAD (scaled to σ: 1.4826)
OUTLIER_MIN_OTHERS = 3  # scenes to compare with before one is named (2 others do not make a majority)
# targets: the held-out RMS within this × what the noise and the reported covariance predict (the upper end of
# verdict.NOISE_FITS: a right model's held-out residuals are about 1× that)
EXPECTED_RATIO = 1.5
# held-out residuals below this × the prediction are at the noise-free level (simulated data, the solver's
# tolerance): their ratio to the in-sample ones says nothing about over-fitting
NEGLIGIBLE = 0.1


def fold_of_scenes(scenes: list[int], k: int) -> dict[int, int]:
    """Scene -> fold, round-robin in scene order (heldout.fold_of, interleaved): deterministic, and
    neighbouring scenes (often the same setup recorded one after another) land in different folds."""
    ordered = sorted(scenes)
    return dict(zip(ordered, heldout.fold_of(len(ordered), k).tolist()))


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
    return judged(head, ratio_ok, outlier, medians, lambda v: f"{v * 1000:.1f} mm")


def judged(head: str, ratio_ok: bool, outlier: tuple[int, ...], medians: dict[int, float],
           value: Callable[[float], str], misfit: str = "") -> str:
    """``head`` with the reading: outlier scenes (``medians`` by scene index, shown by ``value``) first, then
    over-fitting (not ``ratio_ok``), then ``misfit`` (why the model does not fit, when it does not)."""
    if ratio_ok and not outlier and not misfit:
        return f"{head}: the calibration generalises"
    if outlier:
        rest = float(np.median([v for s, v in medians.items() if s not in outlier]))
        named = ", ".join(f"scene {s} ({value(medians[s])} held out)" for s in outlier)
        verb = "disagrees" if len(outlier) == 1 else "disagree"
        return (f"{head}: {'over-fitted' if not ratio_ok else 'does not generalise'} — {named} {verb} with the "
                f"others ({value(rest)}): check {'its' if len(outlier) == 1 else 'their'} data, or drop "
                f"{'it' if len(outlier) == 1 else 'them'} and rerun")
    if not ratio_ok:
        return (f"{head}: over-fitted — the data do not pin the parameters down: record more scenes or free "
                "fewer parameters")
    return f"{head}: {misfit}"


def name_outliers(medians: dict[int, float], again: Callable[[int, list[int]], float]
                  ) -> tuple[list[int], list[tuple[int, float]]]:
    """The outlying scenes of ``medians`` (scene -> held-out median), and the re-checked candidates (scene,
    median again). A bad scene also spoils the folds it trains: a scene that is the only other one covering
    the same poses then looks bad too. Worst first, a candidate is named only if it still disagrees when the
    scenes named before it are left out of its calibration as well (``again(scene, named)``: one more solve
    per candidate)."""
    named: list[int] = []
    rechecked: list[tuple[int, float]] = []
    for s in sorted((s for s in medians if outlying(medians, s, medians[s])), key=lambda s: -medians[s]):
        value = medians[s] if not named else again(s, named)
        if named:
            rechecked.append((s, value))
        if outlying(medians, s, value):
            named.append(s)
    return named, rechecked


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

    def train(self, scenes: Set[int] = frozenset(), views: Set[int] = frozenset()) -> tuple[Problem, SolveResult]:
        """Calibrate without the scenes ``scenes`` and the target views ``views``."""
        assoc = heldout.without(dataclasses.replace(self.run.prepared.assoc, landmarks=self.landmarks), views, scenes)
        problem, result = heldout.calibrate(self.run.prepared, assoc, self.warm_params)
        self.iterations.append(result.iterations)
        return problem, result

    def predict(self, left_out: set[int], test: Sequence[Landmark]) -> np.ndarray:
        """Calibrate without the scenes ``left_out``; the cross-camera distances of the landmarks
        ``test`` (of those scenes, as recorded) under that calibration (m)."""
        run, prep = self.run, self.run.prepared
        problem, result = self.train(left_out)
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
    named, again = name_outliers(medians, lambda s, named: float(np.median(solver.predict(
        {t for t in scenes if fold[t] == fold[s]} | set(named), [lms[i] for i in of_scene[s]]))))
    rechecked = [(prep.data.scenes[s].index, v) for s, v in again]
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


# -- the fixed and attached landmarks (docs/model.md, "Held-out self-check", "Fixed and attached landmarks") --

LABELS = {"point_mm": "target points", "pixel_px": "target pixels", "position_mm": "target pose position",
          "orientation_deg": "target pose orientation"}


TargetMethod = Literal["k-fold", "leave-one-scene-out", "k-fold-segments"]


Leave = Callable[[int], tuple[set[int], set[int]]]  # fold -> (scene positions, views) it leaves out


def target_folds(run: RunResult) -> tuple[TargetMethod, int, np.ndarray, Leave] | None:
    """How the target observations are held out: (method, K, fold per target observation, fold -> (scenes,
    views) to leave out). Folds of scenes as for the free objects when MIN_SCENES or more scenes have target
    views; else (a rig recorded as one scene, e.g. a positioner in front of a metrology camera) its still
    segments per camera, in dataset order, interleaved (heldout.fold_of: pose_check's ``interleaved``). None
    with fewer than MIN_SCENES of those."""
    prep, full = run.prepared, run.problem
    views = [prep.data.views[v] for _, v in full.target_observations]
    scenes = sorted({v.scene for v in views})
    if len(scenes) >= MIN_SCENES:
        k = min(MAX_FOLDS, len(scenes))
        by_scene = fold_of_scenes(scenes, k)
        return ("leave-one-scene-out" if k == len(scenes) else "k-fold", k,
                np.array([by_scene[v.scene] for v in views], dtype=int),
                lambda f: ({s for s in scenes if by_scene[s] == f}, set()))
    unit = [(v.scene, v.camera, v.segment) for v in views]
    first = {u: i for i, u in reversed(list(enumerate(unit)))}  # dataset order: each unit at its first view
    order = sorted(first, key=lambda u: full.target_observations[first[u]][1])
    if len(order) < MIN_SCENES:
        return None
    k = min(MAX_FOLDS, len(order))
    by_unit = dict(zip(order, heldout.fold_of(len(order), k).tolist()))
    fold = np.array([by_unit[u] for u in unit], dtype=int)
    obs_views = np.array([v for _, v in full.target_observations], dtype=int)
    return "k-fold-segments", k, fold, lambda f: (set(), set(obs_views[fold == f].tolist()))


def check_targets(run: RunResult, status: Callable[[str], None] | None = None) -> TargetCheck | None:
    """The held-out self-check of the fixed and attached landmarks' observations of a solved run (docs/model.md,
    "Held-out self-check"); None without such observations or with too few scenes / segments to fold."""
    start = time.perf_counter()
    prep, full = run.prepared, run.problem
    folding = target_folds(run) if full.targets else None
    if folding is None:
        return None
    method, k, fold, leave = folding
    solver = Folds(run)
    measures = analysis.measures_of(full)
    held = {m.name: np.full(len(fold), np.nan) for m in measures}
    for f in range(k):
        if status is not None:
            status(f"self-check of the landmarks: calibrating without fold {f + 1} of {k}")
        _, result = solver.train(*leave(f))
        for name, e in heldout.errors(full, result.values).items():
            held[name][fold == f] = e[fold == f]
    inside = heldout.errors(full, run.solution.values)
    nominal = heldout.errors(full, full.initial)
    # a fold calibrates on (K−1)/K of the data: its parameters' covariance is about K/(K−1) × the full one's
    expected = heldout.expected(full, run.solution.values, k / (k - 1))
    pos = np.array([prep.data.views[v].scene for _, v in full.target_observations], dtype=int)
    index = {s: prep.data.scenes[s].index for s in sorted(set(pos.tolist()))}

    def again(name: str) -> Callable[[int, list[int]], float]:
        """The held-out median of a candidate scene (position) with the scenes named before it left out too."""
        def median(s: int, named: list[int]) -> float:
            at = np.isfinite(held[name]) & (pos == s)
            _, result = solver.train(leave(int(fold[at][0]))[0] | set(named))
            return float(np.median(heldout.errors(full, result.values)[name][at]))
        return median

    checks = [measure_check(m.name, m.unit, held[m.name], inside[m.name], nominal[m.name], expected[m.name],
                            pos if method != "k-fold-segments" else None, index, again(m.name)) for m in measures]

    def medians(e: dict[str, np.ndarray], at: np.ndarray) -> dict[str, float]:
        return {n: float(np.nanmedian(x[at])) for n, x in e.items() if np.isfinite(x[at]).any()}

    scenes = tuple(TargetScene(i, prep.data.scenes[s].bag.name, int((pos == s).sum()), medians(held, pos == s),
                               medians(inside, pos == s), medians(nominal, pos == s)) for s, i in index.items())
    generalises = all(c.fits and not c.overfits and not c.outlier_scenes for c in checks)
    outliers = tuple(sorted({s for c in checks for s in c.outlier_scenes}))
    return TargetCheck(method, k, tuple(checks), generalises, "; ".join(c.reading for c in checks), outliers, scenes,
                       held, inside, nominal, np.array([index[s] for s in pos.tolist()], dtype=int),
                       tuple(solver.iterations), time.perf_counter() - start)


def measure_check(name: str, unit: str, held: np.ndarray, inside: np.ndarray, nominal: np.ndarray, expected: float,
                  pos: np.ndarray | None, index: dict[int, int], again: Callable[[int, list[int]], float]
                  ) -> MeasureCheck:
    """One measure's figures and reading (:func:`judged`, as the free objects'): over-fitted when the held-out
    RMS exceeds GENERALISES_RATIO × the in-sample RMS (and NEGLIGIBLE × the prediction), not fitting when it
    exceeds EXPECTED_RATIO × what the noise and the covariance predict, and the outlier scenes
    (:func:`name_outliers`; ``pos``: per observation its scene position, ``index`` position -> scene index,
    ``again`` the re-check; None: folds of segments, no scenes to compare)."""
    of = np.isfinite(held)
    h, i, n = (analysis.Stats.of(x[of]) for x in (held, inside, nominal))
    overfits = not h.rms <= GENERALISES_RATIO * i.rms and not h.rms < NEGLIGIBLE * expected
    fits = bool(h.rms <= EXPECTED_RATIO * expected)
    named: list[int] = []
    per_scene: dict[int, float] = {}
    if pos is not None:
        per_scene = {s: float(np.median(held[of & (pos == s)])) for s in sorted(set(pos[of].tolist()))}
        named, _ = name_outliers(per_scene, again)

    def value(v: float) -> str:
        return f"{v:.3g} {unit}"

    head = (f"{LABELS.get(name, name)} held-out RMS {value(h.rms)} vs in-sample {value(i.rms)} "
            f"({value(expected)} expected from the noise and the covariance)")
    misfit = "" if fits else (
        f"the model does not fit: {h.rms / expected:.1f}× what the noise settings and the reported covariance "
        "predict — check the URDF (a link or joint the calibration does not free), the landmark's nominal pose "
        "and the noise settings")
    outlier = tuple(sorted(index[s] for s in named))
    return MeasureCheck(name, unit, h, i, n, expected, overfits, fits, outlier,
                        judged(head, not overfits, outlier, {index[s]: v for s, v in per_scene.items()}, value,
                               misfit))
