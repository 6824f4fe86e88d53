"""Still periods of each joint, decided against the jitter that joint shows in the data.

Model of one joint's reported position (docs/model.md, "Still segments"): the pose, constant while
the arm holds still, plus the motion between holds, plus white encoder jitter (σ), rounded to the
encoder's step (Δ, 0 when the positions are not quantised). Per joint and bag:

1. Δ: the step every change of the reported position is a whole multiple of (:func:`quantisation_step`).
2. The reported noise σ_t (jitter and rounding: σ_t² ≈ σ² + Δ²/12) from the second differences
   ``v[i+1] − 2 v[i] + v[i−1]`` (variance 6 σ_t² for white noise; a hold's level and a slow drift
   cancel), first over short blocks (a start value robust to the samples in motion), then only
   inside the still pieces that start value gives (:func:`analyse`).
3. Pieces (:func:`pieces`): samples far from their neighbours on both sides (beyond the noise) are
   moving; each remaining run is split recursively where the means of the two sides differ by more
   than both ``max(static_tolerance, Δ)`` and ``K_SIGMA`` standard errors of that difference
   (binary segmentation). Noise cannot split a hold (the significance test), a toggle between two
   encoder ticks cannot either (means of such samples differ by less than Δ), a real step of a few
   standard errors of the two sides' means does. A glitch of up to MAX_GLITCH samples between two
   pieces of one level does not end the hold.

A camera's still segment is then a run of its frames during which every joint on its chain stays in
one piece (:func:`pieces_at`, then observations.py).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

# A split needs the two sides' means this many of their standard errors apart: the largest of many
# candidate split points of pure noise rarely exceeds 4 (its tail grows like sqrt(2 log log n)).
K_SIGMA = 6.0
# Neighbour lags (s) the motion screen looks at; a hold shorter than twice the largest is lost to it.
SCREEN_SPAN = 0.05
BLOCK = 16  # second differences per block of the start value
MAX_GLITCH = 2  # samples in motion between two pieces of one level that do not end the hold
MIN_PIECE = 5  # samples a piece needs to count in the noise estimate
CLIP = 4.0  # second differences beyond this many of their RMS are motion (a normal one: 6e-5 of them)
# A step is accepted when this share of the position changes are whole multiples of it (within STEP_TOL
# of the step): a continuous signal passes that test for a share ~2·STEP_TOL of its changes.
STEP_SHARE = 0.99
STEP_TOL = 0.01
MIN_CHANGES = 10  # position changes needed to look for a step at all


@dataclass(frozen=True)
class Jitter:
    """One joint's measured noise while still (rad, or m for a prismatic joint)."""

    sigma: float  # white jitter, the rounding removed: sqrt(max(noise² − step²/12, 0))
    step: float  # quantisation step of the reported positions; 0: none found
    noise: float  # total RMS noise of the reported positions while still (what stillness is tested against)
    samples: int  # second differences inside still pieces behind the estimate (0: no still samples)

    @classmethod
    def of(cls, noise: float, step: float, samples: int) -> Jitter:
        return cls(math.sqrt(max(noise * noise - step * step / 12.0, 0.0)), step, noise, samples)

    @classmethod
    def pooled(cls, parts: Iterable[Jitter]) -> Jitter:
        """Several bags' estimates of one joint: noise variances weighted by their samples; the step
        found in most samples."""
        parts = list(parts)
        n = sum(p.samples for p in parts)
        noise = math.sqrt(sum(p.noise ** 2 * p.samples for p in parts) / n) if n else 0.0
        steps: dict[float, int] = {}
        for p in parts:
            if p.step > 0:
                steps[p.step] = steps.get(p.step, 0) + max(p.samples, 1)
        step = max(steps, key=lambda s: steps[s]) if steps else 0.0
        return cls.of(noise, step, n)


