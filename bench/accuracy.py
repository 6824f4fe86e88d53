"""Held-out accuracy on issue 8's scenario families: ratio to the truth model, per seed, per method.

    python bench/accuracy.py [--seeds 1,2,3,4] [--families omp,ur5e,panda] [--quick]
                             [--workers 1|N|auto | --scheduler ADDRESS] [--compare-serial]
                             [--head bf3e79c | --no-head] [--panda-urdf PATH] [--keep DIR]
                             [--methods nominal,thesis,fixed,radius,share,noise,head] [--static-share S]

Families (data/families/<name>/scenario.yaml): the demo OM-P, a UR5e written from UR's DH table, and the
Panda (../shared/robots/panda.urdf, skipped with a message when absent), each with a stand camera and a
wrist camera, mount errors of 2-3 cm / 1-2 deg (drawn anew per seed: a random direction, size uniform
in that range), joint zero offsets of 0.01-0.02 rad, encoder jitter 5e-4 rad, half of the stereo
variance static per view (simulator ``noise.static_share: 0.5``), 5 % label flips, 2 % false
positives. Each seed simulates 18 scenes: the first 12 calibrate, the last 6 are held out.

Held-out figure: on the held-out scenes, associated under the TRUE model (truth.urdf and the true
radii, so every method is scored on the same landmarks), the median cross-camera distance
(association.cross_camera_distances, the metric of the self-check) under a method's calibration,
divided by the same median under the truth model (the floor: what the noise alone leaves). Methods:

* nominal: the URDF as given, the classes' configured radii;
* thesis: the in-product thesis method (baseline.calibrate, scipy trf, pairwise residuals) with the
  thesis's one surface offset of 0.035 m for every class;
* fixed: ours (``fgcalib run``) with that fixed surface offset;
* radius: ours with the radii estimated (the generated config: ``surface_offset: estimate``);
* share: radius + ``noise.static_share`` told the truth (0.5); n/a while the config has no such key;
* noise: radius + ``noise: {estimate: true}``; n/a while the config has no such key;
* HEAD fixed / HEAD radius: the same two configs run by the code at ``--head`` (a ``git worktree``
  in a temporary folder, ``python -m fg_calib.cli run`` with PYTHONPATH to it); scored by this code.

ideal: the held-out ratio an efficient estimator with the reported error bars reaches on that seed: the
truth plus a draw from N(0, the run's reported covariance) in the covariance's coordinates (radii
included), scored like a calibration; the mean over IDEAL_DRAWS draws, per run with estimated radii.
A run near its ideal is limited by the information in the 12 calibration scenes, not by the model.

NEES: (estimate − truth) over the observable subspace of the calibrated axes (and radii), with the
covariance calibration.yaml reports: the axes' functionals orthogonal to every reported unobservable
direction; NEES/dof ≈ 1 for honest error bars (95 % band printed with the dof).

Prints per seed the ratios and NEES, then per family and overall the mean and max ratio per method, and
the timings. Asserts nothing. ``--quick``: one seed, 8 + 4 scenes, no HEAD. ``--static-share S``
simulates another static share (a Monte-Carlo of the noise estimate: e.g. ``--static-share 0.3
--methods noise --seeds 1,...,30``).

Engine: one task per family x seed (simulate, the held-out set, nominal, thesis, every fgcalib run,
scoring), mapped by fg_calib.sweep: ``--workers 1`` in this process, ``--workers N`` / ``auto`` a Dask
LocalCluster (default auto: one worker per core; its workers are forks of this process, which has
imported everything a task needs: ``--spawn`` for dask's fresh interpreters, which cost each worker
its start-up and imports), ``--scheduler ADDRESS`` a running Dask cluster. A
task's randomness is its seed's, so the tables are the same bits on any engine. Our fgcalib runs are
``fg_calib.cli.main`` calls inside the task (no interpreter start-up per run); the HEAD runs are
subprocesses of the code at --head. The tasks are submitted longest first (TASK_COST) so that the last
one does not run alone. ``--compare-serial``: the same sweep serially, then on the engine, in one run
and the same work folder; prints both wall times, their ratio and whether the printed tables and
every number of the rows (their repr) are identical byte for byte.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import dataclasses
import io
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gtsam
import numpy as np
import scipy.stats
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fg_calib import baseline, config, pipeline, se3, sweep  # noqa: E402
from fg_calib.association import cross_camera_distances  # noqa: E402
from fg_calib.errors import InputError  # noqa: E402
from fg_calib.experiment.common import absolute_scenario, load, prepared, simulate, with_offset  # noqa: E402
from fg_calib.graph import parameter_specs  # noqa: E402
from fg_calib.recalibrate.session import load_parent  # noqa: E402
from fg_calib.robot import NO_OFFSETS, KinematicTree, Offsets  # noqa: E402

FAMILIES = {name: ROOT / "data" / "families" / name / "scenario.yaml" for name in ("omp", "ur5e", "panda")}
PANDA = ROOT.parent / "shared" / "robots" / "panda.urdf"
HEAD = "bf3e79c"
CALIBRATION, HELD_OUT = 12, 6  # scenes
QUICK = (8, 4)
FIXED_OFFSET = 0.035  # m, the thesis's one surface offset
MOUNT_T = (0.02, 0.03)  # m, size of a mount's translation error
MOUNT_R = (math.radians(1.0), math.radians(2.0))  # rad, size of its rotation error
JOINT = (0.01, 0.02)  # rad, size of a joint's zero offset
OURS = ("fixed", "radius", "share", "noise")
HEADS = ("fixed", "radius")
METHODS = ("nominal", "thesis", *OURS, *(f"HEAD {m}" for m in HEADS))
CHOICES = ("nominal", "thesis", *OURS, "head")
RUN_TIMEOUT = 900.0  # s per fgcalib run
IDEAL_DRAWS = 40  # draws from a run's reported covariance for its ideal ratio (module docstring)
# relative cost of a family's task (measured: quiet 2-core machine), to submit the longest first
TASK_COST = {"panda": 3.0, "ur5e": 2.0, "omp": 1.0}


# -- the scenario of one seed -----------------------------------------------------------------------

def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.standard_normal(3)
    return v / np.linalg.norm(v)


def seed_scenario(path: Path, seed: int, scenes: int, urdf: Path | None,
                  static_share: float | None = None) -> dict[str, Any]:
    """The family's scenario with ``seed``, ``scenes`` scenes and its truth drawn from the seed: every
    origin error a translation of MOUNT_T and a rotation of MOUNT_R in random directions, every angle
    error JOINT in size with a random sign; ``static_share`` replaces the simulator's."""
    raw = absolute_scenario(yaml.safe_load(path.read_text(encoding="utf-8")), path)
    if urdf is not None:
        raw["robot"]["urdf"] = str(urdf)
    if static_share is not None:
        raw["noise"] = {**(raw.get("noise") or {}), "static_share": static_share}
    rng = np.random.default_rng([seed, 8])
    truth = []
    for entry in raw["truth"]:
        entry = dict(entry)
        if entry["offset"] == "origin":
            rot = se3.rot_axis(_unit(rng), float(rng.uniform(*MOUNT_R)))
            t = se3.transform(rot, _unit(rng) * float(rng.uniform(*MOUNT_T)))
            entry["value"] = {k: float(v) for k, v in se3.xyz_rpy_dict(t).items()}
        else:
            n = len(entry.get("joints") or [entry["joint"]])
            entry["value"] = [float(v) for v in rng.uniform(*JOINT, n) * rng.choice([-1.0, 1.0], n)]
        entry.pop("random", None)
        truth.append(entry)
    raw["truth"] = truth
    raw["seed"] = seed
    raw["scenes"]["sample"]["count"] = scenes
    return raw


