"""The stages of ``fgcalib run`` in order, as plain functions the commands and tests share.

config -> robot -> bags/observations -> association -> graph -> solve -> analysis -> export.
:func:`prepare` reads and associates, :func:`calibrate` builds, solves and analyses; writing the result
folder is result_folder.write_result (calibration.yaml's layout: calibration_file).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import replace

import numpy as np

from fg_calib import analysis, noise_model, reassociate
from fg_calib.association import (
    CHI2_MEDIAN,
    REJECT_MAX_FRACTION,
    REJECT_ROUNDS,
    associate,
    cross_camera_distances,
    outlying_views,
    reject_threshold,
    without_views,
)
from fg_calib.config import Config
from fg_calib.graph import ParamSpec, Problem, Values, build_problem, parameter_specs
from fg_calib.noise_model import NoiseEstimate
from fg_calib.observations import DataError, Dataset, load_dataset
from fg_calib.results import AssociationHistory, Prepared, RunResult
from fg_calib.robot import KinematicTree, Offsets
from fg_calib.solve import SolveResult, solve


def prepare(cfg: Config, progress: Callable[[str, int, int], None] | None = None,
            tree: KinematicTree | None = None, model: KinematicTree | None = None,
            status: Callable[[str], None] | None = None,
            intrinsics: Mapping[str, Mapping[str, float]] | None = None) -> Prepared:
    """Load the robot, read the bags and associate views into landmarks (no solving); ``progress(bag,
    done, total)`` per bag read, ``status(text)`` names the step after the reading.

    ``tree`` (default: the config's URDF) reads the bags (/tf angles) and is the Prepared's robot;
    ``model`` (default: ``tree``) is the robot association projects the views with: recalibrate passes
    ``tree.with_offsets(earlier offsets)``, so that the earlier calibration matches the new views, and
    ``intrinsics`` (camera name -> {fx: .., fy: .., ...}, :func:`with_intrinsics`) the intrinsics the earlier
    calibration refined, which then replace the recorded ones."""
    t_robot = time.perf_counter()
    tree = (tree or KinematicTree.load(cfg.robot.urdf, cfg.robot.base_frame)).with_landmarks(cfg.landmarks)
    model = model.with_landmarks(cfg.landmarks) if model is not None else None
    specs = parameter_specs(cfg, tree)
    t0 = time.perf_counter()
    data = load_dataset(cfg, tree, progress)
    if intrinsics:
        data = with_intrinsics(data, cfg, intrinsics)
    t1 = time.perf_counter()
    if status is not None:
        status(f"associating {len(data.views)} views")
    assoc = associate(data, model or tree, cfg.objects.surface_offset, cfg.objects.classes, cfg.association.gate,
                      cfg.association.labels, cfg.landmarks)
    t2 = time.perf_counter()
    if not assoc.landmarks and not assoc.targets:
        seen = ", ".join(f"{c}: {n} detections" for c, n in sorted(data.detections_per_camera.items())) \
            or "no detections"
        lost = data.dropped + assoc.dropped
        why = "; dropped: " + ", ".join(f"{reason} ({n})" for reason, n in lost.most_common(3)) if lost else ""
        under = " under the earlier calibration" if model is not None else ""
        raise DataError(
            f"no object was seen by two cameras in {len(data.bag_paths)} bag(s){under} ({seen}; "
            f"{len(data.views)} views{why}): check the cameras' topics and frames, and association.gate "
            f"(now {cfg.association.gate} m; raise it if the {'earlier calibration' if under else 'nominal model'} "
            "is far off)"
            + (", or set association.labels: ignore if the cameras disagree on classes"
               if cfg.association.labels == "strict" else ""))
    return Prepared(cfg, tree, specs, data, assoc, {"robot": t0 - t_robot, "read": t1 - t0, "associate": t2 - t1})


def with_intrinsics(data: Dataset, cfg: Config, given: Mapping[str, Mapping[str, float]]) -> Dataset:
    """``data`` with the intrinsics of the cameras named in ``given`` (camera name -> every entry of θ by name:
    fx, fy, cx, cy and the model's coefficients, px or unitless) in place of the recorded ones; DataError when
    an entry is missing or not finite."""
    out = dict(data.intrinsics)
    for c, intr in data.intrinsics.items():
        name = cfg.cameras[c].name
        if name not in given:
            continue
        values = given[name]
        missing = [n for n in intr.names if not isinstance(values.get(n), (int, float))]
        if missing or not all(np.isfinite([float(values[n]) for n in intr.names])):
            raise DataError(f"camera {name!r}: the earlier intrinsics {dict(values)} lack a finite "
                            f"{', '.join(missing) or 'value'} for {intr.model} ({', '.join(intr.names)}): give a "
                            "result of the same camera model", key=f"intrinsics.{name}.values")
        out[c] = replace(intr.with_vector(np.array([float(values[n]) for n in intr.names])),
                         source=f"{intr.source}, refined earlier")
    return replace(data, intrinsics=out)


def offsets_from(values: Values, specs: list[ParamSpec]) -> Offsets:
    origin = {s.joint: s.value(values) for s in specs if s.kind == "origin"}
    angle = {s.joint: float(s.value(values)[0]) for s in specs if s.kind == "angle"}
    return Offsets(origin, angle)


def radii_from(problem: Problem, values: Values) -> dict[str, float]:
    return problem.radii(values)


def solved_data(data: Dataset, problem: Problem, values: Values) -> Dataset:
    """``data`` with the intrinsics ``problem`` refines taken at ``values`` (``cameras[].intrinsics.free``):
    what a projection or back-projection under that solution (a view's ray, the cross-camera distances,
    a re-association) must use; ``data`` itself when nothing is refined."""
    if not problem.intrinsics:
        return data
    return replace(data, intrinsics={**data.intrinsics, **problem.solved_intrinsics(values)})


def check_redundancy(problem: Problem) -> None:
    """DataError unless the observations outnumber the unknowns (3 residuals per observation; 3 per
    landmark, one per free calibration axis and estimated radius): with no redundancy the priors
    decide the calibration and the variance factor and the error bars are undefined (NaN)."""
    n, landmarks = len(problem.observations), len(problem.landmark_keys)
    radii = len(problem.radius_keys)
    axes = len(analysis.calibration_axes(problem)) - radii
    fixed = problem.target_unknowns
    unknowns = 3 * landmarks + axes + radii + fixed
    rows = 3 * n + problem.data_rows
    n += len(problem.targets) + len(problem.pixels)
    if rows > unknowns:
        return
    parts = (f"{landmarks} landmark{'s' * (landmarks != 1)} x 3 + {axes} calibration ax{'i' if axes == 1 else 'e'}s"
             + (f" + {radii} radi{'us' if radii == 1 else 'i'}" if radii else "")
             + (f" + {fixed} fixed-landmark ax{'i' if fixed == 1 else 'e'}s" if fixed else ""))
    raise DataError(f"{n} observations ({rows} residuals) for {unknowns} unknowns ({parts}): "
                    f"{'fewer residuals than' if rows < unknowns else 'no more residuals than'} unknowns, so the "
                    "data cannot determine the calibration nor check its fit: record more scenes, or more objects "
                    "seen by both cameras")


def solve_with_second_look(prep: Prepared, build_and_solve: Callable[[Prepared], tuple[Problem, SolveResult]],
                           status: Callable[[str], None] | None = None,
                           ) -> tuple[Prepared, Problem, SolveResult, AssociationHistory]:
    """Solve; if some views lie beyond association.REJECT_SIGMA (what the robust kernel only bounds: a
    swapped or wrong match, a biased camera in one scene), associate once more under the solved model
    (which recovers swaps of close objects) and solve again, then reject the remaining outlying views by
    name (one per landmark a round) and solve again. Data without such views is solved once.
    ``status(text)`` says which of these steps runs."""
    cfg = prep.cfg
    say = status or (lambda _text: None)
    problem, result = build_and_solve(prep)
    first, rejected, reassociated, solves, second_look = (len(problem.observations) + len(problem.pixels), 0, False,
                                                          1, False)
    for _round in range(REJECT_ROUNDS):
        white = np.linalg.norm(analysis.data_residuals(problem, result.values), axis=1)
        threshold = reject_threshold(white)
        bad = outlying_views(problem.observations, white, threshold)
        if problem.pixels:  # 2-D views: their own threshold (2 degrees of freedom), the same rule
            white_px = np.linalg.norm(problem.pixel_whitened(result.values), axis=1)
            threshold_px = reject_threshold(white_px, CHI2_MEDIAN)
            bad.update(outlying_views(problem.pixel_observations, white_px, threshold_px))
            threshold = max(threshold, threshold_px) if len(white) else threshold_px
        if not bad:
            break
        if not reassociated:
            reassociated = True
            say(f"second look: {len(bad)} outlying views, associating again under the solved calibration")
            solved = prep.tree.with_offsets(offsets_from(result.values, prep.specs))
            again = associate(solved_data(prep.data, problem, result.values), solved, cfg.objects.surface_offset,
                              cfg.objects.classes, cfg.association.gate, cfg.association.labels, cfg.landmarks)
            changed = {lm.views for lm in again.landmarks} ^ {lm.views for lm in prep.assoc.landmarks}
            if again.landmarks and changed:
                again.dropped[f"re-associated under the first solve's calibration ({len(changed)} landmark "
                              "changes: views beyond the rejection threshold)"] += 1
                kept = {v for lm in again.landmarks for v in lm.views}
                for v in sorted(set(bad) - kept):  # the outlying views that now match nothing
                    view = prep.data.views[v]
                    again.dropped[f"view unmatched after the re-association ({bad[v]:.1f} σ > {threshold:.1f} σ "
                                  f"before): scene {view.scene}, {prep.data.cameras[view.camera].name} camera, "
                                  f"{view.label}"] += 1
                prep = replace(prep, assoc=again)
                say("second look: solving the re-associated data")
                problem, result = build_and_solve(prep)
                solves, second_look = solves + 1, True
                continue
        rejected += len(bad)
        if rejected > REJECT_MAX_FRACTION * first:
            break
        assoc = without_views(prep.data, prep.assoc, bad, threshold)
        if not assoc.landmarks:
            break
        prep = replace(prep, assoc=assoc)
        say(f"second look: solving without {rejected} outlying views")
        problem, result = build_and_solve(prep)
        solves += 1
    return prep, problem, result, AssociationHistory("fixed", solves, rejected, second_look=second_look)


def associate_and_solve(prep: Prepared, build_and_solve: Callable[[Prepared], tuple[Problem, SolveResult]],
                        status: Callable[[str], None] | None = None,
                        ) -> tuple[Prepared, Problem, SolveResult, AssociationHistory]:
    """The association's solve loop: association.method fixed is :func:`solve_with_second_look`;
    predicted re-associates under every solution's uncertainty until stable, then a χ² pass
    (reassociate.associate_and_solve)."""
    # 2-D views have no predicted 3-D point: their scenes are associated on rays (association.add_ray_landmarks)
    if prep.cfg.association.method == "fixed" or any(v.kind == "pixel" for v in prep.data.views):
        return solve_with_second_look(prep, build_and_solve, status)
    out = reassociate.associate_and_solve(prep, build_and_solve, status)
    return out.prepared, out.problem, out.result, AssociationHistory(
        "predicted", out.solves, out.rejected, len(out.rounds), tuple(r.landmarks for r in out.rounds),
        tuple(r.changed for r in out.rounds))


def solve_estimating_noise(prep: Prepared, build_and_solve: Callable[[Prepared], tuple[Problem, SolveResult]],
                           status: Callable[[str], None] | None = None,
                           ) -> tuple[Prepared, Problem, SolveResult, NoiseEstimate, AssociationHistory]:
    """noise.estimate (docs/model.md, "Noise estimated from the data"): solve, then alternate the noise
    estimate (noise_model.estimate at the current solution) with a solve under it until no scale changes
    by more than noise_model.CONVERGED between two estimates (at most noise_model.OUTER_ROUNDS
    estimates); then the association's solve loop (:func:`associate_and_solve`: the second look, or the
    predicted re-association) judges the views under the estimated noise, and if it changed the
    landmarks the alternation runs again on the views kept. (Judged under a noise setting that does not
    fit, good views with large static errors would be rejected and the static part then underestimated.)
    Returns the last solve, with ``prep.cfg``'s estimated cameras carrying the noise it used, and the
    last estimate."""
    say = status or (lambda _text: None)
    configured, names = prep.cfg, [c.name for c in prep.cfg.cameras]
    shapes = noise_model.camera_noises(configured)
    est: NoiseEstimate | None = None

    def alternate(prep: Prepared, problem: Problem, result: SolveResult) -> tuple[Prepared, Problem, SolveResult]:
        nonlocal est
        for _round in range(noise_model.OUTER_ROUNDS):
            say(f"noise estimate {1 + (est.rounds if est else 0)}")
            # every data factor's view, in analysis.LinearModel's order: free 3-D, free 2-D, the targets'
            views = [prep.data.views[v] for _, v in
                     problem.observations + problem.pixel_observations + problem.target_observations]
            obs = noise_model.Observations.of_views(views)
            est = noise_model.estimate(analysis.linear_model(problem, result.values), obs, configured, names,
                                       shapes, est)
            if est.converged:
                break
            prep = replace(prep, cfg=noise_model.with_estimated_noise(configured, est))
            say(f"solving under noise estimate {est.rounds}")
            problem, result = build_and_solve(prep)
        return prep, problem, result

    prep, problem, result = alternate(prep, *build_and_solve(prep))
    kept = prep.assoc
    prep, problem, result, history = associate_and_solve(prep, build_and_solve, status)
    if prep.assoc is not kept:
        prep, problem, result = alternate(prep, problem, result)
    assert est is not None
    return prep, problem, result, est, history


def calibrate(prep: Prepared, prior_means: Mapping[str, np.ndarray] | None = None,
              initial_locals: Mapping[str, np.ndarray] | None = None,
              progress: Callable[[int, float], None] | None = None,
              solver: Callable[[Problem], SolveResult] | None = None,
              problem_hook: Callable[[Problem], Problem] | None = None,
              redundancy: bool = True, status: Callable[[str], None] | None = None) -> RunResult:
    """Build, solve and analyse. ``solver`` replaces the batch solve (e.g. incremental.isam2_solver);
    ``problem_hook`` may edit the built problem first (e.g. recalibrate's joint prior). Raises DataError
    before solving when the data has no redundancy (:func:`check_redundancy`), unless ``redundancy``
    is False (a subset solved only to compare with others, as the spread experiment's single scenes).
    ``progress(iteration, error)`` per solver iteration; ``status(text)`` names the step (building, the
    second look, covariance, observability)."""
    cfg = prep.cfg
    say = status or (lambda _text: None)
    t0 = time.perf_counter()
    building = [0.0]  # s spent building (the second look may build and solve more than once)

    def build_and_solve(prep: Prepared) -> tuple[Problem, SolveResult]:
        start = time.perf_counter()
        say(f"building the graph ({len(prep.assoc.landmarks)} landmarks)")
        problem = build_problem(prep.cfg, prep.tree, prep.data, prep.assoc, prep.specs, prior_means, initial_locals)
        if problem_hook is not None:
            problem = problem_hook(problem)
        if redundancy:
            check_redundancy(problem)
        building[0] += time.perf_counter() - start
        say(f"solving ({len(problem.observations)} observations)")
        return problem, (solve(problem.graph, problem.initial, cfg.solver, progress, problem.settled,
                               problem.prepare) if solver is None else solver(problem))

    recorded = prep.assoc
    estimate = None
    if noise_model.estimating(prep.cfg):
        prep, problem, result, estimate, history = solve_estimating_noise(prep, build_and_solve, status)
    else:
        prep, problem, result, history = associate_and_solve(prep, build_and_solve, status)
    t2 = time.perf_counter()
    t1 = t0 + building[0]
    say("covariance")
    post = analysis.posterior(problem, result.values)
    say("observability")
    obs = analysis.observability(problem, result.values, post, prep.tree)
    t3 = time.perf_counter()
    say("residuals and cross-camera distances")
    offsets = offsets_from(result.values, prep.specs)
    radii = radii_from(problem, result.values)
    before_offsets = offsets_from(problem.initial, prep.specs)
    before_radii = radii_from(problem, problem.initial)
    timings = dict(prep.timings, build=t1 - t0, solve=t2 - t1, covariance=t3 - t2)
    return RunResult(
        prep, problem, result, post, obs, offsets, radii,
        cross_camera_distances(solved_data(prep.data, problem, problem.initial), prep.assoc, prep.tree,
                               before_offsets, before_radii),
        cross_camera_distances(solved_data(prep.data, problem, result.values), prep.assoc, prep.tree, offsets,
                               radii),
        analysis.residual_norms(problem, problem.initial), analysis.residual_norms(problem, result.values),
        timings, recorded=None if prep.assoc is recorded else recorded, noise_estimate=estimate,
        association=history)
