"""Viewing rays of 2-D (pixel) views in the base frame, and the distances that associate them (docs/model.md,
"Associating 2-D views").

A pixel view has no depth: under a robot model it is a ray from the camera's centre through the undistorted
pixel. Two views of one object have rays that (nearly) meet; a pixel view and a 3-D view (a stereo camera's
point) of one object have a point near the ray. :func:`pair_distances` gives these closest distances (m) for
any mix of views, so that the complete-linkage rule of association.py applies unchanged; :func:`triangulate_views`
places a landmark seen only in 2-D (least squares over its rays) and says when its rays are too parallel to
give a depth.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from fg_calib import se3
from fg_calib.camera_model import Intrinsics, ray_closest, triangulate, unproject
from fg_calib.observations import CameraChain, View
from fg_calib.robot import KinematicTree, Offsets

# rad: the rays of a 2-D landmark must span at least this angle, else its depth is noise: at 1° and 1 m a
# 1 px error (600 px focal length, 1.7 mrad) moves the point along the rays by ≈ 10 cm
MIN_PARALLAX = math.radians(2.0)
# m: an object closer than this to a camera is not one a detector reports. Two rays from nearby camera poses
# (a wrist camera moved a few cm) always pass close to each other near the cameras: such a crossing is no
# match, and a 2-D landmark whose rays meet this close to a camera is dropped
MIN_RANGE = 0.1


@dataclass(frozen=True)
class Ray:
    """A pixel view's viewing ray in the base frame: origin (camera centre, m) and unit direction."""

    origin: np.ndarray
    direction: np.ndarray


def view_ray(view: View, cam: CameraChain, tree: KinematicTree, offsets: Offsets, intr: Intrinsics,
             optical_r_frame: np.ndarray) -> Ray:
    """The base-frame ray of a pixel view (``view.z`` = (u, v) px) under ``tree`` with ``offsets``."""
    base_t_cam = tree.fk(cam.frame, dict(zip(cam.joints, view.q)), offsets)
    ray_optical = unproject(np.asarray(view.z, dtype=np.float64)[None, :2], intr.vector(), intr.model)[0]
    return Ray(base_t_cam[:3, 3].copy(), base_t_cam[:3, :3] @ (optical_r_frame.T @ ray_optical))


def point_to_ray(x: np.ndarray, ray: Ray) -> float:
    """Distance (m) of a point from a ray (its closest point, at t ≥ 0)."""
    w = x - ray.origin
    t = max(float(w @ ray.direction), 0.0)
    return float(np.linalg.norm(w - t * ray.direction))


def pair_distances(points: Sequence[np.ndarray | None], rays: Sequence[Ray | None],
                   min_range: float = MIN_RANGE) -> np.ndarray:
    """Symmetric (n, n) closest distances (m) between views given as a base-frame point (3-D views) or a ray
    (pixel views; exactly one of ``points[i]``, ``rays[i]`` is set): point-point, point-ray, ray-ray; two rays
    whose closest points lie nearer than ``min_range`` to a camera are no match (inf)."""
    n = len(points)
    d = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            pi, pj, ri, rj = points[i], points[j], rays[i], rays[j]
            if pi is not None and pj is not None:
                dist = float(np.linalg.norm(pi - pj))
            elif pi is not None and rj is not None:
                dist = point_to_ray(pi, rj)
            elif ri is not None and pj is not None:
                dist = point_to_ray(pj, ri)
            else:
                assert ri is not None and rj is not None
                dist, ti, tj = ray_closest(ri.origin, ri.direction, rj.origin, rj.direction)
                if min(ti, tj) < min_range:
                    dist = math.inf
            d[i, j] = d[j, i] = dist
    return d


@dataclass(frozen=True)
class Triangulated:
    """A landmark's position from its rays (m, base frame; NaN when it has none), the rays' largest angle
    (rad), whether the point lies at least MIN_RANGE in front of every camera, and its largest distance from
    one of the rays (m)."""

    point: np.ndarray
    parallax: float
    in_front: bool
    spread: float = 0.0


def triangulate_views(rays: Sequence[Ray]) -> Triangulated:
    """The least-squares point of ``rays`` (camera_model.triangulate)."""
    origins = np.array([r.origin for r in rays]).reshape(-1, 3)
    dirs = np.array([r.direction for r in rays]).reshape(-1, 3)
    point, parallax = triangulate(origins, dirs)
    finite = bool(np.all(np.isfinite(point)))
    front = finite and all(float((point - r.origin) @ r.direction) >= MIN_RANGE for r in rays)
    spread = max((point_to_ray(point, r) for r in rays), default=0.0) if finite else math.inf
    return Triangulated(point, parallax, front, spread)


def scene_rays(views: Sequence[View], cams: Sequence[CameraChain], tree: KinematicTree, offsets: Offsets,
               intrinsics: Mapping[int, Intrinsics], rotations: Mapping[int, np.ndarray]) -> list[Ray | None]:
    """Per view its ray (pixel views) or None (3-D views)."""
    return [view_ray(v, cams[v.camera], tree, offsets, intrinsics[v.camera], rotations[v.camera])
            if v.kind == "pixel" else None for v in views]


def camera_centre(view: View, cam: CameraChain, tree: KinematicTree, offsets: Offsets) -> np.ndarray:
    """The camera's centre (m, base frame) at the view's joint positions."""
    return se3.apply(tree.fk(cam.frame, dict(zip(cam.joints, view.q)), offsets), np.zeros(3))
