"""Hold mode (the default, ``--free J1,J2``): only the freed joints are estimated, as corrections on the
earlier calibration; every other parameter keeps its earlier estimate and sigma (see the package doc)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from fg_calib import pipeline
from fg_calib.config import AXES
from fg_calib.graph import ParamSpec, build_problem
from fg_calib.graph.marginals import marginal_information
from fg_calib.graph.params import axis_names, with_zero
from fg_calib.recalibrate.session import RecalibrationError, Session, _held_prep, _origin_estimate, _subset, compose
from fg_calib.robot import Offsets


def _propagate_held(session: Session, run: pipeline.RunResult, held: Sequence[ParamSpec]
                    ) -> tuple[list[str], np.ndarray]:
    """Joint covariance over (freed axes + radii, held axes), to first order.

    The freed estimate depends on the held values through the new data: x_f(x_h) with
    ∂x_f/∂x_h = −H_ff⁻¹ H_fh (landmarks marginalised, H from the data and the freed priors). With the
    held parameters' earlier covariance Σ_h: Σ_f = Σ_f|h + K Σ_h Kᵀ, Σ_fh = −K Σ_h, K = H_ff⁻¹ H_fh.
    """
    post = run.posterior
    f_names = [a.name for a in post.axes]
    h_names = axis_names(held)
    sigma_h = session.parent.covariance(h_names) if h_names else np.zeros((0, 0))
    if not h_names:
        return f_names, post.covariance
    # the same graph with the held parameters as variables at zero change
    model = session.tree.with_offsets(session.parent.offsets)
    problem = build_problem(session.cfg, model, session.prep.data, session.prep.assoc,
                            list(run.prepared.specs) + list(held))
    values = with_zero(run.solution.values, held)
    f_axes = [(a.key, a.index) for a in post.axes]
    h_axes = [(s.key, int(i)) for s in held for i in s.tangent]  # in h_names order
    # priors/barriers of the freed parameters and the radii only; held axes no data factor touches
    # get zero information
    info = marginal_information([problem.data_graph, run.problem.prior_graph], values,
                                [k for k, _ in f_axes + h_axes]).block(f_axes + h_axes)
    nf = len(f_axes)
    hpp, h_fh = info[:nf, :nf], info[:nf, nf:]
    k_gain = np.linalg.solve(hpp, h_fh)
    cov_f = post.covariance + k_gain @ sigma_h @ k_gain.T
    cov_fh = -k_gain @ sigma_h
    full = np.block([[cov_f, cov_fh], [cov_fh.T, sigma_h]])
    return f_names + h_names, 0.5 * (full + full.T)


def _parameters_doc(session: Session, totals: Offsets, freed_specs: Sequence[ParamSpec], names: list[str],
                    cov: np.ndarray, conditional: dict[str, float], change: Offsets) -> dict[str, Any]:
    sig = dict(zip(names, np.sqrt(np.clip(np.diag(cov), 0.0, None))))
    freed = {s.name for s in freed_specs}
    out: dict[str, Any] = {}
    for s in session.specs:
        earlier = session.parent.doc["parameters"][s.name]
        if s.name not in freed:
            entry = {k: earlier[k] for k in ("kind", "joint", "free", "estimate", "sigma", "prior_sigma")
                     if k in earlier}
            entry["held"] = True
            out[s.name] = entry
            continue
        prior = dict(zip(s.free, s.prior_sigma))
        if s.kind == "origin":
            est = _origin_estimate(totals.origin[s.joint])
            out[s.name] = {
                "kind": "origin", "joint": s.joint, "free": list(s.free), "estimate": est,
                "sigma": {a: float(sig.get(f"{s.joint}.{a}", 0.0)) for a in AXES},
                "sigma_given_held": {a: float(conditional.get(f"{s.joint}.{a}", 0.0)) for a in AXES},
                "prior_sigma": prior, "held": False,
                "change": _origin_estimate(change.origin[s.joint]),
            }
        else:
            out[s.name] = {"kind": "angle", "joint": s.joint, "estimate": float(totals.angle[s.joint]),
                           "sigma": float(sig[f"{s.joint}.angle"]),
                           "sigma_given_held": float(conditional[f"{s.joint}.angle"]),
                           "prior_sigma": prior["angle"], "held": False,
                           "change": float(change.angle[s.joint])}
    return out


def _correlation(cov: np.ndarray) -> np.ndarray:
    s = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.round(np.nan_to_num(cov / np.outer(s, s)), 6)


def recalibrate_held(session: Session, freed: Sequence[str],
                     progress: Callable[[int, float], None] | None = None) -> pipeline.RunResult:
    """Hold every parameter but those of the ``freed`` joints at the parent's estimate (see the package doc)."""
    if not freed:
        raise RecalibrationError("--free: name the joint(s) whose parameters may have changed, e.g. "
                                 f"--free {session.specs[0].joint} (or use --keep-covariance or --check)")
    freed_specs = _subset(session.specs, freed)
    held = [s for s in session.specs if s not in freed_specs]
    run = pipeline.calibrate(_held_prep(session, freed_specs), progress=progress)
    change = run.offsets
    totals = compose(session.tree, session.parent.offsets, change)
    names, cov = _propagate_held(session, run, held)
    conditional = dict(zip([a.name for a in run.posterior.axes], run.posterior.sigma))
    params = _parameters_doc(session, totals, freed_specs, names, cov, conditional, change)
    # order the covariance like a full run: parameters in config order, then radii
    order = axis_names(session.specs) + [n for n in names if n.startswith("radius.")]
    idx = [names.index(n) for n in order]
    cov = cov[np.ix_(idx, idx)]
    extra = {
        "parameters": params,
        "covariance": {"names": order, "matrix": cov,
                       "note": "freed axes include the held parameters' earlier covariance, propagated to "
                               "first order; held blocks are the earlier result's"},
        "correlation": {"names": order, "matrix": _correlation(cov)},
        "mode": "hold",
        "freed": list(freed),
        "held": [s.name for s in held],
        "parent": session.parent.reference(),
    }
    # write from the URDF as written, with the totals: calibrated.urdf is drop-in
    return replace(run, prepared=replace(run.prepared, tree=session.tree), offsets=totals,
                   extra={**run.extra, **extra})

