"""All the segment factors of a graph evaluated together, one vectorised numpy pass per chain structure
(docs/conventions.md, "Working with GTSAM").

A segment factor (graph/segment.py) is one Python call per linearisation, and inside it a few dozen numpy calls
on arrays of a handful of views: their fixed overhead, not the arithmetic, is most of its cost. The segments of
one camera share their chain's structure (the same variable terms in the same order; only the fixed parts F
differ, the joint positions being different), so :class:`SegmentBatch` evaluates the chains of all of them as
stacked (S, 4, 4) products and the residuals, Jacobians, whitening and robust weights of all their views at
once, with the formulas of segment.segment_evaluate and segment.segment_factor; each segment factor then only
slices its rows and Jacobian blocks out of the precomputed arrays.

The precomputed arrays serve a factor only inside :meth:`SegmentBatch.prepared`, the window the solver wraps
around its own ``graph.linearize(values)`` or ``graph.error(values)``, and only for that very ``values`` object
at the curvature switch's state then: any other caller, any other Values (a copy GTSAM makes, a perturbed point,
a subgraph's own values) and any call outside the window evaluates the factor by itself, so a cached result is
never stale. Both ways give the same numbers to rounding (tests/test_batch.py: 1e-12 relative).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import gtsam
import numpy as np

from fg_calib.graph.factors import POSE, ChainTerm, angle_matrix
from fg_calib.graph.segment import (
    CurvatureSwitch,
    Kernel,
    SegmentJacobians,
    SegmentViews,
    curvature_rows,
    model_starts,
)

_DIAG = np.arange(3)
_NEXT, _AFTER = np.array([1, 2, 0]), np.array([2, 0, 1])  # (a × b) = a[_NEXT]·b[_AFTER] − a[_AFTER]·b[_NEXT]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b along the last axis, broadcast. Each component is the one rounding of each of the two products and
    of their difference, which is what segment.py's einsums over the Levi-Civita symbol compute (their other
    seven terms are exact zeros), so the two agree bit for bit."""
    return a[..., _NEXT] * b[..., _AFTER] - a[..., _AFTER] * b[..., _NEXT]


