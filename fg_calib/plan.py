"""``fgcalib plan``: which arm poses to record next (docs/outputs.md, "Planning what to record").

Each candidate arm configuration is checked for feasibility with the simulator's model (joint limits,
moving links above the table, every camera seeing enough of the table region: sim.plan), then turned
into the views it would give: a grid over the scenario's ``objects.region``, each grid point seen by
every camera whose field of view and range holds it, at the nominal kinematics, with the config's
view noise (n = camera rate · scenes.duration frames). A candidate is its own scene: its grid points are
its own landmarks, eliminated with it, so the candidates' informations add. Each grid point's
information is weighted by (objects per layout) / (grid points), the expected information of the
scenario's objects placed uniformly on the region.

Selection is greedy with lazy evaluation (Minoux): D-optimal (log det of the information on the
observable subspace, prior-scaled; submodular, so the lazy greedy is the plain greedy) by default;
A-optimal on named axes, or the predicted cross-camera error over the candidates' workspace, as
options (not submodular: those re-evaluate every candidate each round, still cheap: 15×15 inverses).
Lengths m, angles rad, errors mm.
"""

from __future__ import annotations

import heapq
import itertools
import math
import os
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fg_calib import analysis, calibration_file, collision, se3
from fg_calib.association import Association, Landmark, class_radius
from fg_calib.config import Config, read_yaml
from fg_calib.errors import InputError, PlanError
from fg_calib.graph import Problem, Values, build_problem, parameter_specs
from fg_calib.observations import Dataset, View, camera_chains
from fg_calib.robot import NO_OFFSETS, KinematicTree
from fg_calib.sim.model import Model, build_model, did_you_mean
from fg_calib.sim.plan import clearance_violation, in_view, limit_violation
from fg_calib.sim.scenario import Scenario

CRITERIA = ("D", "A", "error")
GRID = (5, 6)  # grid points over objects.region along x and y
NULL_RELATIVE = 1e-9  # eigenvalue / largest (prior-scaled) below which a direction counts as unobservable
FORMAT = "fg_calib plan 1"


@dataclass(frozen=True)
class Candidate:
    name: str
    q: dict[str, float]  # actuated joints, rad or m
    problem: str | None  # why it is infeasible (None: feasible)
    seen: tuple[int, ...] = ()  # grid points each camera sees


@dataclass(frozen=True)
class Plan:
    criterion: str
    axes: list[str]
    units: list[str]
    chosen: list[int]  # indices into candidates, in the order chosen
    gains: list[float]  # criterion improvement of each chosen pose
    candidates: list[Candidate]
    sigma_before: np.ndarray
    sigma_after: np.ndarray
    error_before_mm: float
    error_after_mm: float
    unobservable: list[dict[str, Any]]
    self_collision: str
    joints: list[str]
    # per chosen pose, the planned objects ({label, xyz} in the base frame, m): fgcalib plan --objects N
    objects: list[list[dict[str, Any]]] | None = None


def scenario_model(sc: Scenario) -> Model:
    """The scenario's robot at its nominal kinematics (the planner does not know the truth)."""
    model = build_model(sc, np.random.default_rng(0))
    return replace(model, truth=NO_OFFSETS)


def parse_pairs(items: Sequence[str]) -> list[tuple[str, str]]:
    """``--allow-collision LINK_A,LINK_B`` values as link pairs."""
    out = []
    for item in items:
        parts = [x.strip() for x in item.split(",")]
        if len(parts) != 2 or not all(parts):
            raise PlanError(f"--allow-collision {item}: expected two link names separated by a comma (LINK_A,LINK_B)")
        out.append((parts[0], parts[1]))
    return out


def collision_checker(sc: Scenario, model: Model, allowed: Sequence[tuple[str, str]] = (),
                      srdf: Path | None = None) -> collision.Checker:
    """The self-collision test of the scenario's URDF (its collision geometry; adjacent links, the
    ``allowed`` pairs and an SRDF's disabled pairs skipped)."""
    parent_of = {j.child: j.parent for j in model.tree.joints.values()}
    try:
        pairs = list(allowed) + (collision.srdf_pairs(srdf) if srdf is not None else [])
        return collision.checker(sc.robot.urdf, parent_of, pairs)
    except InputError as err:
        raise PlanError(str(err)) from None


