"""association.method: predicted on the demo scenario with large initial errors (issue 8 item 5).

The demo's scenario with the issue's errors (chest mount 4.5 / -4 / 3.5 cm, joint offsets 0.04-0.06
rad, arm mount ~3 cm and 0.07-0.09 rad) and a second seed with errors drawn at that size (under the
nominal model that one pairs only 4 of its 47 objects right). Checked against the simulator's truth:
every object both cameras saw becomes a landmark, no landmark mixes views of two true objects, the
variance factor, the held-out accuracy against the floor (the true URDF on 6 held-out scenes of the
same truth) and every estimate within 3 σ of the truth. Also: on the committed demo the method finds
the nominal association and gives the same calibration to 1e-9.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from fg_calib import calibration_file, config, pipeline
from fg_calib.association import class_radius, cross_camera_distances
from fg_calib.cli import main
from fg_calib.observations import view_point_base
from fg_calib.robot import NO_OFFSETS, KinematicTree

ROOT = Path(__file__).resolve().parents[1]
ISSUE_TRUTH = [
    {"joint": "chest_camera_joint", "offset": "origin", "value": {"x": 0.045, "y": -0.04, "z": 0.035}},
    {"joints": ["joint1", "joint2", "joint3", "joint4", "joint5", "joint6"], "offset": "angle",
     "value": [0.04, -0.06, 0.05, -0.04, 0.06, -0.045]},
    {"joint": "arm_camera_joint", "offset": "origin",
     "value": {"x": 0.025, "y": -0.03, "z": 0.028, "roll": 0.078, "pitch": -0.07, "yaw": 0.09}},
]
MATCH = 0.03  # m: a view belongs to the true object nearest its centre under the true URDF, within this


def drawn_truth(rng: np.random.Generator) -> list[dict]:
    """Errors of the issue's size, random signs and magnitudes (as bench/association.py)."""
    def s(lo: float, hi: float) -> float:
        return float(rng.choice([-1.0, 1.0]) * rng.uniform(lo, hi))
    return [
        {"joint": "chest_camera_joint", "offset": "origin", "value": {a: s(0.035, 0.045) for a in "xyz"}},
        {"joints": ["joint1", "joint2", "joint3", "joint4", "joint5", "joint6"], "offset": "angle",
         "value": [s(0.04, 0.06) for _ in range(6)]},
        {"joint": "arm_camera_joint", "offset": "origin",
         "value": {**{a: s(0.025, 0.035) for a in "xyz"}, **{a: s(0.07, 0.09) for a in ("roll", "pitch", "yaw")}}},
    ]


def simulate(tmp: Path, name: str, seed: int, truth: list[dict], count: int) -> Path:
    sc = yaml.safe_load((ROOT / "data" / "demo" / "scenario.yaml").read_text())
    sc["robot"]["urdf"] = str(ROOT / "data" / "demo" / "robot.urdf")
    sc.update(truth=truth, seed=seed)
    sc["scenes"]["sample"]["count"] = count
    sc["output"]["dir"] = str(tmp / name)
    (tmp / f"{name}.yaml").write_text(yaml.safe_dump(sc))
    assert main(["simulate", str(tmp / f"{name}.yaml"), "--quiet"]) == 0
    return tmp / name


def load(sim: Path, association: dict) -> config.Config:
    cfg = yaml.safe_load((sim / "config.yaml").read_text())
    cfg["association"] = {**cfg.get("association", {}), **association}
    (sim / "run.yaml").write_text(yaml.safe_dump(cfg))
    return config.load(sim / "run.yaml")