def _skew(a: np.ndarray) -> np.ndarray:
    """[a]x of each 3-vector along the last axis (se3.skew, stacked)."""
    out = np.zeros(a.shape + (3,))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -a[..., 2], a[..., 1], -a[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = a[..., 2], -a[..., 1], a[..., 0]
    return out


@dataclass(frozen=True)
class _Group:
    """The segments of one chain structure, and their views stacked (M views, S segments)."""

    terms: tuple[ChainTerm, ...]
    revolute: np.ndarray  # term indices by kind
    prismatic: np.ndarray
    poses: tuple[int, ...]
    starts: np.ndarray  # first column of each term (the total last), as SegmentViews.starts
    fixed: tuple[np.ndarray, ...]  # k+1 arrays (S, 4, 4): the chains' fixed parts
    segment: np.ndarray  # (M,) per view its segment, 0..S-1
    landmark: np.ndarray  # (M,) per view its landmark, index into SegmentBatch.landmark_keys
    z: np.ndarray  # (M, 3) m
    sqrt_info: np.ndarray  # (M, 3, 3) 1/m
    radius: np.ndarray  # (M,) fixed surface offsets (m)
    radius_views: np.ndarray  # views with a radius variable ...
    radius_index: np.ndarray  # ... and its index into SegmentBatch.radius_keys
    block: np.ndarray  # (M,) per view the landmark Jacobian block its rows land in
    blocks: int
    radius_block: np.ndarray  # per view of radius_views its radius Jacobian block
    radius_blocks: int

    @property
    def size(self) -> int:
        return len(self.segment)


@dataclass(frozen=True)
class _Out:
    """A group's precomputed results at one point; rows flattened view-major (3 per view)."""

    residuals: np.ndarray  # (M, 3) h − z, m
    jacobians: np.ndarray | None  # (M, 3, 3 + Σ term dims + 1): unwhitened, [landmark, terms, radius]
    error_rows: np.ndarray  # (3M,) what the factors return for an error evaluation
    rows: np.ndarray | None  # (3M,) ... and for a linearisation (None: residuals only)
    landmark_blocks: np.ndarray | None  # (blocks, 3, 3): per segment and landmark, its rows (zero elsewhere)
    columns: np.ndarray | None  # (Σ term dims, 3M): the terms' whitened Jacobian columns, transposed
    radius_blocks: np.ndarray | None  # (radius blocks, 3)


@dataclass(frozen=True)
class _State:
    values: gtsam.Values
    jacobians: bool
    curvature: bool
    groups: list[_Out]


class SegmentBatch:
    """The segment factors ``segments`` of one graph (the order of their ``index``), with the kernel and
    curvature switch they were built with."""

    def __init__(self, segments: Sequence[SegmentViews], kernel: Kernel, curvature: CurvatureSwitch | None) -> None:
        self.segments = list(segments)
        self.kernel = kernel
        self.curvature = curvature
        self.landmark_keys = list(dict.fromkeys(k for v in segments for k in v.landmark_keys))
        self.radius_keys = list(dict.fromkeys(k for v in segments for k in v.radius_keys if k is not None))
        self._state: _State | None = None
        lm_index = {k: i for i, k in enumerate(self.landmark_keys)}
        r_index = {k: i for i, k in enumerate(self.radius_keys)}
        by_structure: dict[tuple[object, ...], list[int]] = {}
        for s, views in enumerate(segments):
            sig = tuple((t.kind, t.key, t.axis.tobytes()) for t in views.model.terms)
            by_structure.setdefault(sig, []).append(s)
        self._groups: list[_Group] = []
        self._terms: dict[int, tuple[ChainTerm, np.ndarray, np.ndarray]] = {}  # key -> (term, [a]x, [a]x²)
        # per segment: (group, 3·first view, 3·end view, first landmark block, landmarks, first radius block,
        # radius keys, the terms' column ranges in the group's columns)
        self._layout: list[tuple[int, int, int, int, int, int, int, list[tuple[int, int]]]] = [
            (0, 0, 0, 0, 0, 0, 0, [])] * len(segments)
        # per group, its views' positions among all views in segment order (what residuals() returns)
        self._order: list[np.ndarray] = []
        starts_total = np.cumsum([0] + [v.size for v in segments])
        for members in by_structure.values():
            self._add_group(members, lm_index, r_index, starts_total)

    def _add_group(self, members: list[int], lm_index: dict[int, int], r_index: dict[int, int],
                   first_view: np.ndarray) -> None:
        segs = [self.segments[s] for s in members]
        model = segs[0].model
        for term, k, k2 in zip(model.terms, model.skews, model.skews2):
            self._terms.setdefault(term.key, (term, k, k2))
        g = len(self._groups)
        segment, block, radius_views, radius_index, radius_block = [], [], [], [], []
        n_blocks = n_rblocks = view = 0
        starts = model_starts(model)
        columns = [(int(a), int(b)) for a, b in zip(starts[:-1], starts[1:])]
        for j, (s, views) in enumerate(zip(members, segs)):
            m = views.size
            lms = list(dict.fromkeys(views.landmark_keys))
            radii = list(dict.fromkeys(k for k in views.radius_keys if k is not None))
            self._layout[s] = (g, 3 * view, 3 * (view + m), n_blocks, len(lms), n_rblocks, len(radii), columns)
            for i, (lk, rk) in enumerate(zip(views.landmark_keys, views.radius_keys)):
                segment.append(j)
                block.append(n_blocks + lms.index(lk) * m + i)
                if rk is not None:
                    radius_views.append(view + i)
                    radius_index.append(r_index[rk])
                    radius_block.append(n_rblocks + radii.index(rk) * m + i)
            n_blocks += len(lms) * m
            n_rblocks += len(radii) * m
            view += m
        self._order.append(np.concatenate([first_view[s] + np.arange(v.size) for s, v in zip(members, segs)]))
        ints = np.array
        self._groups.append(_Group(
            model.terms, model.revolute, model.prismatic,
            tuple(i for i, t in enumerate(model.terms) if t.kind == POSE), starts,
            tuple(np.stack([v.model.fixed[i] for v in segs]) for i in range(len(model.fixed))),
            ints(segment, dtype=int), ints([lm_index[k] for v in segs for k in v.landmark_keys], dtype=int),
            np.concatenate([v.z for v in segs]), np.concatenate([v.sqrt_info for v in segs]),
            np.concatenate([v.radius for v in segs]), ints(radius_views, dtype=int), ints(radius_index, dtype=int),
            ints(block, dtype=int), n_blocks, ints(radius_block, dtype=int), n_rblocks))

    @contextmanager
    def prepared(self, values: gtsam.Values, jacobians: bool = True) -> Iterator[None]:
        """Within the block, the batch's factors called with ``values`` (this object, unchanged meanwhile) slice
        results computed here in one pass: with ``jacobians``, for ``graph.linearize(values)`` and
        ``graph.error(values)``, else for ``graph.error(values)`` only."""
        self._state = self._compute(values, jacobians)
        try:
            yield
        finally:
            self._state = None

    def serve(self, index: int, values: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray | None:
        """Segment factor ``index``'s rows at ``values`` (and its Jacobian blocks into ``H`` when asked), or
        None when nothing precomputed applies (the factor then evaluates itself)."""
        st = self._state
        if (st is None or values is not st.values or (H is not None and not st.jacobians)
                or (self.curvature is not None and self.curvature.on) != st.curvature):
            return None
        g, a, b, lb, n_lm, rb, n_r, columns = self._layout[index]
        out = st.groups[g]
        if H is None:
            return out.error_rows[a:b]
        assert out.rows is not None and out.landmark_blocks is not None and out.columns is not None
        rows = b - a
        blocks = out.landmark_blocks[lb:lb + n_lm * rows // 3].reshape(n_lm, rows, 3)  # (3m, 3) per landmark
        for j in range(n_lm):
            H[j] = blocks[j]
        cols = out.columns[:, a:b]
        for i, (c0, c1) in enumerate(columns):
            H[n_lm + i] = cols[c0:c1].T
        if n_r:
            assert out.radius_blocks is not None
            radius = out.radius_blocks[rb:rb + n_r * rows // 3].reshape(n_r, rows, 1)
            for j in range(n_r):
                H[n_lm + len(columns) + j] = radius[j]
        return out.rows[a:b]

    def residuals(self, values: gtsam.Values) -> np.ndarray:
        """(views, 3) unwhitened residuals h − z (m, camera frame) of all the segments' views, in segment order
        and each segment's view order (segment.segment_evaluate's, to rounding)."""
        total = sum(v.size for v in self.segments)
        out = np.zeros((total, 3))
        for res, rows in zip(self._compute(values, False).groups, self._order):
            out[rows] = res.residuals
        return out

    def jacobians(self, values: gtsam.Values) -> list[SegmentJacobians]:
        """Per segment, segment.segment_evaluate(views, values, True) (unwhitened; views of shared arrays)."""
        groups = self._compute(values, True, whiten=False).groups
        out = []
        for g, a, b, *_ in self._layout:
            jac = groups[g].jacobians
            assert jac is not None
            a, b = a // 3, b // 3
            out.append(SegmentJacobians(groups[g].residuals[a:b], jac[a:b, :, :3], jac[a:b, :, 3:-1], jac[a:b, :, -1]))
        return out

    def _compute(self, values: gtsam.Values, jacobians: bool, whiten: bool = True) -> _State:
        lm = np.array([values.atPoint3(k) for k in self.landmark_keys], dtype=np.float64).reshape(-1, 3)
        radii = np.array([float(values.atVector(k)[0]) for k in self.radius_keys], dtype=np.float64)
        parts = {}
        for key, (term, k, k2) in self._terms.items():
            parts[key] = (values.atPose3(key).matrix() if term.kind == POSE
                          else angle_matrix(term, float(values.atVector(key)[0]), k, k2))
        curvature = self.curvature is not None and self.curvature.on
        groups = [self._evaluate(g, lm, radii, parts, jacobians, curvature, whiten) for g in self._groups]
        return _State(values, jacobians, curvature, groups)

    def _evaluate(self, gr: _Group, lm_all: np.ndarray, radii: np.ndarray, parts: dict[int, np.ndarray],
                  jacobians: bool, curvature: bool, whiten: bool) -> _Out:
        k = len(gr.terms)
        s_count = len(gr.fixed[0])
        t = gr.fixed[0]
        prefixes = []
        axes = np.zeros((s_count, k, 3))
        for i, term in enumerate(gr.terms):  # the chain product of segment.factors.evaluate_chain, stacked
            t = t @ parts[term.key]
            prefixes.append(t)
            if term.kind != POSE:
                axes[:, i] = t[:, :3, :3] @ term.axis
            t = t @ gr.fixed[i + 1]
        sv = gr.segment
        rot = t[sv, :3, :3]
        lm = lm_all[gr.landmark]
        rho = gr.radius
        if len(gr.radius_views):
            rho = rho.copy()
            rho[gr.radius_views] = radii[gr.radius_index]
        p = ((lm - t[sv, :3, 3])[:, None, :] @ rot)[:, 0]
        n = np.sqrt(np.einsum("ij,ij->i", p, p))
        c = rho / n
        r = p - c[:, None] * p - gr.z
        e = np.einsum("mab,mb->ma", gr.sqrt_info, r)
        d = np.sqrt(np.einsum("ma,ma->m", e, e))
        kernel = self.kernel
        if kernel.kind == "none":
            error_rows = e.reshape(-1)
        else:  # rows whose half squared norm is ρ(d), as segment_factor's
            error_rows = (e * (np.sqrt(2.0 * kernel.loss(d)) / np.where(d > 0.0, d, 1.0))[:, None]).reshape(-1)
        if not jacobians:
            return _Out(r, None, error_rows, None, None, None, None)
        m = gr.size
        u = p / n[:, None]
        a = c[:, None, None] * (u[:, :, None] * u[:, None, :])
        a[:, _DIAG, _DIAG] += (1.0 - c)[:, None]
        dh_dl = a @ rot.transpose(0, 2, 1)
        starts = gr.starts
        width = int(starts[-1])
        jac = np.empty((m, 3, 3 + width + 1))
        jac[:, :, :3] = dh_dl
        jac[:, :, -1] = -u
        cols = jac[:, :, 3:3 + width]
        rev, pri = gr.revolute, gr.prismatic
        if len(rev):
            w = axes[:, rev]  # (S, R, 3) base-frame axes, o their origins: ∂h/∂δ = −∂h/∂L · (w × (L − o))
            o = np.stack([prefixes[i][:, :3, 3] for i in rev], axis=1)
            x = _cross(w[sv], lm[:, None, :]) - (_skew(w) @ o[..., None])[..., 0][sv]
            cols[:, :, starts[rev]] = -(dh_dl @ np.ascontiguousarray(x.transpose(0, 2, 1)))
        if len(pri):
            cols[:, :, starts[pri]] = -(dh_dl @ axes[sv][:, pri].transpose(0, 2, 1))
        for i in gr.poses:
            rp = prefixes[i][sv, :3, :3]
            g = dh_dl @ rp  # dh/d(point in frame P_i)
            local = ((lm - prefixes[i][sv, :3, 3])[:, None, :] @ rp)[:, 0]  # P_i⁻¹ L, rotated part
            # g · [local]×, i.e. each row of g crossed with local: segment_evaluate's einsum, bit for bit
            cols[:, :, starts[i]:starts[i] + 3] = _cross(g, local[:, None, :])
            cols[:, :, starts[i] + 3:starts[i] + 6] = -g
        if not whiten:
            return _Out(r, jac, error_rows, None, None, None, None)
        s = np.sqrt(kernel.weight(d))
        white = (s[:, None, None] * gr.sqrt_info) @ jac  # (M, 3, 3 + Σ dims + 1)
        b = curvature_rows(kernel, e, d, white) if curvature else s[:, None] * e
        blocks = np.zeros((gr.blocks, 3, 3))
        blocks[gr.block] = white[:, :, :3]
        columns = white[:, :, 3:3 + width].transpose(2, 0, 1).reshape(width, 3 * m)
        radius_blocks = None
        if gr.radius_blocks:
            radius_blocks = np.zeros((gr.radius_blocks, 3))
            radius_blocks[gr.radius_block] = white[gr.radius_views, :, -1]
        return _Out(r, jac, error_rows, b.reshape(-1), blocks, columns, radius_blocks)