def read_candidates(path: Path, sc: Scenario, model: Model) -> list[tuple[str, dict[str, float]]]:
    """Candidates from YAML: a list of {joint: value} maps or names of the scenario's poses, or a
    mapping with ``poses:`` such a list (a plan.yaml's poses, each with ``joints:``, work too)."""
    raw = read_yaml(path, PlanError, "candidates file")
    if isinstance(raw, dict) and "poses" in raw:
        raw = raw["poses"]
    if not isinstance(raw, list) or not raw:
        raise PlanError(f"{path}: expected a non-empty list of poses ({{joint: angle}} maps or pose names)")
    out = []
    for i, item in enumerate(raw):
        name = f"candidate_{i}"
        if isinstance(item, dict) and isinstance(item.get("joints"), dict):
            name, item = str(item.get("name", name)), item["joints"]
        if isinstance(item, str):
            if item not in sc.poses:
                raise PlanError(f"{path}: [{i}]: no pose named {item!r} in the scenario's poses"
                                f"{did_you_mean(item, sorted(sc.poses))}")
            name, item = item, sc.poses[item]
        if not isinstance(item, dict):
            raise PlanError(f"{path}: [{i}]: expected a {{joint: angle}} map or a pose name, got {item!r}")
        q = {j: 0.0 for j in model.actuated}
        for j, v in item.items():
            if j not in q:
                raise PlanError(f"{path}: [{i}]: {j!r} is not an actuated joint of the URDF"
                                f"{did_you_mean(str(j), model.actuated)} (actuated: {', '.join(model.actuated)})")
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise PlanError(f"{path}: [{i}].{j}: expected a finite number, got {v!r}")
            q[j] = float(v)
        out.append((name, q))
    return out


def sample_candidates(model: Model, n: int, seed: int) -> list[tuple[str, dict[str, float]]]:
    """``n`` configurations uniform within the URDF's joint limits (±π where a joint has none)."""
    rng = np.random.default_rng(seed)
    lo = np.array([model.limits.get(j, (-math.pi, math.pi))[0] for j in model.actuated])
    hi = np.array([model.limits.get(j, (-math.pi, math.pi))[1] for j in model.actuated])
    return [(f"sample_{i}", dict(zip(model.actuated, (lo + rng.uniform(size=len(lo)) * (hi - lo)).tolist())))
            for i in range(n)]


def sample_around(sc: Scenario, model: Model, n: int, seed: int, spread: float) -> list[tuple[str, dict[str, float]]]:
    """``n`` configurations uniform within ±``spread`` (rad or m) of the scenario's named poses (taken in
    turn), clipped to the joint limits."""
    if not sc.poses:
        raise PlanError("--around needs the scenario's 'poses:' (named arm poses to sample around)")
    rng = np.random.default_rng(seed)
    names = sorted(sc.poses)
    out = []
    for i in range(n):
        centre = {j: 0.0 for j in model.actuated} | {j: float(v) for j, v in sc.poses[names[i % len(names)]].items()}
        q = {}
        for j in model.actuated:
            lo, hi = model.limits.get(j, (-math.inf, math.inf))
            q[j] = float(min(max(centre[j] + rng.uniform(-spread, spread), lo), hi))
        out.append((f"{names[i % len(names)]}_{i}", q))
    return out


def region_grid(sc: Scenario) -> tuple[np.ndarray, list[str]]:
    """Grid points (n, 3) on objects.region, each at the centre height (m) of its class, and the class
    labels, the scenario's classes (those a scene can hold) taken in turn, so that every class's
    radius appears in the information when radii are estimated."""
    r = sc.objects.region
    classes = [(lab, c) for lab, c in sc.objects.classes.items()
               if (c.count if isinstance(c.count, int) else max(c.count)) > 0] or list(sc.objects.classes.items())
    xs = np.linspace(r.x[0], r.x[1], GRID[0])
    ys = np.linspace(r.y[0], r.y[1], GRID[1])
    pts, labels = [], []
    for i, (x, y) in enumerate((x, y) for x in xs for y in ys):
        lab, cls = classes[i % len(classes)]
        pts.append([x, y, r.table_height + cls.radius])
        labels.append(lab)
    return np.array(pts), labels