def owners(sim: Path, prep: pipeline.Prepared) -> list[int | None]:
    """Per view its true object (id in its scene), None for a false positive."""
    truth = yaml.safe_load((sim / "truth.yaml").read_text())
    tree = KinematicTree.load(sim / "truth.urdf", prep.cfg.robot.base_frame)
    by_bag = {Path(s["bag"]).name: s["objects"] for s in truth["scenes"]}
    out: list[int | None] = []
    for v in prep.data.views:
        objs = by_bag[prep.data.scenes[v.scene].bag.name]
        p = view_point_base(v, prep.data.cameras[v.camera], tree, NO_OFFSETS,
                            class_radius(v.label, 0.035, prep.cfg.objects.classes))
        d = [float(np.linalg.norm(p - np.array(o["centre"]))) for o in objs]
        out.append(objs[int(np.argmin(d))]["id"] if min(d) < MATCH else None)
    return out


@pytest.mark.parametrize("seed", [2025, 13])
def test_large_initial_errors(tmp_path, seed):
    truth = ISSUE_TRUTH if seed == 2025 else drawn_truth(np.random.default_rng(seed))
    sim = simulate(tmp_path, "train", seed, truth, 11)
    run = pipeline.calibrate(pipeline.prepare(load(sim, {"method": "predicted"})))
    prep = run.prepared
    owner = owners(sim, prep)
    seen: dict[tuple[int, int], set[int]] = {}
    for v, o in zip(prep.data.views, owner):
        if o is not None:
            seen.setdefault((v.scene, o), set()).add(v.camera)
    both = {k for k, cams in seen.items() if len(cams) >= 2}
    found = set()
    for lm in prep.assoc.landmarks:
        ids = {owner[v] for v in lm.views}
        assert len(ids) == 1 and None not in ids, f"scene {lm.scene}: a landmark of views of {ids}"
        found.add((lm.scene, ids.pop()))
    assert len(found & both) >= 0.95 * len(both)
    assert run.posterior.variance_factor <= 1.5

    doc = calibration_file.document(run)
    true_params = yaml.safe_load((sim / "truth.yaml").read_text())["parameters"]
    for joint, p in doc["parameters"].items():
        t = true_params[joint]["estimate"]
        axes = [(p["estimate"], t, p["sigma"])] if p["kind"] == "angle" else \
            [(p["estimate"][a], t[a], p["sigma"][a]) for a in p["free"]]
        for est, tv, sig in axes:
            assert abs(est - tv) <= 3 * sig, f"{joint}: {est} vs truth {tv} (σ {sig})"

    held_sim = simulate(tmp_path, "held", seed + 1000, truth, 6)
    true_tree = KinematicTree.load(held_sim / "truth.urdf", prep.cfg.robot.base_frame)
    held = pipeline.prepare(load(held_sim, {}), model=true_tree)
    radius = {o["label"]: o["radius"] for s in yaml.safe_load((held_sim / "truth.yaml").read_text())["scenes"]
              for o in s["objects"]}
    (tmp_path / "calibrated.urdf").write_bytes(prep.tree.calibrated_urdf(run.offsets))
    ours = np.median(cross_camera_distances(held.data, held.assoc, KinematicTree.load(tmp_path / "calibrated.urdf"),
                                            NO_OFFSETS, radius))
    floor = np.median(cross_camera_distances(held.data, held.assoc, true_tree, NO_OFFSETS, radius))
    assert ours <= 1.1 * floor


def test_demo_keeps_the_nominal_association():
    cfg = config.load(ROOT / "configs" / "demo.yaml")
    fixed = pipeline.calibrate(pipeline.prepare(replace(cfg, association=replace(cfg.association, method="fixed"))))
    predicted = pipeline.calibrate(pipeline.prepare(replace(cfg, association=replace(cfg.association,
                                                                                     method="predicted"))))
    views = [lm.views for lm in fixed.prepared.assoc.landmarks]
    assert [lm.views for lm in predicted.prepared.assoc.landmarks] == views
    assert np.allclose(predicted.posterior.covariance, fixed.posterior.covariance, rtol=1e-9, atol=1e-15)
    for joint, delta in fixed.offsets.origin.items():
        assert np.allclose(predicted.offsets.origin[joint], delta, rtol=0, atol=1e-9)
    for joint, delta in fixed.offsets.angle.items():
        assert abs(predicted.offsets.angle[joint] - delta) <= 1e-9
    history = predicted.association
    assert history is not None and history.method == "predicted" and history.rounds == len(history.changed_per_round)
    assert history.changed_per_round[-1] == 0 and history.landmarks_per_round[-1] == len(views)
    assert not any("round" in k for k in predicted.prepared.assoc.dropped)  # a round is not a drop
    assert fixed.association is not None and fixed.association.method == "fixed" and not fixed.association.second_look
    assert calibration_file.association_block(history)["association"]["changed_per_round"][-1] == 0



