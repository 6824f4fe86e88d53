"""Hold mode (the default, ``--free J1,J2``): only the freed joints are estimated, as corrections on the
earlier calibration; every other parameter keeps its earlier estimate and sigma (see the package doc)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

import gtsam
import numpy as np

from fg_calib import analysis, pipeline
from fg_calib.graph import ParamSpec, build_problem
from fg_calib.graph.params import axis_names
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
    problem = build_problem(session.cfg, model, session.prep.data, session.prep.assoc,
                            list(run.prepared.specs) + list(held))
    graph = gtsam.NonlinearFactorGraph()
    graph.push_back(problem.data_graph)
    graph.push_back(run.problem.prior_graph)  # priors/barriers of the freed parameters and the radii only
    present: set[int] = set()
    for i in range(graph.size()):
        present.update(graph.at(i).keys())
    values = gtsam.Values(run.solution.values)
    for s in held:
        if s.key in present:
            values.insert(s.key, gtsam.Pose3() if s.kind == "origin" else np.zeros(1))
    axes = post.axes
    held_axes = [analysis.Axis(n, s.key, int(i), float(sg)) for s in held if s.key in present
                 for n, i, sg in zip(s.axis_names, s.tangent, s.prior_sigma)]
    keys = list(dict.fromkeys([a.key for a in axes] + [a.key for a in held_axes]))
    zero = values.zeroVectors()
    dims = {k: len(zero.at(k)) for k in keys}
    ordering = gtsam.Ordering()
    for k in keys + list(problem.landmark_keys):
        ordering.push_back(k)
    h, _ = graph.linearize(values).hessian(ordering)
    n = sum(dims.values())
    hpp, hpl, hll = h[:n, :n], h[:n, n:], h[n:, n:]
    if hll.size:
        x = np.zeros_like(hpl)
        for b in range(0, hll.shape[0], 3):
            x[:, b:b + 3] = np.linalg.solve(hll[b:b + 3, b:b + 3], hpl[:, b:b + 3].T).T
        hpp = hpp - x @ hpl.T
    offset, pos = {}, 0
    for k in keys:
        offset[k], pos = pos, pos + dims[k]
    fi = [offset[a.key] + a.index for a in axes]
    hi = [offset[a.key] + a.index for a in held_axes]
    # columns of held axes no data factor touches stay zero
    h_fh = np.zeros((len(fi), len(h_names)))
    present_names = [a.name for a in held_axes]
    h_fh[:, [h_names.index(nm) for nm in present_names]] = hpp[np.ix_(fi, hi)]
    k_gain = np.linalg.solve(hpp[np.ix_(fi, fi)], h_fh)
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

