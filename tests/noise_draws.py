"""Monte-Carlo draws of the noise estimate (bench/noise_mc.py, tests/test_noise_model.py): simulate a
scenario whose stereo noise has a known static share, calibrate with ``noise.estimate: true`` and
nothing said about the split, and compare with the truth: the NEES of the calibration over its
observable subspace and the estimated static shares.

The observable subspace: the eigen-directions of the data's information over the calibration axes
(landmarks eliminated, each axis in units of its prior sigma) along which the posterior sigma is below
analysis.WEAK_RATIO of the prior's. Along the others the prior (mean 0, the truth is not) decides, so
no error bar there is expected to cover the truth.

The aligned NEES (``draw(..., aligned=True)``) compares the estimate not with the truth itself but with
the truth moved along the directions the data cannot see to where the estimate is: the estimate of a
noiseless twin of the dataset (same seed, the stereo noise scaled by TWIN_NOISE, no encoder jitter)
solved from the estimate. Where the data leave a direction free (the OM-P's stand mount rotated about
joint1's axis together with joint1, the wrist camera about joint6's), the equivalent parameters lie on
a curved manifold: a point 0.1 rad along it is off the straight null direction by ~0.1² / 2 rad times
the lever arm, and that second-order part lands in the best-determined directions (a posterior sigma
of ~0.2 mrad on the OM-P family with the stand's rotation free): with the true noise the plain NEES
there was 22.7 for 18 dimensions over 30 draws, 5.2 of it in that one direction (a bias of −2.0σ,
spread 1.0), the aligned one 19.1.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from scipy import stats

from fg_calib import analysis, config, pipeline, se3
from fg_calib.results import RunResult
from fg_calib.sim import simulate

ROOT = Path(__file__).resolve().parents[1]
DEMO_SCENARIO = ROOT / "data" / "demo" / "scenario.yaml"
TWIN_NOISE = 1e-3  # the noiseless twin's stereo sigmas, as a share of the scenario's


@dataclass(frozen=True)
class Draw:
    """One simulated dataset, calibrated with its noise estimated."""

    seed: int
    nees: float
    dof: int  # dimension of the observable subspace
    # camera -> static share (along, across, pooled) and the pooled one's standard error
    shares: dict[str, tuple[float, float, float, float]]
    variance_factor: float
    rounds: int
    converged: bool
    nees_aligned: float = float("nan")  # against the truth aligned along the unobservable manifold (NaN: not computed)


def scenario_with_share(src: Path, dst: Path, share: float, seed: int,
                        changes: dict[str, Any] | None = None) -> Path:
    """A copy of scenario ``src`` in ``dst`` with the seed and the static share set (every camera's;
    view_sigma 0: the static part is all in the stereo shape) and the top-level ``changes`` applied
    (one level deep into mappings); the robot's path made absolute."""
    sc = yaml.safe_load(Path(src).read_text())
    sc["robot"]["urdf"] = str((Path(src).parent / sc["robot"]["urdf"]).resolve())
    sc["seed"] = seed
    noise = sc.get("noise") if isinstance(sc.get("noise"), dict) else {}
    sc["noise"] = {**noise, "static_share": share, "view_sigma": 0.0}
    for cam in sc["cameras"]:
        if isinstance(cam.get("noise"), dict):
            cam["noise"] = {**cam["noise"], "static_share": share, "view_sigma": 0.0}
    for key, value in (changes or {}).items():
        sc[key] = {**sc[key], **value} if isinstance(value, dict) and isinstance(sc.get(key), dict) else value
    sc.setdefault("output", {})["dir"] = str(dst / "sim")
    path = dst / "scenario.yaml"
    path.write_text(yaml.safe_dump(sc, sort_keys=False))
    return path


def config_saying_nothing(sim_dir: Path, estimate: bool = True) -> config.Config:
    """The simulator's calibration config with every static share removed (the user does not know the
    split) and ``noise.estimate`` set."""
    data = yaml.safe_load((sim_dir / "config.yaml").read_text())
    blocks = [data.setdefault("noise", {})] + [c["noise"] for c in data["cameras"] if isinstance(c.get("noise"), dict)]
    for block in blocks:
        block.pop("static_share", None)
    data["noise"]["estimate"] = estimate
    return config.parse(copy.deepcopy(data), sim_dir / "config.yaml")


def truth_vector(run: RunResult, truth: dict[str, Any], radii: dict[str, float]) -> np.ndarray:
    """The true value of every calibration axis (analysis.calibration_axes order)."""
    out = []
    for a in run.posterior.axes:
        name, axis = a.name.rsplit(".", 1)
        if name == "radius":
            out.append(radii[axis])
            continue
        value = truth[name]["estimate"]
        out.append(value[axis] if isinstance(value, dict) else value)
    return np.array(out, dtype=np.float64)