def test_a_view_off_by_4_cm_is_left_out_by_name():
    cfg = config.load(ROOT / "configs" / "demo.yaml")
    prep = pipeline.prepare(replace(cfg, association=replace(cfg.association, method="predicted")))
    lm = next(lm for lm in prep.assoc.landmarks if len(lm.views) >= 4)
    k = next(v for v in lm.views if prep.data.cameras[prep.data.views[v].camera].name == "arm")
    view = prep.data.views[k]
    across = np.cross(view.z, [0.0, 0.0, 1.0])
    prep.data.views[k] = replace(view, z=view.z + 0.04 * across / np.linalg.norm(across))
    run = pipeline.calibrate(prep)
    assert all(k not in m.views for m in run.prepared.assoc.landmarks)
    assert len(run.prepared.assoc.landmarks) == len(prep.assoc.landmarks)  # its landmark keeps its other views
    named = [r for r in run.prepared.assoc.dropped
             if f"scene {view.scene}, arm camera, {view.label}, stamp {view.stamp:.3f} s" in r]
    assert named, list(run.prepared.assoc.dropped)
    assert run.posterior.variance_factor < 1.2


def test_predicted_jacobian_is_the_finite_difference_through_fk():
    """reassociate.predict's analytic chain Jacobian (one chain evaluation per still segment) equals
    central differences through tree.fk at an estimate away from zero, view by view."""
    from fg_calib import reassociate, se3
    from fg_calib.graph.factors import build_chain_model
    from fg_calib.robot import Offsets

    cfg = config.load(ROOT / "configs" / "demo.yaml")
    prep = pipeline.prepare(cfg)
    labels = sorted({v.label for v in prep.data.views})
    prior = reassociate.prior_estimate(cfg, prep.specs, labels)
    rng = np.random.default_rng(7)
    origin = {j: se3.transform(rotation=se3.rot_axis(np.array([0.6, -0.48, 0.64]), rng.uniform(0.02, 0.09)),
                               translation=rng.uniform(-0.04, 0.04, 3)) for j in prior.offsets.origin}
    angle = {j: float(rng.uniform(-0.06, 0.06)) for j in prior.offsets.angle}
    est = replace(prior, offsets=Offsets(origin, angle))
    pred = reassociate.predict(cfg, prep.data, prep.tree, est)
    assert any(a.kind == "origin" for a in est.axes) and any(a.kind == "angle" for a in est.axes)
    for i in range(0, len(prep.data.views), 7):
        v = prep.data.views[i]
        cam = prep.data.cameras[v.camera]
        q = dict(zip(cam.joints, v.q))
        pose = prep.tree.fk(cam.frame, q, est.offsets)
        local = se3.apply(se3.inverse(pose), pred.points[i])
        ref = reassociate.finite_difference_jacobian(prep.tree, cam.frame, q, est, local)
        got = pred.jacobians[i][:, [a.kind != "radius" for a in est.axes]]
        ref = ref[:, [a.kind != "radius" for a in est.axes]]
        assert np.abs(ref).max() > 0.1
        assert np.abs(got - ref).max() < 1e-6 * np.abs(ref).max(), (i, np.abs(got - ref).max())
        # the chain's own base_T_camera is tree.fk's
        model = build_chain_model(prep.tree.chain(cam.frame), q, prep.tree, *reassociate.chain_keys(est))
        chain_pose, _ = reassociate.chain_jacobian(model, est, reassociate.chain_keys(est), pred.points[i:i + 1])
        assert np.allclose(chain_pose, pose, rtol=0, atol=1e-12)
