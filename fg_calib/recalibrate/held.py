"""Hold mode (the default, ``--free J1,J2``): only the freed joints are estimated, as corrections on the
earlier calibration; every other parameter keeps its earlier estimate and sigma (see the package doc)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from fg_calib import pipeline
from fg_calib.graph import ParamSpec, build_problem
from fg_calib.graph.marginals import marginal_information
from fg_calib.graph.params import axis_names, with_zero
from fg_calib.recalibrate.session import RecalibrationError, Session, compose, held_prep, specs_of
from fg_calib.results import HeldParameters, Recalibration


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
    problem = build_problem(run.prepared.cfg, model, session.prep.data, session.prep.assoc,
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


def recalibrate_held(session: Session, freed: Sequence[str],
                     progress: Callable[[int, float], None] | None = None) -> pipeline.RunResult:
    """Hold every parameter but those of the ``freed`` joints at the parent's estimate (see the package doc)."""
    if not freed:
        raise RecalibrationError("--free: name the joint(s) whose parameters may have changed, e.g. "
                                 f"--free {session.specs[0].joint} (or use --keep-covariance or --check)")
    freed_specs = specs_of(session.specs, freed)
    held = [s for s in session.specs if s not in freed_specs]
    run = pipeline.calibrate(held_prep(session, freed_specs), progress=progress)
    change = run.offsets
    totals = compose(session.tree, session.parent.offsets, change)
    names, cov = _propagate_held(session, run, held)
    # order the covariance like a full run: parameters in config order, then radii
    order = axis_names(session.specs) + [n for n in names if n.startswith("radius.")]
    idx = [names.index(n) for n in order]
    earlier = session.parent.doc["parameters"]
    hold = HeldParameters(tuple(session.specs), {s.name: earlier[s.name] for s in held}, change, tuple(order),
                          cov[np.ix_(idx, idx)])
    rec = Recalibration("hold", tuple(freed), session.parent.reference(), hold)
    # write from the URDF as written, with the totals: calibrated.urdf is drop-in
    return replace(run, prepared=replace(run.prepared, tree=session.tree), offsets=totals, recalibration=rec)