def objects_per_layout(sc: Scenario) -> float:
    """Objects a scene of the scenario holds on average (the classes' counts, a range's midpoint)."""
    return float(sum((c.count if isinstance(c.count, int) else sum(c.count) / 2.0)
                     for c in sc.objects.classes.values()))


def check(sc: Scenario, model: Model, name: str, q: dict[str, float], grid: np.ndarray,
          collider: collision.Checker | None = None) -> Candidate:
    """Feasibility of one configuration: limits, clearance, no self-collision (when ``collider`` is
    given and the URDF has collision geometry), every camera sees at least scenes.min_visible grid points
    of objects.region (room for that many objects) and at least one point every camera sees."""
    bad = limit_violation(model, q)
    poses = model.true_poses(q)
    bad = bad or clearance_violation(sc, model, poses)
    if not bad and collider is not None:
        hit = collider.collision(poses)
        if hit is not None:
            bad = (f"self-collision: links {hit[0]} and {hit[1]} collide (their bounding volumes overlap; "
                   f"--allow-collision {hit[0]},{hit[1]} if the pair may touch)")
    if bad:
        return Candidate(name, q, bad)
    seen = [in_view(c, se3.apply(se3.inverse(poses[c.frame]), grid)) for c in sc.cameras]
    counts = tuple(int(s.sum()) for s in seen)
    if min(counts) < sc.scenes.min_visible:
        cams = ", ".join(f"{c.name} sees {n}" for c, n in zip(sc.cameras, counts))
        return Candidate(name, q, f"too few of objects.region's {len(grid)} grid points in view ({cams}; "
                                  f"scenes.min_visible = {sc.scenes.min_visible})", counts)
    if not np.logical_and.reduce(seen).any():
        return Candidate(name, q, "no part of objects.region is seen by every camera", counts)
    return Candidate(name, q, None, counts)


@dataclass
class Views:
    """The synthetic views of the feasible candidates, built into one Problem."""

    problem: Problem
    groups: list[list[int]]  # per candidate (feasible order): its data factors (indices into data_graph)
    weight: float
    labels: list[str]  # per landmark (problem.landmark_keys order): its class


def build_views(cfg: Config, tree: KinematicTree, sc: Scenario, cands: Sequence[Candidate],
                grid: np.ndarray, labels: Sequence[str], masks: Sequence[np.ndarray] | None = None,
                per_point: bool = False) -> Views:
    """The candidates' views of the grid points every camera sees (``masks``: per candidate, only these
    grid points: its planned objects). ``per_point``: every (candidate, grid point) is its own group,
    candidate-major (group k·len(grid) + g), for the information of single object placements."""
    cams = camera_chains(cfg, tree)
    by_name = {c.name: c for c in sc.cameras}
    radius = {lab: class_radius(lab, cfg.objects.surface_offset, cfg.objects.classes) for lab in set(labels)}
    views: list[View] = []
    landmarks: list[Landmark] = []
    for k, cand in enumerate(cands):
        poses = {c.frame: tree.fk(c.frame, cand.q) for c in cams}
        local = {c.name: se3.apply(se3.inverse(poses[c.frame]), grid) for c in cams}
        spec = [by_name.get(c.name) for c in cams]
        if any(s is None for s in spec):
            missing = [c.name for c, s in zip(cams, spec) if s is None]
            raise PlanError(f"the scenario has no camera named {missing[0]!r} (the config's cameras must be "
                            "the scenario's, by name)")
        vis = [in_view(s, local[c.name]) for c, s in zip(cams, spec) if s is not None]
        if masks is not None:
            vis.append(np.asarray(masks[k], dtype=bool))
        for g in np.flatnonzero(np.logical_and.reduce(vis)).tolist():
            scene = k * len(grid) + g if per_point else k
            idx = []
            for c, (cam, s) in enumerate(zip(cams, spec)):
                assert s is not None
                p = local[cam.name][g]
                z = p - radius[labels[g]] * p / np.linalg.norm(p)
                n = max(1, int(round(s.rate * sc.scenes.duration)))
                views.append(View(scene, c, 0, labels[g], z, n,
                                  np.array([cand.q.get(j, 0.0) for j in cam.joints]), 0.0, 0.0))
                idx.append(len(views) - 1)
            landmarks.append(Landmark(len(landmarks), scene, labels[g], tuple(idx), grid[g].copy()))
    data = Dataset(cams, [], views, Counter(), Counter(), [])
    problem = build_problem(cfg, tree, data, Association(landmarks, Counter()), parameter_specs(cfg, tree))
    # a data factor holds one still segment of one camera (graph.build): here one candidate's views
    scene_of = {lm.index: lm.scene for lm in landmarks}
    groups: list[list[int]] = [[] for _ in range(len(cands) * (len(grid) if per_point else 1))]
    for i, rows in enumerate(problem.segment_rows):
        owners = {scene_of[problem.observations[r][0]] for r in rows.tolist()}
        assert len(owners) == 1, "a data factor spans two candidates"
        groups[owners.pop()].append(i)
    return Views(problem, groups, objects_per_layout(sc) / len(grid), [lm.label for lm in landmarks])