# -- configs -----------------------------------------------------------------------------------------

def _without(noise: Mapping[str, Any] | None, *keys: str) -> dict[str, Any]:
    return {k: v for k, v in (noise or {}).items() if k not in keys}


def write_configs(sim: Path, n_cal: int, share: float) -> dict[str, Path | str]:
    """Per variant the calibration config (or why it is n/a), and 'held' (the held-out scenes), in the
    simulated folder (its paths are relative to it). The base is the generated config without the keys
    a variant adds, so that the code at --head reads it too."""
    gen = yaml.safe_load((sim / "config.yaml").read_text(encoding="utf-8"))
    gen["noise"] = _without(gen["noise"], "static_share", "estimate")
    for cam in gen["cameras"]:
        if "noise" in cam:
            cam["noise"] = _without(cam["noise"], "static_share", "estimate")
    bags = gen["bags"]
    out: dict[str, Path | str] = {}

    def write(name: str, cfg: dict[str, Any], part: list[Any]) -> None:
        cfg = {**copy.deepcopy(cfg), "bags": part}
        path = sim / f"{name}.yaml"
        path.write_text(yaml.safe_dump(cfg, sort_keys=False), encoding="utf-8")
        try:
            config.load(path)
        except InputError as err:
            out[name] = f"n/a ({' '.join(str(err).split())[:90]})"
            return
        out[name] = path

    write("held", gen, bags[n_cal:])
    write("fixed", {**gen, "objects": {"surface_offset": FIXED_OFFSET}}, bags[:n_cal])
    write("radius", gen, bags[:n_cal])
    write("share", {**gen, "noise": {**gen["noise"], "static_share": share}}, bags[:n_cal])
    write("noise", {**gen, "noise": {**gen["noise"], "estimate": True}}, bags[:n_cal])
    for key, name in (("share", "noise.static_share"), ("noise", "noise.estimate")):
        if isinstance(out[key], str):
            out[key] = f"n/a ({name} not available)"
    return out


