"""Marginal information of some variables of a graph, the others (landmarks, 3-D points) eliminated.

The information of the kept variables is the Schur complement of the linearised graph's Hessian,
H_kk − H_ko H_oo⁻¹ H_ok. It is computed with GTSAM's sparse elimination: linearise to a
GaussianFactorGraph, eliminate the other keys (``eliminatePartialSequential``, COLAMD order among
them), and take the dense Hessian of what remains, which touches the kept keys only. Each landmark
is eliminated against the parameters its factors touch, so memory grows with the landmarks'
factors, not with (parameters + 3·landmarks)² as a dense Hessian of everything would.

Axes inside a kept variable that are not asked for (the locked axes of an origin offset) are
conditioned on, not marginalised: :meth:`Information.block` takes the sub-block.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import gtsam
import numpy as np


def touched_keys(graph: gtsam.NonlinearFactorGraph) -> set[int]:
    """The keys the factors of ``graph`` depend on."""
    out: set[int] = set()
    for i in range(graph.size()):
        out.update(graph.at(i).keys())
    return out


def key_dims(values: gtsam.Values, keys: Sequence[int]) -> dict[int, int]:
    """Tangent dimension of each of ``keys`` in ``values``."""
    zero = values.zeroVectors()
    return {k: len(zero.at(k)) for k in keys}


@dataclass(frozen=True)
class Information:
    """An information matrix over the stacked tangents of ``keys`` (in that order)."""

    keys: tuple[int, ...]
    offsets: dict[int, int]  # key -> first row of its tangent
    matrix: np.ndarray

    def block(self, axes: Sequence[tuple[int, int]]) -> np.ndarray:
        """The sub-block over ``(key, tangent index)`` axes (the other axes conditioned on)."""
        idx = [self.offsets[k] + i for k, i in axes]
        return self.matrix[np.ix_(idx, idx)]


def marginal_information(graph: gtsam.NonlinearFactorGraph | Sequence[gtsam.NonlinearFactorGraph],
                         values: gtsam.Values, keys: Sequence[int]) -> Information:
    """Information over ``keys`` of ``graph`` (or the union of several graphs) linearised at ``values``,
    with every other key the factors touch eliminated.

    A key no factor touches gets zero rows and columns (``values`` must still hold it, for its
    dimension). The elimination raises RuntimeError if an eliminated variable is undetermined.
    """
    graphs = [graph] if isinstance(graph, gtsam.NonlinearFactorGraph) else list(graph)
    keys = list(dict.fromkeys(keys))
    dims = key_dims(values, keys)
    offsets, n = {}, 0
    for k in keys:
        offsets[k], n = n, n + dims[k]
    info = np.zeros((n, n))
    present: set[int] = set()
    linear = gtsam.GaussianFactorGraph()
    for g in graphs:
        present |= touched_keys(g)
        linear.push_back(g.linearize(values))
    kept = [k for k in keys if k in present]
    others = [k for k in present if k not in offsets]
    if others:
        _, linear = linear.eliminatePartialSequential(gtsam.KeyVector(sorted(others)))
    if kept:
        ordering = gtsam.Ordering()
        for k in kept:
            ordering.push_back(k)
        h, _ = linear.hessian(ordering)
        idx = np.concatenate([offsets[k] + np.arange(dims[k]) for k in kept])
        info[np.ix_(idx, idx)] = h
    return Information(tuple(keys), offsets, info)