def prior_information(axes: Sequence[analysis.Axis], result: Path | None, reset: Sequence[str]) -> np.ndarray:
    """The current information over ``axes``: the priors alone, or a result's posterior (its
    covariance inverted; axes it lacks, and the joints in ``reset``, at their priors)."""
    h = np.diag([1.0 / a.prior_sigma**2 for a in axes])
    if result is None:
        if reset:
            raise PlanError("--reset needs --from RESULT_DIR (without it every parameter starts at its prior)")
        return h
    try:
        doc = calibration_file.load(result)
    except InputError as err:
        raise PlanError(str(err)) from None
    cov = doc.get("covariance") or {}
    names, matrix = list(cov.get("names") or []), np.asarray(cov.get("matrix") or [], dtype=float)
    index = {a.name: i for i, a in enumerate(axes)}
    bad = [j for j in reset if not any(n.rsplit(".", 1)[0] == j for n in index)]
    if bad:
        raise PlanError(f"--reset {bad[0]}: no calibrated axis of that joint (axes: {', '.join(index)})")
    keep = [(k, index[n]) for k, n in enumerate(names) if n in index and n.rsplit(".", 1)[0] not in reset]
    if not keep:
        raise PlanError(f"{result}: its covariance names none of the config's axes ({', '.join(index)})")
    rows, cols = [k for k, _ in keep], [i for _, i in keep]
    sub = matrix[np.ix_(rows, rows)]
    h[np.ix_(cols, cols)] = np.linalg.pinv(0.5 * (sub + sub.T), rcond=1e-12)
    return h