# -- running fgcalib -----------------------------------------------------------------------------------

@dataclass
class Job:
    family: str
    seed: int
    method: str  # OURS or "HEAD <m>"
    config: Path
    out: Path
    pythonpath: Path
    seconds: float = float("nan")
    error: str | None = None
    in_process: bool = False  # ours: fg_calib.cli.main here; HEAD: a subprocess of that checkout

    def run(self) -> Job:
        if self.in_process:
            return self.run_here()
        env = dict(os.environ, PYTHONPATH=str(self.pythonpath))
        start = time.perf_counter()
        # cwd outside every checkout: `python -m` puts the cwd first on sys.path
        done = subprocess.run([sys.executable, "-m", "fg_calib.cli", "run", str(self.config), "--out", str(self.out),
                               "--no-report", "--no-check", "--quiet"], cwd=self.out.parent, env=env,
                              capture_output=True, text=True, timeout=RUN_TIMEOUT)
        self.seconds = time.perf_counter() - start
        if done.returncode != 0:
            lines = (done.stderr or done.stdout).strip().splitlines()
            self.error = f"exit {done.returncode}: {lines[-1][:120] if lines else ''}"
        return self

    def run_here(self) -> Job:
        from fg_calib import cli

        start = time.perf_counter()
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            code = cli.main(["run", str(self.config), "--out", str(self.out), "--no-report", "--no-check", "--quiet"])
        self.seconds = time.perf_counter() - start
        if code != 0:
            lines = err.getvalue().strip().splitlines()
            self.error = f"exit {code}: {lines[-1][:120] if lines else ''}"
        return self


# -- scoring -------------------------------------------------------------------------------------------

@dataclass
class Held:
    """The held-out scenes associated under the truth model, and the floor."""

    prep: pipeline.Prepared
    truth_tree: KinematicTree
    true_radii: dict[str, float]
    floor: float  # m, median cross-camera distance under the truth model

    def median(self, offsets: Offsets, radii: Mapping[str, float]) -> float:
        p = self.prep
        return float(np.median(cross_camera_distances(p.data, p.assoc, p.tree, offsets, radii)))


def held_out(held_cfg: Path, sim: Path) -> Held:
    cfg = config.load(held_cfg)
    tree = KinematicTree.load(cfg.robot.urdf, cfg.robot.base_frame)
    truth_tree = KinematicTree.load(sim / "truth.urdf", cfg.robot.base_frame)
    prep = pipeline.prepare(cfg, tree=tree, model=truth_tree)
    truth = yaml.safe_load((sim / "truth.yaml").read_text(encoding="utf-8"))
    radii = {o["label"]: float(o["radius"]) for s in truth["scenes"] for o in s["objects"]}
    floor = float(np.median(cross_camera_distances(prep.data, prep.assoc, truth_tree, NO_OFFSETS, radii)))
    return Held(prep, truth_tree, radii, floor)


def thesis_offsets(cal_cfg: Path) -> Offsets:
    """The thesis method on the calibration scenes, with FIXED_OFFSET for every class."""
    base = load(cal_cfg)
    prep = prepared(base, with_offset(base.cfg, FIXED_OFFSET))
    res = baseline.calibrate(prep.cfg, prep.tree, prep.data, prep.assoc, "trf",
                             {lm.label: FIXED_OFFSET for lm in prep.assoc.landmarks})
    return res.offsets


@dataclass
class Scored:
    ratio: float
    nees: float = float("nan")
    dof: int = 0
    note: str = ""
    shares: dict[str, tuple[float, ...]] = field(default_factory=dict)  # camera -> estimated static shares
    ideal: float = float("nan")  # the ratio of the truth + N(0, reported covariance), mean over draws


def estimated_shares(doc: Mapping[str, Any]) -> dict[str, tuple[float, ...]]:
    """Per camera the static shares a noise estimate reports (along the ray, and across it when given),
    read defensively from calibration.yaml's ``noise_estimate`` block; {} without one."""
    out = {}
    cams = ((doc.get("noise_estimate") or {}).get("per_camera") or {}) if isinstance(doc, Mapping) else {}
    for cam, block in cams.items() if isinstance(cams, Mapping) else ():
        noise = block.get("noise") if isinstance(block, Mapping) else None
        if isinstance(noise, Mapping) and isinstance(noise.get("static_share"), (int, float)):
            across = noise.get("static_share_across")
            out[str(cam)] = (float(noise["static_share"]),) + (
                (float(across),) if isinstance(across, (int, float)) else ())
    return out