def quantisation_step(v: np.ndarray) -> float:
    """The step all changes of ``v`` are whole multiples of (an encoder's tick), else 0."""
    d = np.abs(np.diff(v))
    d = d[d > 1e-12 * max(1.0, float(np.max(np.abs(v))) if len(v) else 1.0)]
    if len(d) < MIN_CHANGES:
        return 0.0
    step = float(np.min(d))
    ratio = d / step
    whole = np.abs(ratio - np.round(ratio)) <= STEP_TOL
    small = ratio <= 1.0 / STEP_TOL  # large changes are motion: their rounding is no evidence either way
    if np.sum(small) < MIN_CHANGES or np.mean(whole[small]) < STEP_SHARE:
        return 0.0
    # the step as the mean of the single-tick changes: the smallest one carries the float error of two values
    return float(np.mean(d[np.abs(ratio - 1.0) <= STEP_TOL]))


def rough_noise(v: np.ndarray) -> float:
    """A start value of the reported noise: the lower quartile of the second differences' RMS over
    blocks of BLOCK (robust to up to ~3/4 of the blocks in motion), as a noise sigma."""
    e = v[2:] - 2.0 * v[1:-1] + v[:-2]
    if len(e) == 0:
        return 0.0
    nb = max(len(e) // BLOCK, 1)
    blocks = np.sqrt(np.mean(e[: nb * BLOCK].reshape(nb, -1) ** 2, axis=1)) if len(e) >= BLOCK else \
        np.array([math.sqrt(float(np.mean(e ** 2)))])
    # 0.863: the lower quartile of sqrt(chi2_16 / 16), so that a noise-only record is about unbiased
    return float(np.percentile(blocks, 25)) / 0.863 / math.sqrt(6.0)


def _moving(t: np.ndarray, v: np.ndarray, jump: float) -> np.ndarray:
    """Samples farther than ``jump`` from their neighbours on both sides, at some lag up to SCREEN_SPAN."""
    n = len(v)
    moving = np.zeros(n, dtype=bool)
    dt = float(np.median(np.diff(t))) if n > 1 else 0.0
    lag = 1
    while lag < n and (lag == 1 or lag * dt <= SCREEN_SPAN):
        d = np.abs(v[lag:] - v[:-lag])
        back = np.concatenate([np.full(lag, np.inf), d])
        ahead = np.concatenate([d, np.full(lag, np.inf)])
        moving |= np.minimum(back, ahead) > jump
        lag *= 2
    return moving


def pieces(t: np.ndarray, v: np.ndarray, noise: float, step: float, floor: float) -> np.ndarray:
    """Piece index per sample of one joint's time-ordered samples (stamps ``t`` in s, positions ``v``);
    −1 for samples in clear motion. Within a piece the joint is still (module docstring)."""
    n = len(v)
    out = np.full(n, -1, dtype=int)
    if n == 0:
        return out
    effect = max(floor, step) * (1.0 + 1e-9)  # a clean one-tick change is the encoder's resolution: still
    moving = _moving(t, v, effect + K_SIGMA * noise * math.sqrt(2.0))
    edges = np.flatnonzero(np.diff(np.concatenate([[1], moving.astype(np.int8), [1]])))
    runs = [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]  # [start, end) of still runs
    found: list[tuple[int, int]] = []
    while runs:
        a, b = runs.pop()
        m = b - a
        if m < 2:
            found.append((a, b))
            continue
        c = np.cumsum(v[a:b])
        k = np.arange(1, m)
        left, right = c[:-1] / k, (c[-1] - c[:-1]) / (m - k)
        gap = np.abs(left - right)
        stat = gap / np.sqrt(1.0 / k + 1.0 / (m - k))
        stat[gap <= effect] = -1.0
        best = int(np.argmax(stat))
        if stat[best] <= K_SIGMA * noise:
            found.append((a, b))
        else:
            runs += [(a, a + best + 1), (a + best + 1, b)]
    # hysteresis: a stray sample or two (a glitch, a burst of jitter beyond the screen) does not end a
    # hold; the pieces on both sides stay one piece unless their means pass the same split test
    label, total, count, end = -1, 0.0, 0, -1
    for a, b in sorted(found):
        piece_sum, n = float(np.sum(v[a:b])), b - a
        if not (label >= 0 and 0 < a - end <= MAX_GLITCH and
                not _distinct(total / count, count, piece_sum / n, n, effect, noise)):
            label, total, count = label + 1, 0.0, 0
        out[a:b] = label
        total, count, end = total + piece_sum, count + n, b
    return out


def _distinct(m1: float, n1: int, m2: float, n2: int, effect: float, noise: float) -> bool:
    """Two runs of samples with means m1, m2 are different holds (the split test of :func:`pieces`)."""
    gap = abs(m1 - m2)
    return gap > effect and gap > K_SIGMA * noise * math.sqrt(1.0 / n1 + 1.0 / n2)


def still_noise(v: np.ndarray, piece: np.ndarray) -> tuple[float, int]:
    """(sum of squared second differences / 6, their count) over pieces of ≥ MIN_PIECE samples, those
    beyond CLIP times their RMS left out (repeatedly): the last sample of a move that came within the
    floor of the hold belongs to the hold's piece, but its second difference is motion, not jitter."""
    e = v[2:] - 2.0 * v[1:-1] + v[:-2]
    p = piece[1:-1]
    same = (p >= 0) & (piece[:-2] == p) & (piece[2:] == p)
    if same.any():
        sizes = np.bincount(piece[piece >= 0])
        same &= sizes[np.where(p >= 0, p, 0)] >= MIN_PIECE
    e = e[same]
    for _ in range(5):
        keep = np.abs(e) <= CLIP * math.sqrt(float(np.mean(e ** 2))) if len(e) else np.zeros(0, dtype=bool)
        if keep.all():
            break
        e = e[keep]
    return float(np.sum(e ** 2)) / 6.0, len(e)


def analyse(t: np.ndarray, v: np.ndarray, floor: float) -> tuple[np.ndarray, Jitter]:
    """One joint's pieces and measured jitter (module docstring): the noise from the start value's
    pieces, the pieces from that noise."""
    step = quantisation_step(v)
    noise = rough_noise(v)
    ss, count = still_noise(v, pieces(t, v, noise, step, floor))
    if count:
        noise = math.sqrt(ss / count)
    piece = pieces(t, v, noise, step, floor)
    ss, count = still_noise(v, piece)
    return piece, Jitter.of(math.sqrt(ss / count) if count else noise, step, count)


def pieces_at(ts: np.ndarray, piece: np.ndarray, t: np.ndarray, tolerance: float) -> np.ndarray:
    """The piece of each stamp ``t``, as ``JointTracks.at`` places it between the samples ``ts``: when
    it interpolates between two samples of different pieces (or a moving one), −1; a stamp at a sample,
    or taking the nearest sample, that sample's piece."""
    if len(ts) == 1:
        return np.full(len(t), piece[0])
    i = np.clip(np.searchsorted(ts, t), 1, len(ts) - 1)
    t0, t1, p0, p1 = ts[i - 1], ts[i], piece[i - 1], piece[i]
    inside = (t >= t0) & (t <= t1) & (t1 - t0 <= 2 * tolerance)
    between = np.where(t == t1, p1, np.where((t == t0) | (p0 == p1), p0, -1))
    nearest = np.where(np.abs(t - t0) <= np.abs(t - t1), p0, p1)
    return np.where(inside, between, nearest)


def segments(keys: np.ndarray, stamps: np.ndarray) -> np.ndarray:
    """Segment index per row (time order) from each row's piece per joint ``keys`` (rows × joints):
    a new segment where any joint changes piece; a frame with a joint in motion (−1) is a segment of
    its own (dropped later as a moving frame), and the segment around it goes on when every joint is
    back in its piece (a glitch, :func:`pieces`). Numbered in order of first appearance."""
    n = len(keys)
    if n == 0:
        return np.zeros(0, dtype=int)
    moving = np.asarray(np.any(keys < 0, axis=1), dtype=bool)
    still = keys[~moving]
    change = np.zeros(len(still), dtype=bool)
    change[1:] = np.any(still[1:] != still[:-1], axis=1)
    code = np.zeros(n, dtype=np.int64)
    code[~moving] = np.cumsum(change)
    frame = np.unique(stamps[moving], return_inverse=True)[1].reshape(-1)
    code[moving] = int(change.sum()) + 1 + frame
    _, first, inverse = np.unique(code, return_index=True, return_inverse=True)
    rank = np.empty(len(first), dtype=int)
    rank[np.argsort(first)] = np.arange(len(first))
    return rank[inverse.reshape(-1)]
