"""Shared test utilities: central-difference Jacobians of GTSAM factors; calibration.yaml vs truth.yaml."""

from __future__ import annotations

import gtsam
import numpy as np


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


def observable_axes(doc: dict) -> set[str]:
    """calibration.yaml's parameter axes that no reported unobservable direction involves (|c| > 0.1)."""
    names = doc["covariance"]["names"]
    involved = {n for u in doc["unobservable"] for n, c in u["components"].items() if abs(c) > 0.1}
    return set(names) - involved


def observable_vs_truth(doc: dict, truth: dict) -> list[tuple[str, float, float, float]]:
    """(axis name, estimate, true value, sigma) of every observable axis; ``truth`` is truth.yaml's
    ``parameters``."""
    observable = observable_axes(doc)
    rows = []
    for name, p in doc["parameters"].items():
        origin = p["kind"] == "origin"
        for axis in p["free"] if origin else ["angle"]:
            if f"{p['joint']}.{axis}" not in observable:
                continue
            values = [d[axis] if origin else d for d in (p["estimate"], truth[name]["estimate"], p["sigma"])]
            rows.append((f"{name}.{axis}", *values))
    return rows