def true_locals(cfg_path: Path, truth: Mapping[str, Any]) -> tuple[dict[str, float], dict[str, float]]:
    """Per axis name the true value in the covariance's coordinates (free-axis Pose3 logmap components,
    or δ), and per axis its prior sigma (the unobservable directions are unit vectors scaled by it)."""
    cfg = config.load(cfg_path)
    tree = KinematicTree.load(cfg.robot.urdf, cfg.robot.base_frame)
    values, prior = {}, {}
    for s in parameter_specs(cfg, tree):
        t = truth.get(s.name, {}).get("estimate")
        if s.kind == "origin":
            t = t or {}
            m = se3.xyz_rpy_to_matrix(np.array([t.get(a, 0.0) for a in ("x", "y", "z")]),
                                      np.array([t.get(a, 0.0) for a in ("roll", "pitch", "yaw")]))
            local = s.local_of(m)
        else:
            local = np.array([float(t or 0.0)])
        for name, v, sig in zip(s.axis_names, local, s.prior_sigma):
            values[name], prior[name] = float(v), float(sig)
    for label, cls in cfg.objects.classes.items():
        prior[f"radius.{label}"] = cls.sigma
    return values, prior


def observable_basis(doc: Mapping[str, Any], names: list[str], prior: Mapping[str, float]) -> np.ndarray:
    """An orthonormal basis (columns, the covariance's coordinates) of the functionals orthogonal to every
    unobservable direction calibration.yaml reports."""
    d = np.array([prior.get(n, 1.0) for n in names])
    null = np.array([[float(u["components"].get(n, 0.0)) for n in names] for u in doc.get("unobservable") or []])
    null = null.reshape(-1, len(names)) * d[None, :]  # unscaled directions the data leave free
    if not len(null):
        return np.eye(len(names))
    q, _ = np.linalg.qr(null.T)
    return np.linalg.svd(np.eye(len(names)) - q @ q.T)[0][:, :len(names) - len(null)]


def nees(result: Path, cfg_path: Path, sim: Path, true_radii: Mapping[str, float]) -> tuple[float, int]:
    """NEES of the estimate over the observable subspace, and its dof (see the module docstring)."""
    cfg = config.load(cfg_path)
    tree = KinematicTree.load(cfg.robot.urdf, cfg.robot.base_frame)
    parent = load_parent(result, tree, parameter_specs(cfg, tree))
    doc = parent.doc
    truth = yaml.safe_load((sim / "truth.yaml").read_text(encoding="utf-8"))["parameters"]
    true, prior = true_locals(cfg_path, truth)
    est: dict[str, float] = {}
    for s in parameter_specs(cfg, tree):
        est.update(zip(s.axis_names, map(float, parent.locals[s.name])))
    for label, r in (doc.get("radii") or {}).items():
        est[f"radius.{label}"] = float(r["estimate"])
        true[f"radius.{label}"] = true_radii.get(label, float("nan"))
    names = list(doc["covariance"]["names"])
    if not all(n in est and n in true and n in prior for n in names):
        return float("nan"), 0
    e = np.array([est[n] - true[n] for n in names])
    cov = np.array(doc["covariance"]["matrix"], dtype=np.float64)
    basis = observable_basis(doc, names, prior)
    v = basis.T @ e
    return float(v @ np.linalg.solve(basis.T @ cov @ basis, v)), basis.shape[1]


def ideal_ratio(result: Path, cfg_path: Path, held: Held, sim: Path, draws: int = IDEAL_DRAWS) -> float:
    """The mean held-out ratio of the truth plus draws from N(0, the reported covariance) (module
    docstring); NaN when the covariance names an axis without a truth."""
    cfg = config.load(cfg_path)
    tree = KinematicTree.load(cfg.robot.urdf, cfg.robot.base_frame)
    doc = load_parent(result, tree, parameter_specs(cfg, tree)).doc
    truth = yaml.safe_load((sim / "truth.yaml").read_text(encoding="utf-8"))["parameters"]
    return ideal_of(doc, cfg_path, held, truth, draws)


def ideal_of(doc: Mapping[str, Any], cfg_path: Path, held: Held, truth: Mapping[str, Any],
             draws: int = IDEAL_DRAWS) -> float:
    """:func:`ideal_ratio` for a calibration.yaml document ``doc`` (its covariance and unobservable
    directions) and the truth's ``parameters`` block."""
    cfg = config.load(cfg_path)
    specs = parameter_specs(cfg, KinematicTree.load(cfg.robot.urdf, cfg.robot.base_frame))
    true, prior = true_locals(cfg_path, truth)
    names = list(doc["covariance"]["names"])
    cov = np.array(doc["covariance"]["matrix"], dtype=np.float64)
    if not all(n in true or n.removeprefix("radius.") in held.true_radii for n in names):
        return float("nan")
    # not along the reported unobservable directions: they leave the held-out figure unchanged to first
    # order, but a prior-sized step along their straight line is far off the curved manifold of
    # equivalent parameters (tests/noise_draws.py) and would inflate the figure
    basis = observable_basis(doc, names, prior)
    w, v = np.linalg.eigh(basis.T @ cov @ basis)
    root = basis @ (v * np.sqrt(np.clip(w, 0.0, None)))
    rng = np.random.default_rng(0)
    ratios = []
    for _ in range(draws):
        x, radii = dict(true), dict(held.true_radii)
        for n, dx in zip(names, root @ rng.standard_normal(root.shape[1])):
            if n.startswith("radius."):
                radii[n.removeprefix("radius.")] += float(dx)
            else:
                x[n] += float(dx)
        values = gtsam.Values()
        for s in specs:
            s.insert(values, np.array([x[a] for a in s.axis_names]))
        ratios.append(held.median(pipeline.offsets_from(values, specs), radii) / held.floor)
    return float(np.mean(ratios))


