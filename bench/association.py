"""Association under large initial errors (issue 8 item 5): the demo scenario with its truth errors
about three times the committed ones, and further seeds with errors drawn at that size.

Per case it simulates 15 scenes (11 to calibrate, 4 held out), runs the pipeline on the 11 with the
config's association settings (``--gate fixed|predicted``) and prints: the objects both cameras saw
(under the truth) and how many became landmarks, the landmarks whose views belong to more than one
true object (or to none: a false positive), the variance factor, the held-out median cross-camera
distance against the floor (the truth URDF on the same held-out views), with the true radii and with
the run's estimated ones (its own prediction, as bench/accuracy.py scores; the offsets were fitted
together with those radii), the ideal ratio (bench/accuracy.py: the truth + N(0, the reported
covariance), what the information in the 11 scenes allows on average), the worst estimate in σ of
its truth, the solves run and the views rejected. It asserts nothing.

    python bench/association.py [--seeds 2025 7 11] [--gate fixed|predicted] [--dense] [--keep DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.accuracy import Held, ideal_of  # noqa: E402
from fg_calib import calibration_file, config, pipeline  # noqa: E402
from fg_calib.association import Association, class_radius, cross_camera_distances  # noqa: E402
from fg_calib.cli import main  # noqa: E402
from fg_calib.observations import Dataset, view_point_base  # noqa: E402
from fg_calib.robot import NO_OFFSETS, KinematicTree  # noqa: E402

TRAIN, HELD = 11, 6  # scenes: the demo's 11 to calibrate; 6 held out, simulated with another seed, same truth
# the issue's errors: chest mount 4.5 / -4 / 3.5 cm; joint offsets 0.04-0.06 rad; arm mount 3 cm, 0.07-0.09 rad
ISSUE_TRUTH = [
    {"joint": "chest_camera_joint", "offset": "origin", "value": {"x": 0.045, "y": -0.04, "z": 0.035}},
    {"joints": ["joint1", "joint2", "joint3", "joint4", "joint5", "joint6"], "offset": "angle",
     "value": [0.04, -0.06, 0.05, -0.04, 0.06, -0.045]},
    {"joint": "arm_camera_joint", "offset": "origin",
     "value": {"x": 0.025, "y": -0.03, "z": 0.028, "roll": 0.078, "pitch": -0.07, "yaw": 0.09}},
]
MATCH = 0.03  # m: a view belongs to the true object nearest its truth-model centre, if within this


def drawn_truth(rng: np.random.Generator) -> list[dict]:
    """Errors of the issue's size with random signs and magnitudes."""
    def s(lo: float, hi: float) -> float:
        return float(rng.choice([-1.0, 1.0]) * rng.uniform(lo, hi))
    return [
        {"joint": "chest_camera_joint", "offset": "origin", "value": {a: s(0.035, 0.045) for a in "xyz"}},
        {"joints": ["joint1", "joint2", "joint3", "joint4", "joint5", "joint6"], "offset": "angle",
         "value": [s(0.04, 0.06) for _ in range(6)]},
        {"joint": "arm_camera_joint", "offset": "origin",
         "value": {**{a: s(0.025, 0.035) for a in "xyz"}, **{a: s(0.07, 0.09) for a in ("roll", "pitch", "yaw")}}},
    ]


DENSE: dict = {}  # --dense: more objects closer together (scenario objects: overrides)


def simulate(tmp: Path, seed: int, truth: list[dict], count: int, name: str) -> Path:
    sc = yaml.safe_load((ROOT / "data" / "demo" / "scenario.yaml").read_text())
    for key, value in DENSE.items():
        sc["objects"][key] = value
    sc["robot"]["urdf"] = str(ROOT / "data" / "demo" / "robot.urdf")
    sc["truth"] = truth
    sc["seed"] = seed
    sc["scenes"]["sample"]["count"] = count
    sc["output"]["dir"] = str(tmp / name)
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(sc))
    assert main(["simulate", str(path), "--quiet"]) == 0
    return tmp / name


def bag_config(sim: Path, name: str, association: dict) -> config.Config:
    cfg = yaml.safe_load((sim / "config.yaml").read_text())
    cfg["association"] = {**cfg.get("association", {}), **association}
    path = sim / f"{name}.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return config.load(path)


def true_objects(sim: Path, data: Dataset, cfg: config.Config) -> list[int | None]:
    """Per view its true object (scene-local id), or None (nothing true within MATCH: a false positive)."""
    truth = yaml.safe_load((sim / "truth.yaml").read_text())
    tree = KinematicTree.load(sim / "truth.urdf", cfg.robot.base_frame)
    by_bag = {Path(s["bag"]).name: s for s in truth["scenes"]}
    out: list[int | None] = []
    for v in data.views:
        objs = by_bag[data.scenes[v.scene].bag.name]["objects"]
        p = view_point_base(v, data.cameras[v.camera], tree, NO_OFFSETS,
                            class_radius(v.label, 0.035, cfg.objects.classes))
        d = [np.linalg.norm(p - np.array(o["centre"])) for o in objs]
        k = int(np.argmin(d))
        out.append(objs[k]["id"] if d[k] < MATCH else None)
    return out


