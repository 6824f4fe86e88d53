"""Incremental solving with gtsam.ISAM2 (``fgcalib run --incremental``): scenes are added one by one.

The first update carries the parameter variables with their priors and barriers (and the class
radii, when estimated; an attached landmark's estimated axes are parameters too); then each scene adds its
landmarks (initialised from the nominal model) and their observation factors -- also its views of fixed
and attached landmarks (one factor per view), a fixed landmark's variable and prior with the first scene
that sees it -- and ISAM2 updates the estimate without re-solving from scratch (one
``update()`` per scene; its Bayes tree is re-eliminated only where the new factors touch it, and
variables are relinearised only when their step exceeds the relinearisation threshold). After the
last scene, further ``update()`` calls without new factors iterate Gauss–Newton on the whole graph
until the largest parameter step is tiny, so the answer matches a batch solve of the same graph.

Settings (not user options): relinearise after every update (``relinearizeSkip = 1``) any variable
whose step exceeds ``RELINEARIZE`` (m or rad), wildfire threshold 0 (every step is back-substituted
exactly), and stop when a final update moves no parameter by more than ``STEP_TOLERANCE`` times
its magnitude (plus ``STEP_ABSOLUTE``).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import gtsam
import numpy as np

from fg_calib.graph import keys
from fg_calib.graph.build import Problem
from fg_calib.observations import Dataset
from fg_calib.solve import SolveResult

RELINEARIZE = 1e-9  # m or rad: a variable whose step exceeds this is relinearised
STEP_TOLERANCE = 1e-10  # relative parameter change of a final update that counts as converged
STEP_ABSOLUTE = 1e-13  # m or rad, for parameters at ~0
MAX_FINAL_UPDATES = 50


def _parameter_vector(values: gtsam.Values, problem: Problem) -> np.ndarray:
    out = []
    for s in problem.specs:
        out.append(s.logmap(values))
    for key in problem.radius_keys.values():
        out.append(np.asarray(values.atVector(key), dtype=np.float64))
    return np.concatenate(out) if out else np.zeros(0)


def isam2_solver(data: Dataset,
                 progress: Callable[[int, float], None] | None = None) -> Callable[[Problem], SolveResult]:
    """A ``pipeline.calibrate`` solver hook (``solver=``) adding the scenes of ``data`` in order."""

    def run(problem: Problem) -> SolveResult:
        start = time.perf_counter()
        isam = _isam2()
        updates = _add_scenes(isam, problem, data, progress)
        total = 1 + len(updates)
        status, final = _iterate(isam, problem)
        total += final
        values = isam.calculateEstimate()
        graph = problem.graph
        return SolveResult(status, "isam2", total, float(graph.error(problem.initial)), float(graph.error(values)),
                           time.perf_counter() - start, values,
                           {"updates_per_scene": updates, "final_updates": final,
                            "relinearize_threshold": RELINEARIZE})

    return run


def _isam2() -> gtsam.ISAM2:
    """ISAM2 with the module's settings (see the module doc)."""
    params = gtsam.ISAM2Params()
    params.setRelinearizeThreshold(RELINEARIZE)
    params.relinearizeSkip = 1
    gn = gtsam.ISAM2GaussNewtonParams()
    gn.setWildfireThreshold(0.0)
    params.setOptimizationParams(gn)
    return gtsam.ISAM2(params)