def estimate_vector(run: RunResult) -> np.ndarray:
    out = []
    for a in run.posterior.axes:
        name, axis = a.name.rsplit(".", 1)
        if name == "radius":
            out.append(run.radii[axis])
        elif axis == "angle":
            out.append(run.offsets.angle[name])
        else:
            out.append(se3.xyz_rpy_dict(run.offsets.origin[name])[axis])
    return np.array(out, dtype=np.float64)


def nees_observable(run: RunResult, true: np.ndarray) -> tuple[float, int]:
    """NEES of the estimate over the observable subspace (module docstring), and its dimension;
    ``true``: the truth, or the aligned truth (:func:`aligned_truth`)."""
    axes = run.posterior.axes
    info, _ = analysis.schur_information(run.problem, run.solution.values, axes)
    d = np.array([a.prior_sigma for a in axes])
    w, v = np.linalg.eigh(d[:, None] * info * d[None, :])
    keep = v[:, w > 1.0 / analysis.WEAK_RATIO**2 - 1.0]
    err = keep.T @ ((estimate_vector(run) - true) / d)
    cov = keep.T @ (run.posterior.covariance / np.outer(d, d)) @ keep
    return float(err @ np.linalg.solve(cov, err)), keep.shape[1]


def nees_band(draws: int, dof: int, level: float = 0.95) -> tuple[float, float]:
    """The two-sided ``level`` band of the mean NEES over ``draws`` draws of a ``dof``-dimensional
    consistent estimator (draws·mean ~ χ²(draws·dof))."""
    lo, hi = stats.chi2.ppf([(1 - level) / 2, (1 + level) / 2], draws * dof)
    return float(lo / draws), float(hi / draws)


def pooled(along: dict[str, float], across: dict[str, float]) -> tuple[float, float]:
    """The inverse-variance weighted mean of the two static shares, and its standard error."""
    w = np.array([1.0 / along["se"] ** 2, 1.0 / across["se"] ** 2])
    x = np.array([along["value"], across["value"]])
    return float(w @ x / w.sum()), float(1.0 / np.sqrt(w.sum()))


def aligned_truth(run: RunResult, scenario: Path, tmp: Path, share: float, seed: int,
                  changes: dict[str, Any] | None = None) -> np.ndarray:
    """The truth moved along the unobservable manifold to the estimate of ``run`` (module docstring):
    the noiseless twin of the draw simulated into ``tmp`` and solved from the estimate (association,
    priors and rejection as configured; its noise the twin's true one)."""
    twin = copy.deepcopy(changes or {})
    sc = yaml.safe_load(Path(scenario).read_text())
    stereo = {**sc["noise"]["stereo"], **((twin.get("noise") or {}).get("stereo") or {})}
    twin["noise"] = {**(twin.get("noise") or {}), "joint_sigma": 0.0,
                     "stereo": {k: v * TWIN_NOISE for k, v in stereo.items()}}
    tmp.mkdir(parents=True, exist_ok=True)
    simulate(scenario_with_share(scenario, tmp, share, seed, twin), tmp / "sim")
    cfg = config.load(tmp / "sim" / "config.yaml")
    start = {s.name: s.local(run.solution.values) for s in run.prepared.specs}
    return estimate_vector(pipeline.calibrate(pipeline.prepare(cfg), initial_locals=start))


def draw(scenario: Path, tmp: Path, share: float, seed: int, changes: dict[str, Any] | None = None,
         estimate: bool = True, aligned: bool = False) -> Draw:
    """Simulate ``scenario`` with static share ``share`` and ``seed`` into ``tmp`` and calibrate it
    (``estimate`` False: under the config's noise as it is, nothing static; no shares then);
    ``aligned``: also the NEES against the aligned truth (a second, noiseless simulation and solve)."""
    tmp.mkdir(parents=True, exist_ok=True)
    path = scenario_with_share(scenario, tmp, share, seed, changes)
    simulate(path, tmp / "sim")
    cfg = config_saying_nothing(tmp / "sim", estimate)
    run = pipeline.calibrate(pipeline.prepare(cfg))
    truth = yaml.safe_load((tmp / "sim" / "truth.yaml").read_text())
    sc = yaml.safe_load(path.read_text())
    radii = {k: v["radius"] for k, v in sc["objects"]["classes"].items()}
    nees, k = nees_observable(run, truth_vector(run, truth["parameters"], radii))
    nees_aligned = (nees_observable(run, aligned_truth(run, scenario, tmp / "twin", share, seed, changes))[0]
                    if aligned else float("nan"))
    est = run.noise_estimate
    shares: dict[str, tuple[float, float, float, float]] = {}
    for cam in est.cameras if est is not None else ():
        a, c = cam.static_share_along, cam.static_share_across
        p, se = pooled(a.as_dict(), c.as_dict())
        shares[cam.name] = (a.value, c.value, p, se)
    return Draw(seed, nees, k, shares, run.posterior.variance_factor, est.rounds if est else 0,
                est.converged if est else True, nees_aligned)
