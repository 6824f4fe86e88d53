"""The reprojection measurement (2-D pixel views) and the cameras' intrinsics variables (docs/model.md,
"Pixel observations").

A pixel view of a target point measures uv = project(R_o·p; θ) (camera_model.project), p = G·m the
camera-frame point of the generic observation factor (graph/targets.py), R_o = optical_R_frame (the
REP 103 convention of the camera's frame) and θ = (fx, fy, cx, cy, D...) the camera's intrinsics; the
residual r = uv − z is in pixels. Its Jacobians come by the chain rule: ∂r/∂key = ∂uv/∂p_o · R_o · ∂p/∂key
for every geometry key (camera_point's ∂p/∂key), and ∂uv/∂θ for the intrinsics.

Refined intrinsics (``cameras[i].intrinsics.free``) are one vector variable per camera, ``keys.K(c)``,
holding the free entries of θ (px, or unitless coefficients) in θ's order; the others stay at the camera's
given values. Each free entry has the prior N(given value, σ) with σ = sigma_focal (fx, fy), sigma_center
(cx, cy) or sigma_distortion (a coefficient).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import gtsam
import numpy as np

from fg_calib.camera_model import Intrinsics, project
from fg_calib.config import IntrinsicsConfig, NoiseConfig
from fg_calib.graph import keys
from fg_calib.graph.targets import Relative, camera_point


@dataclass(frozen=True)
class IntrinsicsVariable:
    """One camera's refined intrinsics: its key, the indices of θ it holds, their prior means and sigmas."""

    camera: str  # the camera's name
    key: int
    intrinsics: Intrinsics  # the given (prior) values
    free: np.ndarray  # indices into θ (int)
    names: tuple[str, ...]  # of the free entries (fx, cx, k1, ...)
    sigma: np.ndarray  # prior sigma per free entry (px or unitless)

    @property
    def mean(self) -> np.ndarray:
        return self.intrinsics.vector()[self.free]

    def theta(self, values: gtsam.Values) -> np.ndarray:
        """θ at ``values``: the given intrinsics with the free entries replaced by the variable's."""
        out = self.intrinsics.vector()
        out[self.free] = np.asarray(values.atVector(self.key), dtype=np.float64)
        return out

    def prior(self) -> gtsam.NonlinearFactor:
        return gtsam.PriorFactorVector(self.key, self.mean, gtsam.noiseModel.Diagonal.Sigmas(self.sigma))


def intrinsics_variable(camera_index: int, camera: str, intr: Intrinsics, config: IntrinsicsConfig
                        ) -> IntrinsicsVariable | None:
    """The variable of ``config.free`` (None when nothing is refined)."""
    if not config.free:
        return None
    names = intr.names
    free = np.array([names.index(n) for n in names if n in config.free], dtype=int)
    sigma = np.array([config.sigma_focal if names[i] in ("fx", "fy") else config.sigma_center
                      if names[i] in ("cx", "cy") else config.sigma_distortion for i in free])
    return IntrinsicsVariable(camera, keys.K(camera_index), intr, free, tuple(names[i] for i in free), sigma)


@dataclass(frozen=True)
class PixelMeasurement:
    """A pixel ``z`` (2,) px of the target point ``point`` (target frame, m; zero for a free point), seen by a
    camera of intrinsics ``intrinsics`` whose frame is rotated to the optical one by ``optical_r_frame``;
    ``variable``: the camera's refined intrinsics, if any (graph/targets.py's Measurement protocol)."""

    z: np.ndarray
    point: np.ndarray
    intrinsics: Intrinsics
    optical_r_frame: np.ndarray
    variable: IntrinsicsVariable | None = None

    @property
    def dim(self) -> int:
        return 2

    @property
    def keys(self) -> tuple[int, ...]:
        return () if self.variable is None else (self.variable.key,)

    def residual(self, rel: Relative, values: gtsam.Values,
                 want_jacobians: bool) -> tuple[np.ndarray, dict[int, np.ndarray]]:
        p, dp = camera_point(rel, self.point)
        theta = self.variable.theta(values) if self.variable is not None else self.intrinsics.vector()
        uv, j_p, j_theta = project((self.optical_r_frame @ p)[None, :], theta, self.intrinsics.model)
        r = uv[0] - self.z
        if not want_jacobians:
            return r, {}
        d_p = j_p[0] @ self.optical_r_frame  # ∂uv/∂p in the camera's own frame
        out = {k: d_p @ j for k, j in dp.items()}
        if self.variable is not None:
            out[self.variable.key] = j_theta[0][:, self.variable.free]
        return r, out


def pixel_covariance(noise: NoiseConfig, n: int) -> np.ndarray:
    """A pixel view's covariance (px²): pixel_sigma²·(s + (1 − s)/n) + pixel_view_sigma² on u and v, s =
    static_share (the part of the per-frame error that repeats in every frame of the view)."""
    s = noise.static_share
    var = noise.pixel_sigma ** 2 * (s + (1.0 - s) / max(n, 1)) + noise.pixel_view_sigma ** 2
    return var * np.eye(2)


def intrinsics_priors(variables: Sequence[IntrinsicsVariable]) -> list[gtsam.NonlinearFactor]:
    return [v.prior() for v in variables]
