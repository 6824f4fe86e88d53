"""Shared test utilities: central-difference Jacobians of GTSAM factors; calibration.yaml vs truth.yaml."""

from __future__ import annotations

import gtsam
import numpy as np

from fg_calib.calibration_file import axis_rows


def numeric_jacobian(factor: gtsam.NonlinearFactor, values: gtsam.Values, eps: float = 1e-6) -> np.ndarray:
    """Central differences of the unwhitened error over all the factor's keys' tangent spaces, in the
    factor's key order (the same column layout as ``analytic_jacobian``)."""
    zero = values.zeroVectors()
    cols = []
    for key in factor.keys():  # noqa: SIM118 - a GTSAM factor, not a dict
        for i in range(len(zero.at(key))):
            errs = []
            for sign in (1.0, -1.0):
                delta = values.zeroVectors()
                d = np.zeros(len(zero.at(key)))
                d[i] = sign * eps
                one = gtsam.VectorValues()
                one.insert(key, d)
                delta.update(one)
                errs.append(factor.unwhitenedError(values.retract(delta)))
            cols.append((errs[0] - errs[1]) / (2 * eps))
    return np.stack(cols, axis=1)


def analytic_jacobian(factor: gtsam.NonlinearFactor, values: gtsam.Values) -> np.ndarray:
    """The factor's own Jacobian over its keys (build the factor with a Unit noise model, so that
    linearize() does not whiten)."""
    a, _ = factor.linearize(values).jacobian()
    return np.asarray(a)


def observable_vs_truth(doc: dict, truth: dict) -> list[tuple[str, float, float, float]]:
    """(axis name, estimate, true value, sigma) of every axis no reported unobservable direction involves;
    ``truth`` is truth.yaml's ``parameters``."""
    rows = []
    for r in axis_rows(doc):
        if r["unobservable"]:
            continue
        name, axis = r["name"].rsplit(".", 1)
        true = truth[name]["estimate"]
        rows.append((r["name"], r["estimate"], true[axis] if isinstance(true, dict) else true, r["sigma"]))
    return rows