def association_check(data: Dataset, assoc: Association, owner: list[int | None]) -> tuple[int, int, int]:
    """(objects both cameras saw, of them landmarks with both cameras, wrong landmarks)."""
    seen: dict[tuple[int, int], set[int]] = {}
    for v, o in zip(data.views, owner):
        if o is not None:
            seen.setdefault((v.scene, o), set()).add(v.camera)
    both = {k for k, cams in seen.items() if len(cams) >= 2}
    found, wrong = set(), 0
    for lm in assoc.landmarks:
        owners = {owner[v] for v in lm.views}
        if len(owners) != 1 or None in owners:
            wrong += 1
            continue
        o = owners.pop()
        assert o is not None
        if len({data.views[v].camera for v in lm.views}) >= 2:
            found.add((lm.scene, o))
    return len(both), len(found & both), wrong


def worst_sigma(doc: dict, truth: dict) -> tuple[float, str]:
    worst, name = 0.0, ""
    for joint, p in doc["parameters"].items():
        t = truth["parameters"][joint]["estimate"]
        if p["kind"] == "angle":
            pairs = [(joint, p["estimate"], t, p["sigma"])]
        else:
            pairs = [(f"{joint}.{a}", p["estimate"][a], t[a], p["sigma"][a]) for a in p["free"]]
        for n, est, tv, sig in pairs:
            z = abs(est - tv) / sig if sig > 0 else 0.0
            if z > worst:
                worst, name = z, n
    return worst, name


def run_case(tmp: Path, seed: int, truth: list[dict], association: dict) -> None:
    sim = simulate(tmp, seed, truth, TRAIN, f"train{seed}")
    held_sim = simulate(tmp, seed + 1000, truth, HELD, f"held{seed}")
    cfg = bag_config(sim, "train", association)
    t0 = time.perf_counter()
    solves = [0]
    prep = pipeline.prepare(cfg)
    n0 = len(prep.assoc.landmarks)
    run = pipeline.calibrate(prep, status=lambda text: solves.__setitem__(0, solves[0] + text.startswith("solving")))
    elapsed = time.perf_counter() - t0
    doc = calibration_file.document(run)
    owner = true_objects(sim, run.prepared.data, cfg)
    both, found, wrong = association_check(run.prepared.data, run.prepared.assoc, owner)
    nominal_both, nominal_found, nominal_wrong = association_check(prep.data, prep.assoc, owner)
    # held out: associated under the truth, measured under the calibrated and the true URDF
    held_cfg = bag_config(held_sim, "held", {})
    true_tree = KinematicTree.load(sim / "truth.urdf", cfg.robot.base_frame)
    held = pipeline.prepare(held_cfg, model=true_tree)
    radius = {o["label"]: o["radius"] for s in yaml.safe_load((sim / "truth.yaml").read_text())["scenes"]
              for o in s["objects"]}
    urdf = tmp / f"calibrated{seed}.urdf"
    urdf.write_bytes(run.prepared.tree.calibrated_urdf(run.offsets))
    ours = float(np.median(cross_camera_distances(held.data, held.assoc, KinematicTree.load(urdf), NO_OFFSETS, radius)))
    floor = float(np.median(cross_camera_distances(held.data, held.assoc, true_tree, NO_OFFSETS, radius)))
    own = float(np.median(cross_camera_distances(held.data, held.assoc, KinematicTree.load(urdf), NO_OFFSETS,
                                                 {**radius, **run.radii})))
    truth = yaml.safe_load((sim / "truth.yaml").read_text())
    ideal = ideal_of(doc, sim / "train.yaml", Held(held, true_tree, radius, floor), truth["parameters"])
    z, zname = worst_sigma(doc, truth)
    rejected = [k for k in doc["data"]["dropped"] if "rejected" in k or "unmatched" in k or "round" in k]
    print(f"seed {seed}: nominal association {n0} landmarks ({nominal_found}/{nominal_both} objects, "
          f"{nominal_wrong} wrong) -> final {len(run.prepared.assoc.landmarks)} landmarks: {found}/{both} objects "
          f"({100 * found / max(both, 1):.0f} %), {wrong} wrong; variance factor {run.posterior.variance_factor:.2f}; "
          f"held-out {ours * 1000:.2f} mm vs floor {floor * 1000:.2f} mm ({ours / floor:.3f}x; with the estimated "
          f"radii {own / floor:.3f}x; ideal {ideal:.3f}x); worst estimate "
          f"{z:.1f} σ ({zname}); {solves[0]} solves, {elapsed:.1f} s; {len(rejected)} views rejected/unmatched")
    for r in rejected:
        print(f"    {r}")


def cli() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="*", default=[2025, 7, 11])
    ap.add_argument("--gate", choices=["fixed", "predicted"], default="predicted")
    ap.add_argument("--keep", type=Path, default=None)
    ap.add_argument("--dense", action="store_true", help="5-7 apples per scene at least 8 cm apart (demo: 3-5, 12 cm)")
    args = ap.parse_args()
    if args.dense:
        DENSE.update(min_separation=0.08, classes={"apple": {"radius": 0.035, "count": [5, 7]},
                                                   "orange": {"radius": 0.04, "count": [0, 1]}})
    association = {} if args.gate == "fixed" else {"method": "predicted"}
    with tempfile.TemporaryDirectory() as t:
        tmp = args.keep or Path(t)
        tmp.mkdir(parents=True, exist_ok=True)
        for seed in args.seeds:
            truth = ISSUE_TRUTH if seed == 2025 else drawn_truth(np.random.default_rng(seed))
            run_case(tmp, seed, truth, association)


if __name__ == "__main__":
    cli()