def _add_scenes(isam: gtsam.ISAM2, problem: Problem, data: Dataset,
                progress: Callable[[int, float], None] | None) -> list[dict[str, int]]:
    """The first update (parameters, priors and barriers), then one update per scene with its landmarks
    and their observation factors; returns what each scene's update added."""
    observation_scenes = [data.views[v].scene for _, v in problem.observations]
    kinds = {k: "point" for k in problem.landmark_keys}
    kinds.update({s.key: "pose" for s in problem.specs if s.kind == "origin"})
    kinds.update({k: "pose" if o.target.kind == "pose" else "point" for o in problem.targets
                  if (k := o.target.key) is not None and k in problem.target_keys.values()})

    initial = problem.initial
    by_scene: dict[int, list[int]] = {}  # scene -> its segment factors (a still segment lies in one scene)
    for f, rows in enumerate(problem.segment_rows):
        by_scene.setdefault(int(observation_scenes[rows[0]]), []).append(f)
    # the 2-D views' factors follow the segment factors in data_graph (build.add_pixels), one per view
    pixels: dict[int, list[int]] = {}
    for i, (_lm, v) in enumerate(problem.pixel_observations):
        pixels.setdefault(data.views[v].scene, []).append(i)
    targets: dict[int, list[int]] = {}  # scene -> its target observations (fixed and attached landmarks)
    for i, (_t, v) in enumerate(problem.target_observations):
        targets.setdefault(data.views[v].scene, []).append(i)
    fixed = set(problem.target_keys.values())

    # first update: parameters, priors and barriers
    first = gtsam.NonlinearFactorGraph()
    first.push_back(problem.prior_graph)
    theta = gtsam.Values()
    for key in problem.parameter_keys:
        _copy(theta, initial, kinds, key)
    isam.update(first, theta)
    updates: list[dict[str, int]] = []
    total = 1
    for scene in sorted(set(by_scene) | set(pixels) | set(targets)):
        graph = gtsam.NonlinearFactorGraph()
        theta = gtsam.Values()
        seen: set[int] = set()
        observations = 0
        for i in pixels.get(scene, []):
            graph.push_back(problem.data_graph.at(len(problem.segments) + i))
            observations += 1
            key = keys.L(problem.pixel_observations[i][0])
            if key not in seen:
                seen.add(key)
                _copy(theta, initial, kinds, key)
        for i in targets.get(scene, []):
            graph.push_back(problem.data_graph.at(problem.target_factors[i]))
            observations += 1
            fixed_key = problem.targets[i].target.key
            # a fixed landmark first seen: its variable and its prior come with this scene
            if fixed_key in fixed and fixed_key not in seen and not isam.valueExists(fixed_key):
                assert fixed_key is not None
                seen.add(fixed_key)
                _copy(theta, initial, kinds, fixed_key)
                if fixed_key in problem.fixed_priors:
                    graph.push_back(problem.data_graph.at(problem.fixed_priors[fixed_key]))
        for f in by_scene.get(scene, []):
            graph.push_back(problem.data_graph.at(f))
            observations += len(problem.segment_rows[f])
            for i in problem.segment_rows[f]:
                key = problem.landmark_keys[problem.observations[i][0]]
                if key not in seen:
                    seen.add(key)
                    _copy(theta, initial, kinds, key)
        isam.update(graph, theta)
        total += 1
        updates.append({"scene": scene, "updates": 1, "landmarks": len(seen), "observations": observations})
        if progress is not None:
            progress(total, float("nan"))
    return updates


def _iterate(isam: gtsam.ISAM2, problem: Problem) -> tuple[str, int]:
    """Updates without new factors (Gauss–Newton on the whole graph) until no parameter moves:
    (status, number of these updates)."""
    prev = _parameter_vector(isam.calculateEstimate(), problem)
    status, final = "max_iterations", 0
    for final in range(1, MAX_FINAL_UPDATES + 1):  # noqa: B007 - the count is reported after the loop
        isam.update()
        cur = _parameter_vector(isam.calculateEstimate(), problem)
        step = np.abs(cur - prev)
        prev = cur
        if np.all(step <= STEP_TOLERANCE * np.abs(cur) + STEP_ABSOLUTE):
            status = "converged"
            break
    return status, final


def _copy(dst: gtsam.Values, src: gtsam.Values, kinds: dict[int, str], key: int) -> None:
    """Insert ``src``'s value of ``key`` into ``dst``, with the type build_problem gave it."""
    if kinds.get(key) == "point":
        dst.insert(key, np.asarray(src.atPoint3(key), dtype=np.float64))
    elif kinds.get(key) == "pose":
        dst.insert(key, src.atPose3(key))
    else:
        dst.insert(key, np.asarray(src.atVector(key), dtype=np.float64))
