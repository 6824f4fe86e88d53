"""The key scheme (GTSAM symbol shorthand), in one place.

* ``L(i)``: landmark i, a Point3 in the base frame (m).
* ``O(j)``: origin offset of parameter j, a Pose3 Δ (origin ← origin · Δ).
* ``A(j)``: angle offset of parameter j, a 1-vector δ (rad, or m for prismatic joints).
* ``R(k)``: surface radius of object class k, a 1-vector (m), when surface_offset is 'estimate'.
* ``T(k)``: fixed landmark k (k counts the config's ``landmarks:`` entries), one variable for all scenes in
  the base frame: a Point3 (m), or a Pose3 base_T_target for a rigid target (graph/targets.py).
* ``K(c)``: the refined intrinsics of camera c (its config index), a vector of the free entries of
  (fx, fy, cx, cy, D...) (px, or unitless coefficients; graph/pixels.py).
"""

import gtsam


def L(i: int) -> int:
    return int(gtsam.symbol("l", i))


def O(j: int) -> int:  # noqa: E743 - GTSAM shorthand
    return int(gtsam.symbol("o", j))


def A(j: int) -> int:
    return int(gtsam.symbol("a", j))


def R(k: int) -> int:
    return int(gtsam.symbol("r", k))


def T(k: int) -> int:
    return int(gtsam.symbol("t", k))


def K(c: int) -> int:
    return int(gtsam.symbol("k", c))