def score(method: str, result: Path | None, cfg_path: Path | None, held: Held, sim: Path,
          error: str | None) -> Scored:
    if error is not None or result is None or cfg_path is None:
        return Scored(float("nan"), note=error or "not run")
    cfg = config.load(cfg_path)
    tree = KinematicTree.load(cfg.robot.urdf, cfg.robot.base_frame)
    parent = load_parent(result, tree, parameter_specs(cfg, tree))
    fixed = method.endswith("fixed")
    radii = ({label: FIXED_OFFSET for label in held.true_radii} if fixed else
             {**held.true_radii, **{k: float(v["estimate"]) for k, v in (parent.doc.get("radii") or {}).items()}})
    if not fixed and not parent.doc.get("radii"):
        radii = {label: float(cfg.objects.classes[label].radius or 0.0) if label in cfg.objects.classes else r
                 for label, r in held.true_radii.items()}
    ratio = held.median(parent.offsets, radii) / held.floor
    value, dof = nees(result, cfg_path, sim, held.true_radii)
    ideal = float("nan") if fixed or not parent.doc.get("radii") else ideal_ratio(result, cfg_path, held, sim)
    return Scored(ratio, value, dof, shares=estimated_shares(parent.doc), ideal=ideal)


# -- the table -------------------------------------------------------------------------------------------

@dataclass
class SeedResult:
    family: str
    seed: int
    floor_mm: float
    landmarks: int
    true_share: float
    scores: dict[str, Scored] = field(default_factory=dict)


def _cell(s: Scored | None) -> str:
    if s is None:
        return "—"
    if not math.isfinite(s.ratio):
        return "n/a" if not s.note or s.note.startswith("n/a") else "failed"
    return f"{s.ratio:.3f}"


def print_tables(results: list[SeedResult], methods: list[str]) -> None:
    width = 11
    print("\nheld-out median cross-camera distance / the truth model's (1.000 = the noise floor)")
    print(f"{'family':7s} {'seed':>4s} {'floor mm':>8s} {'lms':>4s} " + " ".join(f"{m:>{width}s}" for m in methods))
    for r in results:
        print(f"{r.family:7s} {r.seed:4d} {r.floor_mm:8.2f} {r.landmarks:4d} "
              + " ".join(f"{_cell(r.scores.get(m)):>{width}s}" for m in methods))
    with_nees = [m for m in methods if m not in ("nominal", "thesis")]
    print("\nNEES over the observable subspace (dof; 95 % chi-square band of NEES/dof)")
    print(f"{'family':7s} {'seed':>4s} " + " ".join(f"{m:>{width + 6}s}" for m in with_nees))
    for r in results:
        cells = []
        for m in with_nees:
            s = r.scores.get(m)
            if s is None or not math.isfinite(s.nees):
                cells.append(f"{'n/a':>{width + 6}s}")
            else:
                cells.append(f"{s.nees:>9.1f} ({s.dof:2d}) ".rjust(width + 6))
        print(f"{r.family:7s} {r.seed:4d} " + " ".join(cells))
    dofs = sorted({s.dof for r in results for s in r.scores.values() if s.dof})
    for k in dofs:
        lo, hi = scipy.stats.chi2.ppf([0.025, 0.975], k)
        print(f"  dof {k}: 95 % band of NEES {lo:.1f} to {hi:.1f}")
    with_ideal = [m for m in methods if any(math.isfinite(r.scores[m].ideal) for r in results if m in r.scores)]
    if with_ideal:
        print(f"\nideal: the held-out ratio of the truth + N(0, the run's reported covariance), mean over "
              f"{IDEAL_DRAWS} draws (what the information in the calibration scenes allows); the run's own ratio")
        print(f"{'family':7s} {'seed':>4s} " + " ".join(f"{m:>{width + 6}s}" for m in with_ideal))
        for r in results:
            cells = []
            for m in with_ideal:
                sc = r.scores.get(m)
                ok = sc is not None and math.isfinite(sc.ideal)
                cells.append((f"{sc.ideal:.3f} ({sc.ratio:.3f})" if ok and sc is not None else "n/a").rjust(width + 6))
            print(f"{r.family:7s} {r.seed:4d} " + " ".join(cells))
        fams = [(f, [r for r in results if r.family == f]) for f in dict.fromkeys(r.family for r in results)]
        for name, rows in fams + [("all", results)]:
            cells = []
            for m in with_ideal:
                v = [r.scores[m].ideal for r in rows if m in r.scores and math.isfinite(r.scores[m].ideal)]
                cells.append((f"{np.mean(v):.3f}/{np.max(v):.3f}" if v else "n/a").rjust(width + 6))
            print(f"{name:7s} {'':>4s} " + " ".join(cells) + "   (mean/max)")
    shares = [(r, m, s.shares) for r in results for m, s in r.scores.items() if s.shares]
    if shares:
        print(f"\nstatic share estimated by the noise runs (the simulator's: {results[0].true_share:g}); "
              "along the ray / across it")
        for r, m, sh in shares:
            print(f"  {r.family:7s} seed {r.seed:3d} {m:8s} "
                  + ", ".join(f"{cam} {'/'.join(f'{v:.2f}' for v in vals)}" for cam, vals in sh.items()))
    print("\nsummary: mean / max held-out ratio per method (over the seeds with a number)")
    groups = [(f, [r for r in results if r.family == f]) for f in dict.fromkeys(r.family for r in results)]
    groups.append(("all", results))
    print(f"{'':7s} " + " ".join(f"{m:>{width + 4}s}" for m in methods))
    for name, rows in groups:
        cells = []
        for m in methods:
            v = [r.scores[m].ratio for r in rows if m in r.scores and math.isfinite(r.scores[m].ratio)]
            cells.append((f"{np.mean(v):.3f}/{np.max(v):.3f}" if v else "n/a").rjust(width + 4))
        print(f"{name:7s} " + " ".join(cells))
    # the product's best configuration (noise estimated once it exists) against HEAD's
    for mine in ("noise", "radius"):
        pairs = [(r, r.scores[mine].ratio, r.scores["HEAD radius"].ratio) for r in results
                 if mine in r.scores and "HEAD radius" in r.scores and math.isfinite(r.scores[mine].ratio)]
        if pairs:
            worse = [f"{r.family} seed {r.seed} ({a:.3f} > {b:.3f})" for r, a, b in pairs if a > b]
            print(f"seeds where ours ({mine}) is worse than HEAD (radius): {', '.join(worse) or 'none'}")
            break