def observable_basis(total: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Orthonormal basis (prior-scaled coordinates) of the directions some candidate informs."""
    w, v = np.linalg.eigh(scale[:, None] * total * scale[None, :])
    top = float(w.max()) if len(w) else 0.0
    return v[:, w > NULL_RELATIVE * max(top, 1e-300)]


Score = Callable[[np.ndarray], float]  # information -> criterion value to maximise


def make_score(criterion: str, scale: np.ndarray, basis: np.ndarray, chosen_axes: Sequence[int],
               error_metric: np.ndarray) -> Score:
    def d_opt(h: np.ndarray) -> float:
        m = basis.T @ (scale[:, None] * h * scale[None, :]) @ basis
        return float(np.linalg.slogdet(m)[1])

    def a_opt(h: np.ndarray) -> float:
        cov = np.linalg.inv(h)
        return -float(np.trace(cov[np.ix_(chosen_axes, chosen_axes)]))

    def err(h: np.ndarray) -> float:
        return -float(np.trace(np.linalg.inv(h) @ error_metric))

    return {"D": d_opt, "A": a_opt, "error": err}[criterion]


def greedy(infos: Sequence[np.ndarray], h0: np.ndarray, k: int, score: Score,
           lazy: bool = True) -> tuple[list[int], list[float]]:
    """K candidates, each the best addition to those before it. ``lazy``: a candidate's last gain bounds
    its next (exactly so for a submodular score such as D's log det), so only the top of the heap is
    re-evaluated; otherwise every candidate is re-evaluated each round (for A and error, not submodular)."""
    h = h0.copy()
    base = score(h)
    heap = [(-math.inf, i, -1) for i in range(len(infos))]  # (−gain bound, candidate, round evaluated)
    heapq.heapify(heap)
    chosen: list[int] = []
    gains: list[float] = []
    for rnd in range(k):
        if not lazy:
            heap = [(-(score(h + infos[i]) - base), i, rnd) for _n, i, _s in heap]
            heapq.heapify(heap)
        while True:
            _neg, i, seen = heapq.heappop(heap)
            if seen == rnd:
                break
            heapq.heappush(heap, (-(score(h + infos[i]) - base), i, rnd))
        chosen.append(i)
        h = h + infos[i]
        new = score(h)
        gains.append(new - base)
        base = new
    return chosen, gains


def exhaustive(infos: Sequence[np.ndarray], h0: np.ndarray, k: int, score: Score) -> tuple[tuple[int, ...], float]:
    """The best ``k``-subset by enumeration (small cases only) and its score."""
    best: tuple[tuple[int, ...], float] = ((), -math.inf)
    for combo in itertools.combinations(range(len(infos)), k):
        s = score(h0 + sum((infos[i] for i in combo), np.zeros_like(h0)))
        if s > best[1]:
            best = (combo, s)
    return best


def error_metric(problem: Problem, values: Values, axes: Sequence[analysis.Axis]) -> np.ndarray:
    """M with trace(Σ·M) = the mean squared cross-camera distance (m²) of an object seen by two cameras,
    over the candidates' grid points, that a parameter error of covariance Σ makes."""
    jac = analysis.object_jacobians(problem, values, axes)
    by_lm: dict[int, list[int]] = {}
    for i, (lm, _v) in enumerate(problem.observations):
        by_lm.setdefault(lm, []).append(i)
    m = np.zeros((len(axes), len(axes)))
    count = 0
    for rows in by_lm.values():
        for a, b in itertools.combinations(rows, 2):
            d = jac[a] - jac[b]
            m += d.T @ d
            count += 1
    return m / max(count, 1)


def parameter_axes(names: Sequence[str], axes: Sequence[analysis.Axis]) -> list[int]:
    """Indices of the axes named (a full axis name, or a parameter/joint name for all its axes)."""
    out: list[int] = []
    for n in names:
        hit = [i for i, a in enumerate(axes) if a.name == n or a.name.rsplit(".", 1)[0] == n]
        if not hit:
            raise PlanError(f"--parameters {n}: not a calibrated axis or parameter"
                            f"{did_you_mean(n, [a.name for a in axes])} (axes: {', '.join(a.name for a in axes)})")
        out += [i for i in hit if i not in out]
    return out


@dataclass
class Setup:
    """Everything the selection needs: the candidates, the feasible ones' informations, the current
    information, the score and the error metric (over the calibration axes, in ``axes`` order)."""

    candidates: list[Candidate]
    feasible: list[int]  # indices into candidates
    infos: list[np.ndarray]  # per feasible candidate
    h0: np.ndarray
    metric: np.ndarray
    score: Score
    axes: list[analysis.Axis]
    joints: list[str]
    views: Views
    tree: KinematicTree
    grid: np.ndarray
    labels: list[str]  # per grid point
    collider: collision.Checker

    def error_mm(self, chosen: Sequence[int]) -> float:
        """Predicted cross-camera error (mm) after adding the feasible candidates ``chosen``."""
        h = self.h0 + sum((self.infos[i] for i in chosen), np.zeros_like(self.h0))
        return 1000.0 * math.sqrt(max(float(np.trace(np.linalg.inv(h) @ self.metric)), 0.0))


def prepare(cfg: Config, sc: Scenario, raw: Sequence[tuple[str, dict[str, float]]], k: int,
            criterion: str = "D", parameters: Sequence[str] = (), result: Path | None = None,
            reset: Sequence[str] = (), collider: collision.Checker | None = None) -> Setup:
    """The candidates checked and turned into information; ``collider`` (default: the scenario URDF's
    collision geometry, adjacent links skipped) refuses self-colliding candidates."""
    if criterion not in CRITERIA:
        raise PlanError(f"--criterion {criterion}: expected one of {', '.join(CRITERIA)}")
    if criterion == "A" and not parameters:
        raise PlanError("--criterion A needs --parameters NAMES (the axes whose variance to minimise)")
    if k < 1:
        raise PlanError(f"--add {k}: expected a positive number of poses")
    model = scenario_model(sc)
    tree = KinematicTree.load(cfg.robot.urdf, cfg.robot.base_frame)
    grid, labels = region_grid(sc)
    collider = collider if collider is not None else collision_checker(sc, model)
    cands = [check(sc, model, name, q, grid, collider) for name, q in raw]
    feasible = [i for i, c in enumerate(cands) if c.problem is None]
    if len(feasible) < k:
        why = Counter((c.problem or "").split(" (")[0].split(" = ")[0] for c in cands if c.problem)
        top = "; ".join(f"{n}× {r}" for r, n in why.most_common(3))
        raise PlanError(f"--add {k}: only {len(feasible)} of {len(cands)} candidates are feasible ({top}): give "
                        "more candidates (--sample N, --around) or fewer poses")
    views = build_views(cfg, tree, sc, [cands[i] for i in feasible], grid, labels)
    problem, values = views.problem, views.problem.initial
    axes = analysis.calibration_axes(problem)
    infos = [views.weight * h for h in analysis.group_information(problem, values, axes, views.groups)]
    h0 = prior_information(axes, result, reset)
    scale = np.array([a.prior_sigma for a in axes])
    basis = observable_basis(sum(infos, np.zeros_like(h0)), scale)
    metric = error_metric(problem, values, axes)
    score = make_score(criterion, scale, basis, parameter_axes(parameters, axes) if parameters else [], metric)
    return Setup(cands, feasible, infos, h0, metric, score, axes, list(model.actuated), views, tree, grid, labels,
                 collider)


def make_plan(cfg: Config, sc: Scenario, raw: Sequence[tuple[str, dict[str, float]]], k: int,
              criterion: str = "D", parameters: Sequence[str] = (), result: Path | None = None,
              reset: Sequence[str] = (), collider: collision.Checker | None = None) -> Plan:
    """Choose ``k`` of the candidates ``raw`` (name, joint positions) by ``criterion``."""
    st = prepare(cfg, sc, raw, k, criterion, parameters, result, reset, collider)
    chosen, gains = greedy(st.infos, st.h0, k, st.score, lazy=criterion == "D")
    h1 = st.h0 + sum((st.infos[i] for i in chosen), np.zeros_like(st.h0))
    cov0, cov1 = np.linalg.inv(st.h0), np.linalg.inv(h1)
    picked = [st.candidates[st.feasible[i]] for i in chosen]
    remaining = remaining_directions(cfg, st.tree, sc, picked, st.grid, st.labels)
    return Plan(criterion, [a.name for a in st.axes], [unit(a.name) for a in st.axes],
                [st.feasible[i] for i in chosen], gains, st.candidates,
                np.sqrt(np.diag(cov0)), np.sqrt(np.diag(cov1)), st.error_mm([]), st.error_mm(chosen),
                remaining, st.collider.note(), st.joints)


def unit(axis: str) -> str:
    return "m" if axis.rsplit(".", 1)[-1] in ("x", "y", "z") or axis.startswith("radius.") else "rad"


def remaining_directions(cfg: Config, tree: KinematicTree, sc: Scenario, chosen: Sequence[Candidate],
                         grid: np.ndarray, labels: Sequence[str],
                         masks: Sequence[np.ndarray] | None = None) -> list[dict[str, Any]]:
    """The unobservable directions of the chosen poses' data alone (analysis.observability); ``masks``:
    per pose, the grid points its planned objects are at."""
    views = build_views(cfg, tree, sc, chosen, grid, labels, masks)
    obs = analysis.observability(views.problem, views.problem.initial, tree=tree)
    out = []
    for d in obs.unobservable:
        structural = d.kind in ("structural", "no_effect")
        out.append({"direction": d.text.strip(), "note": d.note, "structural": structural,
                    "fix": ("no pose can fix it: " + d.suggestion) if structural else
                    "more poses (or --add more) can fix it: " + d.suggestion})
    return out


def document(plan: Plan, source: Mapping[str, Any]) -> dict[str, Any]:
    """plan.yaml's content (docs/outputs.md, "plan.yaml")."""
    feasible = sum(c.problem is None for c in plan.candidates)
    poses = []
    for rank, (i, g) in enumerate(zip(plan.chosen, plan.gains), 1):
        c = plan.candidates[i]
        poses.append({"rank": rank, "name": c.name, "joints": {j: round(c.q[j], 6) for j in plan.joints},
                      "gain": round(g, 6)})
        if plan.objects is not None:
            poses[-1]["objects"] = plan.objects[rank - 1]
    return {
        "format": FORMAT,
        "plan": {**dict(source), "criterion": plan.criterion, "added": len(plan.chosen),
                 "candidates": len(plan.candidates), "feasible": feasible, "self_collision": plan.self_collision},
        "joints": plan.joints,
        "poses": poses,
        "sigma": {n: {"unit": u, "before": float(b), "after": float(a)}
                  for n, u, b, a in zip(plan.axes, plan.units, plan.sigma_before, plan.sigma_after)},
        "predicted_error_mm": {"before": plan.error_before_mm, "after": plan.error_after_mm,
                               "note": "RMS cross-camera distance of an object over the candidates' workspace "
                                       "that the calibration's uncertainty alone makes (no detection noise)"},
        "unobservable": plan.unobservable,
    }


def write(path: Path, doc: Mapping[str, Any]) -> None:
    """plan.yaml, atomically: written beside it and renamed over it, so a capture script never reads half
    a plan; a folder in its place is refused."""
    path = Path(path)
    if path.is_dir():
        raise PlanError(f"--out {path} is a folder: give the path of the plan file (e.g. {path / 'plan.yaml'})")
    if not path.parent.is_dir():
        raise PlanError(f"--out {path}: the folder {path.parent} does not exist")
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write("# fgcalib plan: arm poses to record next, best first (docs/outputs.md, 'plan.yaml')\n")
            yaml.safe_dump(dict(doc), fh, sort_keys=False, allow_unicode=True)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def read_plan_objects(path: Path) -> list[list[tuple[str, list[float]]]] | None:
    """The planned object placements of a plan.yaml (``fgcalib plan --objects``), per pose in rank order:
    (class label, base-frame centre in m); None when the plan has none."""
    raw = read_yaml(path, PlanError, "plan file")
    items = raw.get("poses") if isinstance(raw, dict) else raw
    if not isinstance(items, list) or not any(isinstance(p, dict) and "objects" in p for p in items):
        return None
    out = []
    for i, item in enumerate(items):
        objs = item.get("objects") if isinstance(item, dict) else None
        if not isinstance(objs, list):
            raise PlanError(f"{path}: poses[{i}]: no 'objects:' list, while other poses have one: give every pose "
                            "its objects or none")
        row = []
        for k, o in enumerate(objs):
            xyz = o.get("xyz") if isinstance(o, dict) else None
            if (not isinstance(o, dict) or not isinstance(o.get("label"), str) or not isinstance(xyz, list)
                    or len(xyz) != 3 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in xyz)):
                raise PlanError(f"{path}: poses[{i}].objects[{k}]: expected {{label: CLASS, xyz: [x, y, z]}}, "
                                f"got {o!r}")
            row.append((o["label"], [float(v) for v in xyz]))
        out.append(row)
    return out


def read_plan_poses(path: Path) -> list[dict[str, float]]:
    """The poses of a plan.yaml (or any YAML with ``poses:`` a list of ``{joints: {...}}`` or joint maps),
    in rank order, for ``fgcalib simulate --poses``."""
    raw = read_yaml(path, PlanError, "plan file")
    items = raw.get("poses") if isinstance(raw, dict) else raw
    if not isinstance(items, list) or not items:
        raise PlanError(f"{path}: expected 'poses:' a non-empty list (a plan.yaml of 'fgcalib plan')")
    out = []
    for i, item in enumerate(items):
        q = item.get("joints", item) if isinstance(item, dict) else None
        if not isinstance(q, dict) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                              for v in q.values()):
            raise PlanError(f"{path}: poses[{i}]: expected {{joints: {{joint: angle}}}}, got {item!r}")
        out.append({str(j): float(v) for j, v in q.items()})
    return out
