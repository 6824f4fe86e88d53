"""Checking a plan in simulation (issue 14; bench/plan.py, tests/test_plan.py): record a pose list with the
simulator (as ``fgcalib simulate SCENARIO --poses plan.yaml``), calibrate it with ``fgcalib run``'s
stages (``pipeline.prepare`` + ``pipeline.calibrate``: the same estimate; without the self-check and the
result files, which do not change it), and measure the estimate against the simulator's truth:

* per axis (the plan's axes, tangent order): estimate, the run's posterior sigma, the truth;
* the held-out error: the RMS cross-camera distance (mm) that the estimate's error makes over a workspace
  of poses the plan never chose (``sqrt(e·M·e)``, M = :func:`fg_calib.plan.error_metric` over an
  independent candidate draw: the same quantity the plan predicts as ``sqrt(trace(Σ·M))``).

One trial is a sweep task (:func:`trial_task`): its randomness is its seed's, so it gives the same bits
serially or on Dask. Lengths m, angles rad, errors mm.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from fg_calib import analysis, config, pipeline, plan, se3
from fg_calib.errors import PlanError, SimError
from fg_calib.results import RunResult
from fg_calib.sim import load_scenario, simulate
from fg_calib.sim.model import Model
from fg_calib.sim.plan import in_view
from fg_calib.sim.scenario import Scenario


@dataclass(frozen=True)
class Trial:
    """One simulated recording of a pose list and its calibration (arrays per axis, the plan's order)."""

    seed: int
    label: str
    estimate: np.ndarray  # m or rad; nan for an axis the run did not calibrate (a class never seen)
    sigma: np.ndarray  # the run's own posterior sigma
    truth: np.ndarray
    failed: str | None = None  # why the simulator could not record the poses (then the arrays are nan)

    @property
    def error(self) -> np.ndarray:
        return self.estimate - self.truth


@dataclass(frozen=True)
class TrialSpec:
    """What a sweep task records: the scenario at ``seed``, the arm poses ``poses`` (one scene each)."""

    seed: int
    label: str
    poses: tuple[Mapping[str, float], ...]
    # per pose, planned objects (label, base-frame centre m: plan --objects); None: the simulator's layouts
    objects: tuple[tuple[tuple[str, tuple[float, ...]], ...], ...] | None = None


@dataclass(frozen=True)
class Shared:
    """What every trial reads: the scenario file, a scratch folder, the axis names to report."""

    scenario: Path
    folder: Path
    axes: tuple[str, ...]
    detector: Mapping[str, object] | None = None  # replaces the scenario's detector: block (e.g. no failures)


def scenario_with_seed(source: Path, seed: int, folder: Path, detector: Mapping[str, object] | None = None) -> Path:
    """A copy of the scenario file in ``folder`` with ``seed`` (its URDF path made absolute; ``detector``
    replacing its detector: block)."""
    data = yaml.safe_load(Path(source).read_text(encoding="utf-8"))
    if detector is not None:
        data["detector"] = dict(detector)
    data["robot"]["urdf"] = str((Path(source).resolve().parent / data["robot"]["urdf"]).resolve())
    data["seed"] = int(seed)
    path = Path(folder) / f"scenario_{seed}.yaml"
    if not path.exists():  # several trials of one seed share it (same bytes)
        tmp = path.with_name(f".{path.name}.{id(data)}")
        tmp.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
        tmp.replace(path)
    return path


def axis_truth(truth: Mapping[str, object], sc: Scenario, names: Sequence[str]) -> np.ndarray:
    """The simulator's truth per axis name (truth.yaml's ``parameters``; a radius: the scenario's class)."""
    params = truth["parameters"]
    assert isinstance(params, Mapping)
    out = []
    for n in names:
        joint, ax = n.rsplit(".", 1)
        if joint == "radius":
            out.append(sc.objects.classes[ax].radius)
            continue
        est = params[joint]["estimate"]
        out.append(float(est) if ax == "angle" else float(est[ax]))
    return np.array(out)


def axis_estimate(run: RunResult, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """A run's estimate (as calibration.yaml lists it: x y z roll pitch yaw of an origin offset, an angle
    offset, a radius) and posterior sigma per axis name; nan where the run has no such axis."""
    sig = dict(zip([a.name for a in run.posterior.axes], run.posterior.sigma.tolist()))
    est, s = [], []
    for n in names:
        joint, ax = n.rsplit(".", 1)
        if n not in sig:
            est.append(math.nan)
        elif joint == "radius":
            est.append(float(run.radii[ax]))
        elif ax == "angle":
            est.append(float(run.offsets.angle[joint]))
        else:
            est.append(float(se3.xyz_rpy_dict(run.offsets.origin[joint])[ax]))
        s.append(sig.get(n, math.nan))
    return np.array(est), np.array(s)


def trial_task(shared: Shared, spec: TrialSpec) -> Trial:
    """Simulate ``spec.poses`` at ``spec.seed`` and calibrate (a sweep task: module level, no globals)."""
    scen = scenario_with_seed(shared.scenario, spec.seed, shared.folder, shared.detector)
    # its own folder per pose list: a redrawn set of the same seed and label must not meet the old one's
    tag = hashlib.sha1(repr((spec.poses, spec.objects)).encode()).hexdigest()[:10]
    out = Path(shared.folder) / f"sim_{spec.seed}_{spec.label.replace(' ', '_')}_{tag}"
    try:
        res = simulate(scen, out, poses=[dict(q) for q in spec.poses], objects=spec.objects)
    except SimError as err:  # e.g. no object layout of the seed that a pose sees enough of
        nan = np.full(len(shared.axes), math.nan)
        return Trial(spec.seed, spec.label, nan, nan, nan, str(err))
    cfg = config.load(res.config)
    run = pipeline.calibrate(pipeline.prepare(cfg))
    truth = yaml.safe_load(res.truth.read_text(encoding="utf-8"))
    est, sig = axis_estimate(run, shared.axes)
    return Trial(spec.seed, spec.label, est, sig, axis_truth(truth, load_scenario(scen), shared.axes))


def held_out_error_mm(error: np.ndarray, metric: np.ndarray) -> float:
    """RMS cross-camera distance (mm) that the parameter error ``error`` makes under ``metric``
    (axes the run lacks count as no error: they are the same for every pose list)."""
    e = np.nan_to_num(error)
    return 1000.0 * math.sqrt(max(float(e @ metric @ e), 0.0))


def held_out_metric(cfg: config.Config, sc: Scenario, model: Model, names: Sequence[str], n: int = 300,
                    seed: int = 12345, spread: float = 0.3) -> np.ndarray:
    """The error metric (plan.error_metric) over ``n`` candidates drawn around the scenario's poses with
    their own seed (feasible ones only): a workspace independent of the candidates a plan chose from,
    over the axes ``names`` (an axis the draw's views lack: zero rows)."""
    st = plan.prepare(cfg, sc, plan.sample_around(sc, model, n, seed, spread), 1)
    index = {a.name: i for i, a in enumerate(st.axes)}
    pick = [index.get(nm) for nm in names]
    m = np.zeros((len(names), len(names)))
    for r, i in enumerate(pick):
        for c, j in enumerate(pick):
            if i is not None and j is not None:
                m[r, c] = st.metric[i, j]
    return m


def random_feasible(st: plan.Setup, pool: Sequence[int], k: int, rng: np.random.Generator) -> list[int]:
    """``k`` distinct feasible candidates (indices into ``st.infos``) drawn uniformly from ``pool``."""
    if len(pool) < k:
        raise PlanError(f"only {len(pool)} feasible candidates to draw {k} random poses from")
    return [pool[i] for i in rng.choice(len(pool), k, replace=False).tolist()]


def group_poses(sc: Scenario, model: Model, grid: np.ndarray, groups: Sequence[str], k: int,
                rng: np.random.Generator, tries: int = 10_000) -> list[dict[str, float]]:
    """``k`` feasible poses drawn as the simulator draws a group's (uniform within the group's spread of
    its centre; several groups taken in turn): the thesis's pose groups (Exp. 3) at ``k`` poses."""
    sample = sc.scenes.sample
    if sample is None:
        raise PlanError("the scenario has no scenes.sample.groups (the pose groups to compare with)")
    out: list[dict[str, float]] = []
    for _ in range(tries):
        if len(out) == k:
            return out
        g = sample.groups[groups[len(out) % len(groups)]]
        c = sc.poses[g.centre] if isinstance(g.centre, str) else g.centre
        spread = {j: (g.spread.get(j, 0.0) if isinstance(g.spread, dict) else g.spread) for j in model.actuated}
        q = {j: float(c.get(j, 0.0) + rng.uniform(-spread[j], spread[j])) for j in model.actuated}
        if plan.check(sc, model, "group", q, grid).problem is None:
            out.append(q)
    raise PlanError(f"pose groups {', '.join(groups)}: fewer than {k} feasible poses in {tries} draws")


def sandwich_sigma(h0: np.ndarray, data: np.ndarray) -> np.ndarray:
    """The spread (sigma per axis) of a MAP estimate over noise draws, at a fixed truth, linearised:
    P·H·P with P = (H0 + H)⁻¹. It equals the posterior sigma sqrt(diag P) where the data dominate the
    prior; where the prior decides (an unobservable direction) the estimate stays at the prior's mean
    and its spread tends to 0, while the posterior sigma tends to the prior's."""
    p = np.linalg.inv(h0 + data)
    return np.sqrt(np.clip(np.diag(p @ data @ p), 0.0, None))


def spread(trials: Sequence[Trial]) -> np.ndarray:
    """Sample standard deviation per axis of the trials' estimates (ddof 1)."""
    return np.nanstd(np.array([t.estimate for t in trials]), axis=0, ddof=1)


@dataclass(frozen=True)
class Whitened:
    """The trials' spread against the plan's sigma along the directions the data decide."""

    directions: int  # data-decided directions (data information >= ``threshold`` x the prior's)
    ratio: float  # sqrt(mean over them of sample variance / predicted variance)
    sd: float  # the ratio's sampling sd if the prediction were exact (Gaussian): 1/sqrt(2·p·(n−1))
    per_direction: tuple[float, ...]  # sample sigma / predicted sigma, strongest direction first


def whitened_spread(trials: Sequence[Trial], h0: np.ndarray, data: np.ndarray, threshold: float = 10.0) -> Whitened:
    """Compare the spread of the trials' estimates with the plan's posterior covariance P = (H0 + H)⁻¹ along
    the generalised eigenvectors of (H, H0) whose data information is at least ``threshold`` times the
    prior's (there the posterior sigma and the estimate's spread agree within 1/sqrt(1 + 1/threshold)).
    Whitened, these directions are independent under the prediction, so the pooled ratio's sampling error
    is 1/sqrt(2·p·(n−1)) for p directions and n trials, not the 1/sqrt(2·(n−1)) of one axis."""
    est = np.array([t.estimate for t in trials])
    est = est[np.isfinite(est).all(axis=1)]
    if len(est) < 3:
        raise PlanError(f"only {len(est)} trials with every axis estimated: need at least 3")
    chol = np.linalg.cholesky(h0)
    a = np.linalg.solve(chol, np.linalg.solve(chol, data).T)  # L⁻¹ H L⁻ᵀ (symmetric)
    mu, u = np.linalg.eigh(0.5 * (a + a.T))
    order = np.argsort(mu)[::-1]
    mu, u = mu[order], u[:, order]
    keep = mu >= threshold
    z = (est - est.mean(axis=0)) @ chol @ u[:, keep]  # y = Lᵀ·e, then the eigen-coordinates
    var = z.var(axis=0, ddof=1) * (1.0 + mu[keep])  # predicted variance of each: 1 / (1 + mu)
    p, n = int(keep.sum()), len(est)
    return Whitened(p, float(np.sqrt(var.mean())), float(1.0 / np.sqrt(2.0 * p * (n - 1))),
                    tuple(float(x) for x in np.sqrt(var)))


def layout_spread(cfg: config.Config, sc: Scenario, st: plan.Setup, chosen: Sequence[int], draws: int,
                  seed: int = 0, tries: int = 2000) -> np.ndarray:
    """The estimate's spread per axis (``st.axes``) that the linear model predicts when each pose gets
    its own random object layout, drawn as the simulator draws one (class counts, uniform positions
    ``objects.min_separation`` apart, redrawn until every camera sees ``scenes.min_visible`` of them and
    one object is seen by all): sqrt(diag(mean over draws of P·H·P)), P = (H0 + H)⁻¹. The plan itself
    uses the expected information of a uniform layout; the difference is the layouts' variability
    (the mean of the inverse exceeds the inverse of the mean)."""
    rng = np.random.default_rng(seed)
    o = sc.objects
    classes = list(o.classes.items())
    cands = [st.candidates[st.feasible[i]] for i in chosen]
    frames = [{c.frame: st.tree.fk(c.frame, cand.q) for c in sc.cameras} for cand in cands]
    total = np.zeros_like(st.h0)
    index = {a.name: i for i, a in enumerate(st.axes)}
    for _ in range(draws):
        h = np.zeros_like(st.h0)
        for cand, poses in zip(cands, frames):
            for _try in range(tries):
                pts: list[np.ndarray] = []
                labels: list[str] = []
                for label, cls in classes:
                    lo, hi = (cls.count, cls.count) if isinstance(cls.count, int) else cls.count
                    for _n in range(int(rng.integers(lo, hi + 1))):
                        for _p in range(2000):
                            x, y = rng.uniform(o.region.x[0], o.region.x[1]), rng.uniform(o.region.y[0], o.region.y[1])
                            c = np.array([x, y, o.region.table_height + cls.radius])
                            if all(np.linalg.norm(c[:2] - p[:2]) >= o.min_separation for p in pts):
                                pts.append(c)
                                labels.append(label)
                                break
                grid = np.array(pts).reshape(-1, 3)
                seen = [in_view(cam, se3.apply(se3.inverse(poses[cam.frame]), grid)) for cam in sc.cameras]
                if min(int(s.sum()) for s in seen) >= sc.scenes.min_visible and np.logical_and.reduce(seen).any():
                    break
            views = plan.build_views(cfg, st.tree, sc, [cand], grid, labels)
            axes = analysis.calibration_axes(views.problem)
            info = analysis.group_information(views.problem, views.problem.initial, axes, views.groups)[0]
            pick = [index[a.name] for a in axes]
            h[np.ix_(pick, pick)] += info
        p = np.linalg.inv(st.h0 + h)
        total += p @ h @ p
    return np.sqrt(np.clip(np.diag(total / draws), 0.0, None))