# -- main ------------------------------------------------------------------------------------------------

def head_checkout(ref: str, work: Path) -> Path:
    path = work / f"head-{ref}"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(path), ref], check=True,
                   capture_output=True)
    return path


@dataclass(frozen=True)
class Shared:
    """What every task reads (sent to each worker once)."""

    work: Path
    n_cal: int
    n_held: int
    wanted: frozenset[str]
    head: Path | None
    panda_urdf: Path
    static_share: float | None


@dataclass(frozen=True)
class SeedTask:
    family: str
    seed: int


@dataclass
class Outcome:
    """One task's result: the seed's row of the tables, its runs, the n/a lines, its stage times."""

    result: SeedResult
    runs: list[Job]
    notes: dict[str, str]  # method -> why it is n/a
    timings: dict[str, float]  # s per stage
    seconds: float  # s, the whole task


def seed_task(shared: Shared, task: SeedTask) -> Outcome:
    """Simulate one family x seed, then its held-out set, nominal, thesis, the fgcalib runs and their scores
    (everything a seed's row needs; nothing random that is not the seed's)."""
    start = time.perf_counter()
    fam, seed = task.family, task.seed
    wanted = shared.wanted
    folder = shared.work / fam / f"seed{seed}"
    folder.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    t = time.perf_counter()
    raw = seed_scenario(FAMILIES[fam], seed, shared.n_cal + shared.n_held,
                        shared.panda_urdf if fam == "panda" else None, shared.static_share)
    share = float((raw.get("noise") or {}).get("static_share", 0.0))
    simulate(raw, folder / "scenario.yaml", folder / "sim")
    timings["simulate"] = time.perf_counter() - t
    cfgs = write_configs(folder / "sim", shared.n_cal, share)
    t = time.perf_counter()
    held = held_out(Path(cfgs["held"]), folder / "sim")
    res = SeedResult(fam, seed, held.floor * 1000, len(held.prep.assoc.landmarks), share)
    if "nominal" in wanted:
        classes = config.load(Path(cfgs["radius"])).objects.classes
        res.scores["nominal"] = Scored(held.median(NO_OFFSETS, {
            k: float(v.radius or 0.0) for k, v in classes.items()}) / held.floor)
    if "thesis" in wanted:
        res.scores["thesis"] = Scored(held.median(thesis_offsets(Path(cfgs["fixed"])),
                                                  {k: FIXED_OFFSET for k in held.true_radii}) / held.floor)
    timings["held-out sets, nominal, thesis"] = time.perf_counter() - t
    t = time.perf_counter()
    jobs = [Job(fam, seed, m, Path(cfgs[m]), folder / f"ours_{m}", ROOT, in_process=True)
            for m in OURS if m in wanted and isinstance(cfgs[m], Path)]
    jobs += [Job(fam, seed, f"HEAD {m}", Path(cfgs[m]), folder / f"head_{m}", shared.head)
             for m in HEADS if shared.head is not None]
    for j in jobs:
        j.run()
    timings["fgcalib runs"] = time.perf_counter() - t
    t = time.perf_counter()
    by_method = {j.method: j for j in jobs}
    for m in (*OURS, *(f"HEAD {h}" for h in HEADS)):
        job = by_method.get(m)
        if job is None:
            why = cfgs.get(m)
            if isinstance(why, str) and m in wanted:
                res.scores[m] = Scored(float("nan"), note=why)
            continue
        res.scores[m] = score(m, job.out if job.error is None else None, job.config, held, folder / "sim",
                              job.error)
    timings["scoring the runs"] = time.perf_counter() - t
    notes = {m: str(cfgs[m]) for m in ("share", "noise") if m in wanted and isinstance(cfgs[m], str)}
    return Outcome(res, jobs, notes, timings, time.perf_counter() - start)


