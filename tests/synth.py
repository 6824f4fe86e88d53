"""Synthetic datasets without bags: exact views from a known robot, for analysis-level tests.

Views are generated from ``truth`` offsets; noise (if any) is drawn from the very covariance the
graph uses, so Monte-Carlo spreads can be compared with posterior sigmas.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from fg_calib import se3
from fg_calib.association import Association, Landmark
from fg_calib.config import parse
from fg_calib.graph.factors import view_covariance
from fg_calib.observations import CameraChain, Dataset, Scene, View, view_point_base
from fg_calib.robot import NO_OFFSETS, KinematicTree, Offsets

ROOT = Path(__file__).resolve().parents[1]
DEMO_URDF = ROOT / "data" / "demo" / "robot.urdf"
ARM = [f"joint{i}" for i in range(1, 7)]
THESIS_PARAMETERS = [
    {"joint": "chest_camera_joint", "offset": "origin", "free": ["x", "y", "z"]},
    {"joints": ARM, "offset": "angle"},
    {"joint": "arm_camera_joint", "offset": "origin", "free": ["x", "y", "z", "roll", "pitch", "yaw"]},
]


def make_config(parameters, urdf: Path = DEMO_URDF, **sections):
    data = {
        "robot": {"urdf": str(urdf)},
        "bags": [{"path": "unused.bag"}],
        "cameras": [{"name": "chest", "frame": "chest_camera_link", "topic": "/chest"},
                    {"name": "arm", "frame": "arm_camera_link", "topic": "/arm"}],
        "parameters": parameters,
        "objects": {"surface_offset": 0.0},
        "solver": {"robust": "none"},
    }
    data.update(sections)
    return parse(data)


def looking_poses(tree: KinematicTree, n: int, rng: np.random.Generator, target=(0.35, 0.0, 0.0)):
    """Random arm poses whose wrist camera looks roughly at ``target`` from 0.2–0.8 m."""
    out = []
    while len(out) < n:
        q = {j: float(rng.uniform(-1.4, 1.4)) for j in ARM}
        t = tree.fk("arm_camera_link", q)
        d = np.asarray(target) - t[:3, 3]
        dist = np.linalg.norm(d)
        if t[2, 3] > 0.1 and 0.2 < dist < 0.8 and (t[:3, 0] @ d) / dist > 0.85:
            out.append(q)
    return out


def synth_dataset(tree: KinematicTree, cfg, scenes: list[tuple[list[dict], np.ndarray]],
                  truth: Offsets = Offsets(), rng: np.random.Generator | None = None, frames: int = 10,
                  ) -> tuple[Dataset, Association]:
    """``scenes``: (arm poses, objects (k,3) in the base frame). Every object is seen by every camera
    in every pose (no field of view), ``frames`` frames per view, noise drawn from the view covariance
    when ``rng`` is given. Joint angle offsets of ``truth`` are the real minus the reported angles."""
    cams = [CameraChain(c.name, c.frame, c.topic, tuple(j.name for j in tree.chain(c.frame) if j.movable))
            for c in cfg.cameras]
    views, scene_list, owner = [], [], []
    for s, (poses, objects) in enumerate(scenes):
        scene_list.append(Scene(s, Path(f"scene{s}.bag"), None, 0.0, 1.0))
        for c, cam in enumerate(cams):
            segs = [{}] if not cam.joints else poses
            for g, q in enumerate(segs):
                pose = tree.fk(cam.frame, q, truth)
                for k, obj in enumerate(objects):
                    owner.append((s, k))
                    z = se3.apply(se3.inverse(pose), obj)
                    if rng is not None:
                        z = rng.multivariate_normal(z, view_covariance(cfg.noise, z, frames))
                    views.append(View(s, c, g, "apple", z, frames, np.array([q[j] for j in cam.joints]), 0.0, 0.0))
    counts = Counter({cam.name: sum(1 for v in views if v.camera == i) * frames for i, cam in enumerate(cams)})
    data = Dataset(cams, scene_list, views, counts, Counter(), [])
    # the true association (what a perfect associator would find), initialised under the nominal model
    landmarks = []
    for s, k in dict.fromkeys(owner):
        members = tuple(i for i, o in enumerate(owner) if o == (s, k))
        init = np.mean([view_point_base(views[i], cams[views[i].camera], tree, NO_OFFSETS, 0.0) for i in members],
                       axis=0)
        landmarks.append(Landmark(len(landmarks), s, "apple", members, init))
    return data, Association(landmarks, Counter())


def table_objects(rng: np.random.Generator, k: int) -> np.ndarray:
    return np.column_stack([rng.uniform(0.2, 0.5, k), rng.uniform(-0.25, 0.25, k), rng.uniform(0.0, 0.08, k)])


def synth_problem(tree: KinematicTree, cfg, scenes, truth: Offsets = Offsets(), rng=None):
    from fg_calib.graph import build_problem, parameter_specs

    data, assoc = synth_dataset(tree, cfg, scenes, truth, rng)
    specs = parameter_specs(cfg, tree)
    return build_problem(cfg, tree, data, assoc, specs), specs