def longest_first(tasks: list[SeedTask]) -> list[SeedTask]:
    """The tasks in submission order: the costliest family first (TASK_COST), input order among equals."""
    return sorted(tasks, key=lambda t: -TASK_COST.get(t.family, 1.0))


@dataclass
class Swept:
    outcomes: list[Outcome]  # in the order of the tasks
    wall: float  # s, the cluster's start-up and shut-down included
    cpu: float  # s, this process and the finished workers


def cpu_seconds() -> float:
    """CPU seconds of this process and its finished children (the LocalCluster's workers, once closed)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def run_sweep(engine: sweep.Engine, shared: Shared, tasks: list[SeedTask], fork: bool = False) -> Swept:
    """The sweep on ``engine``; ``fork``: a LocalCluster's workers are forks of this process (they start
    with its modules imported: no interpreter start-up, no second import of gtsam / scipy / fg_calib)."""
    order = longest_first(tasks)
    start, c0 = time.perf_counter(), cpu_seconds()
    if fork and not engine.serial and engine.scheduler is None:
        import dask

        dask.config.set({"distributed.worker.multiprocessing-method": "fork"})
    with sweep.session(engine, warm=() if engine.serial else (__name__,)) as pool:
        done = pool.map(seed_task, order, shared, name="accuracy-seed")
    seconds, cpu = time.perf_counter() - start, cpu_seconds() - c0
    of = {(t.family, t.seed): o for t, o in zip(order, done)}
    return Swept([of[(t.family, t.seed)] for t in tasks], seconds, cpu)


def task_times(outcomes: list[Outcome]) -> str:
    return ", ".join(f"{o.result.family} {o.result.seed} {o.seconds:.1f}"
                     for o in sorted(outcomes, key=lambda o: -o.seconds))


def summary(results: list[SeedResult]) -> bytes:
    """Every number of the rows, exactly (repr of a float round-trips its bits), as bytes to compare. Not a
    pickle of the rows: pickle's memo records which equal strings are one object, which differs between
    rows built here and rows unpickled from workers."""
    return repr([dataclasses.asdict(r) for r in results]).encode()


def tables_text(results: list[SeedResult], methods: list[str]) -> str:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        print_tables(results, methods)
    return buf.getvalue()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2,3,4", help="comma-separated seeds (default 1,2,3,4)")
    ap.add_argument("--families", default=",".join(FAMILIES), help=f"comma-separated, of {', '.join(FAMILIES)}")
    ap.add_argument("--quick", action="store_true", help="one seed, 8 + 4 scenes, no HEAD")
    ap.add_argument("--workers", default="auto",
                    help="1: serial in this process; N: a Dask LocalCluster of N workers; auto (default): one per core")
    ap.add_argument("--scheduler", help="address of a running Dask scheduler (then --workers is unused)")
    ap.add_argument("--compare-serial", action="store_true",
                    help="also run serially first (same work folder); print both wall times, the ratio and "
                         "whether the tables are identical")
    ap.add_argument("--spawn", dest="fork", action="store_false",
                    help="LocalCluster workers as fresh interpreters (dask's default) rather than forks of this one")
    ap.add_argument("--head", default=HEAD, help=f"git ref of the code to compare with (default {HEAD})")
    ap.add_argument("--no-head", action="store_true", help="skip the HEAD runs")
    ap.add_argument("--panda-urdf", type=Path, default=PANDA, help=f"the Panda URDF (default {PANDA})")
    ap.add_argument("--keep", type=Path, help="work folder to keep (default: a temporary one, deleted)")
    ap.add_argument("--methods", default=",".join(CHOICES),
                    help=f"comma-separated, of {', '.join(CHOICES)} (head: the HEAD runs; default all)")
    ap.add_argument("--static-share", type=float, help="the simulator's noise.static_share (default the families' 0.5)")
    args = ap.parse_args()
    engine = sweep.Engine(sweep.parse_workers(args.workers), args.scheduler)
    wanted = {m.strip() for m in args.methods.split(",") if m.strip()}
    if wanted - set(CHOICES):
        sys.exit(f"unknown methods {sorted(wanted - set(CHOICES))}: choose from {', '.join(CHOICES)}")
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    families = [f.strip() for f in args.families.split(",") if f.strip()]
    n_cal, n_held = (CALIBRATION, HELD_OUT) if not args.quick else QUICK
    if args.quick:
        seeds = seeds[:1]
    use_head = not (args.no_head or args.quick) and "head" in wanted
    unknown = [f for f in families if f not in FAMILIES]
    if unknown:
        sys.exit(f"unknown families {unknown}: choose from {', '.join(FAMILIES)}")
    if "panda" in families and not args.panda_urdf.is_file():
        print(f"panda: skipped ({args.panda_urdf} is absent; give --panda-urdf)")
        families.remove("panda")
    work = args.keep or Path(tempfile.mkdtemp(prefix="fgcalib-bench-accuracy-"))
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    head = head_checkout(args.head, work) if use_head else None
    try:
        shared = Shared(work, n_cal, n_held, frozenset(wanted), head, args.panda_urdf, args.static_share)
        tasks = [SeedTask(fam, seed) for fam in families for seed in seeds]
        from fg_calib import cli  # noqa: F401 (imported once here: forked workers inherit it, as serial runs do)
        serial: Swept | None = None
        if args.compare_serial and not engine.serial:
            print(f"{len(tasks)} tasks serially (this process) ...", flush=True)
            serial = run_sweep(sweep.Engine(1), shared, tasks)
            for fam in families:  # the engine's run writes the same paths (the notes name them)
                shutil.rmtree(work / fam, ignore_errors=True)
        print(f"{len(tasks)} tasks on {engine.describe(len(tasks))} ...", flush=True)
        swept = run_sweep(engine, shared, tasks, args.fork)
        outcomes, wall = swept.outcomes, swept.wall
        results = [o.result for o in outcomes]
        for m, note in (outcomes[0].notes.items() if outcomes else ()):
            print(f"{m}: {note}")
        methods = [m for m in METHODS if any(m in r.scores for r in results)]
        text = tables_text(results, methods)
        print(text, end="")
        runs = [j for o in outcomes for j in o.runs]
        for label, sel in (("ours", [j for j in runs if not j.method.startswith("HEAD")]),
                           ("HEAD", [j for j in runs if j.method.startswith("HEAD")])):
            if sel:
                s = [j.seconds for j in sel]
                print(f"fgcalib run ({label}): {len(s)} runs, {np.mean(s):.1f} s mean, {np.max(s):.1f} s max")
        for j in (j for j in runs if j.error):
            print(f"failed: {j.family} seed {j.seed} {j.method}: {j.error}")
        stages: dict[str, float] = {}
        for o in outcomes:
            for k, v in o.timings.items():
                stages[k] = stages.get(k, 0.0) + v
        print(f"task times (s, longest first): {task_times(outcomes)}")
        print("timings (summed over the tasks): " + ", ".join(f"{k} {v:.0f} s" for k, v in stages.items())
              + f"; sweep {wall:.1f} s wall on {engine.describe(len(tasks))}; total {time.perf_counter() - t0:.0f} s "
              f"on {sweep.cores()} cores")
        if serial is not None:
            s_wall = serial.wall
            s_results = [o.result for o in serial.outcomes]
            same_text = tables_text(s_results, methods) == text
            same_summary = summary(s_results) == summary(results)
            print(f"serial {s_wall:.1f} s, {engine.describe(len(tasks))} {wall:.1f} s: speed-up {s_wall / wall:.2f}x; "
                  f"tables {'identical' if same_text else 'DIFFERENT'}, every number (repr of the rows) "
                  f"{'identical' if same_summary else 'DIFFERENT'} byte for byte")
            busy, busy_engine = sum(o.seconds for o in serial.outcomes), sum(o.seconds for o in outcomes)
            print(f"  serial task times (s): {task_times(serial.outcomes)}; sum {busy:.1f} s serial, "
                  f"{busy_engine:.1f} s on the engine; CPU s serial {serial.cpu:.1f}, "
                  f"engine {swept.cpu:.1f} (local workers included)")
    finally:
        if head is not None:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(head)], check=False,
                           capture_output=True)
        if args.keep is None:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    # run as the importable module bench.accuracy, so that the workers find the task and its classes by
    # name (a function of __main__ would travel by value, its dataclasses with it)
    import bench.accuracy

    bench.accuracy.main()
