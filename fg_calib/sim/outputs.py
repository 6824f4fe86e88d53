"""The outputs: truth.yaml, config.yaml and the URDFs, and :func:`simulate`, which writes them with the bags."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fg_calib import export, se3
from fg_calib.bags import BagError, BagWriter
from fg_calib.config import AXES, ConfigError, NoiseConfig
from fg_calib.config import load as load_config
from fg_calib.errors import OutputError, SchemaError
from fg_calib.sim.model import Model, build_model, marker_pose
from fg_calib.sim.plan import Object, Progress, Scene, plan_scenes, schedule
from fg_calib.sim.render import Counts, render_scenes
from fg_calib.sim.scenario import CameraSpec, MarkerSpec, Scenario, SceneSpec, SimError, StereoSpec, load_scenario


@dataclass(frozen=True)
class SimResult:
    out: Path
    config: Path
    truth: Path
    bags: tuple[Path, ...]
    scenes: int
    poses: int
    objects: int  # physical objects over all scenes
    detections: dict[str, int]  # camera name -> detected objects written (false positives included)
    false_positives: dict[str, int]
    messages: int
    size: int  # bytes of the whole output folder

    @property
    def summary(self) -> str:
        dets = ", ".join(f"{k} {v}" for k, v in self.detections.items())
        return (f"{self.scenes} scenes, {self.poses} arm poses, {self.objects} objects, {len(self.bags)} bag(s); "
                f"detections {dets}; {self.messages} messages, {self.size / 1e6:.2f} MB")


def _bag_name(sc: Scenario, scene: Scene | None) -> str:
    stem = "all" if scene is None else f"scene_{scene.index:03d}"
    return f"scenes/{stem}.bag" if sc.output.storage == "ros1" else f"scenes/{stem}"


def _truth_yaml(sc: Scenario, model: Model, scenes: list[Scene], bag_of: list[str]) -> dict[str, Any]:
    pairs: list[tuple[str, str]] = [(j, p.offset) for p in sc.calibrate for j in p.joints]
    calibrated = set(pairs)
    pairs += [key for key in model.truth_values if key not in calibrated]
    kinds: dict[str, set[str]] = {}
    for j, kind in pairs:
        kinds.setdefault(j, set()).add(kind)
    params: dict[str, dict[str, Any]] = {}
    for j, kind in pairs:
        key = f"{j}.angle" if kind == "angle" and len(kinds[j]) == 2 else j
        default: Any = dict.fromkeys(AXES, 0.0) if kind == "origin" else 0.0
        params[key] = {"kind": kind, "estimate": model.truth_values.get((j, kind), default)}
    uncalibrated = [f"{j}.angle" if k == "angle" and len(kinds[j]) == 2 else j
                    for j, k in pairs if (j, k) not in calibrated]
    for m in sc.markers:  # an attached marker's estimated axes: an origin offset of its joint <name>_joint
        if m.kind == "attached" and m.free:
            params[f"{m.name}_joint"] = {"kind": "origin", "estimate": {a: float(getattr(m.truth, a, 0.0))
                                                                        for a in AXES}}
    st = sc.noise.stereo
    return {
        "scenario": sc.source.name if sc.source else None,
        "seed": sc.seed,
        "base_frame": model.tree.base_frame,
        "noise": {**_noise_block(st, sc.noise.view_sigma, sc.noise.static_share), "joint_sigma": sc.noise.joint_sigma,
                  **({"joint_step": sc.noise.joint_step} if sc.noise.joint_step else {}),
                  **({"cameras": {c.name: _noise_block(*sc.camera_noise(i), sc.camera_static_share(i))
                                  for i, c in enumerate(sc.cameras)}}
                     if any(c.noise is not None for c in sc.cameras) else {})},
        "detector": {"surface": sc.detector.surface, "drop": sc.detector.drop,
                     "label_flip": sc.detector.label_flip, "false_positive": sc.detector.false_positive},
        "parameters": params,
        "uncalibrated": uncalibrated,  # true errors the calibration's parameters cannot represent
        **({"markers": [_marker_truth(m) for m in sc.markers]} if sc.markers else {}),
        "scenes": [
            {
                "index": s.index,
                "bag": bag_of[i],
                "group": s.group,
                "start": s.start,
                "end": s.end,
                "objects": [{"id": k, "label": o.label, "radius": o.radius,
                             "centre": [float(x) for x in o.centre]} for k, o in enumerate(s.objects)],
                "poses": [{"start": a, "end": b, "joints": {j: float(v) for j, v in q.items()}}
                          for (a, b), q in zip(s.holds, s.poses)],
            }
            for i, s in enumerate(scenes)
        ],
    }


def _pose_block(t: np.ndarray) -> dict[str, list[float]]:
    xyz, rpy = se3.matrix_to_xyz_rpy(t)
    return {"xyz": [float(v) for v in xyz], "rpy": [float(v) for v in rpy]}


def _marker_truth(m: MarkerSpec) -> dict[str, Any]:
    """truth.yaml's record of a marker: its true and nominal pose (link_T_target, or base_T_target when
    fixed) and its points (target frame, m)."""
    return {"name": m.name, "kind": m.kind, **({"link": m.link} if m.link else {}),
            "pose": _pose_block(marker_pose(m)), "nominal": _pose_block(marker_pose(m, true=False)),
            "points": [{"label": pt.label, "xyz": [float(v) for v in pt.xyz]} for pt in m.labelled_points]}


def _landmark(m: MarkerSpec) -> dict[str, Any]:
    """The generated config's ``landmarks:`` entry of a marker."""
    entry: dict[str, Any] = {"name": m.name, "kind": m.kind, **({"link": m.link} if m.link else {})}
    if m.points:
        entry["points"] = [{"label": pt.label, "xyz": [float(v) for v in pt.xyz]} for pt in m.points]
    else:
        entry["labels"] = [m.name]
    if m.kind == "fixed" and not m.known:  # the data place it: no pose, every axis free
        entry["free"] = list(AXES) if len(m.points) >= 3 else ["x", "y", "z"]
        return entry
    entry["xyz"], entry["rpy"] = [float(v) for v in m.xyz], [float(v) for v in m.rpy]
    if m.free:
        entry["free"] = [a for a in AXES if a in m.free]
    return entry


def _noise_block(st: StereoSpec, view_sigma: float, share: float) -> dict[str, Any]:
    """truth.yaml's record of simulated stereo and view noise (the static share only when there is one,
    so that older scenarios keep their files)."""
    return {"stereo": {"sigma_lateral": st.sigma_lateral, "range_a": st.range_a, "range_b": st.range_b},
            "view_sigma": view_sigma, **({"static_share": share} if share else {})}


def _config_noise(st: StereoSpec, view_sigma: float, share: float) -> dict[str, float]:
    """The calibration config's noise keys for simulated stereo noise; noise-free data gets a tiny sigma,
    which keeps the solver's weights finite. The static share is written only when there is one and the
    config knows the key (``noise.static_share``)."""
    floor = 1e-4
    known = share > 0 and "static_share" in NoiseConfig.__dataclass_fields__
    return {"sigma_lateral": st.sigma_lateral or floor, "range_a": st.range_a or floor, "range_b": st.range_b,
            "view_sigma": view_sigma, **({"static_share": share} if known else {})}


def _class_ids(sc: Scenario) -> dict[str, int]:
    """ROS1 vision_msgs (noetic) carry a numeric class id per hypothesis: every label the detector can
    report, numbered; {} where the messages carry the label itself (a monocular camera writes vision_msgs)."""
    if sc.output.storage != "ros1" or (sc.output.detection_msg != "vision_msgs"
                                       and all(c.monocular is None for c in sc.cameras)):
        return {}
    labels = [*sc.objects.classes, *sc.detector.distractors, *(p.label for p in sc.detector.phantoms if p.label),
              *(pt.label for m in sc.markers for pt in m.labelled_points)]
    return {label: i for i, label in enumerate(dict.fromkeys(labels))}


def _config_yaml(sc: Scenario, model: Model, scenes: list[Scene]) -> dict[str, Any]:
    gap = sc.output.scene_gap
    if sc.output.bags == "single":
        bags = [{"path": _bag_name(sc, None), "scene_gap": gap}]
    elif any(s.group is not None for s in scenes):
        bags = [{"path": _bag_name(sc, s), **({"group": s.group} if s.group is not None else {}),
                 "scene_gap": gap} for s in scenes]
    else:
        bags = [{"path": "scenes/scene_*" + (".bag" if sc.output.storage == "ros1" else ""), "scene_gap": gap}]
    classes = sc.objects.classes
    surface: float | str
    if not sc.detector.surface or all(c.monocular is not None for c in sc.cameras):  # 2-D: the projected centre
        surface = 0.0
    elif len(classes) == 1:
        surface = next(iter(classes.values())).radius
    else:
        surface = "estimate"
    params = []
    for p in sc.calibrate:
        entry: dict[str, Any] = {"joint": p.joints[0]} if len(p.joints) == 1 else {"joints": list(p.joints)}
        entry["offset"] = p.offset
        if p.offset == "origin":
            entry["free"] = list(p.free)
        params.append(entry)
    st = sc.noise.stereo
    ids = _class_ids(sc)
    return {
        "robot": {"urdf": "nominal.urdf", "base_frame": model.tree.base_frame},
        "bags": bags,
        "kinematics": {"source": "joint_states", "topic": sc.joint_topic},
        "cameras": [{"name": c.name, "frame": c.frame, "topic": c.topic,
                     **({"noise": _config_noise(*sc.camera_noise(i), sc.camera_static_share(i))}
                        if c.noise is not None and c.monocular is None else {}),
                     **({"labels": {i: label for label, i in ids.items()}}
                        if ids and (c.monocular is not None or sc.output.detection_msg == "vision_msgs") else {}),
                     **_monocular_config(c)}
                    for i, c in enumerate(sc.cameras)],
        "association": {"labels": "strict"},
        "objects": {"surface_offset": surface, "classes": {k: {"radius": v.radius} for k, v in classes.items()}},
        "parameters": params,
        **({"landmarks": [_landmark(m) for m in sc.markers]} if sc.markers else {}),
        "noise": {"model": "stereo", **_config_noise(st, sc.noise.view_sigma, sc.noise.static_share)},
        "solver": {"method": "levenberg_marquardt", "robust": "huber", "max_iterations": 100},
        "output": {"dir": "out"},
    }


def _monocular_config(cam: CameraSpec) -> dict[str, Any]:
    """A monocular camera's config keys: a pixel observation, its CameraInfo topic and frame convention (the
    scenario's ``forward``: z an optical frame, x a REP 103 body frame), its pixel noise (a noise-free
    simulation gets a tiny sigma, which keeps the solver's weights finite)."""
    m = cam.monocular
    if m is None:
        return {}
    return {"observation": "pixel", "intrinsics": {"camera_info": cam.camera_info_topic, "optical": cam.forward == "z"},
            "noise": {"pixel_sigma": m.pixel_sigma or 0.01, "pixel_view_sigma": m.pixel_view_sigma}}


def _dump(path: Path, data: Any, comment: str) -> None:
    text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=110, allow_unicode=True)
    path.write_text("".join(f"# {line}\n" for line in comment.splitlines()) + text, encoding="utf-8")


def _check_out(out: Path, source: Path) -> None:
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise SimError.in_file(source, f"output folder {out} already exists and is not empty: choose another "
                                       "--out (or output.dir in the scenario) or delete it; outputs are never "
                                       "overwritten")


def _scene_progress(progress: Progress | None, base: int, total: int, batch: int) -> Callable[[int, int], None] | None:
    """render_scenes' per-scene callback for a bag of ``batch`` scenes: a single bag holds every scene, so
    count them as they are rendered, not only when the bag is done."""
    if progress is None or batch == 1:
        return None
    return lambda k, _n: progress("write", base + k, total)


def _write_bags(sc: Scenario, model: Model, scenes: list[Scene], tmp: Path, progress: Progress | None,
                status: Callable[[str], None] | None = None) -> tuple[list[str], list[str], Counts]:
    """Render the scenes into ``tmp``'s bags: (bag names, bag of each scene, what was written);
    ``progress('write', scenes done, scenes)`` per scene."""
    counts = Counts({c.name: 0 for c in sc.cameras}, {c.name: 0 for c in sc.cameras})
    batches = [[x] for x in scenes] if sc.output.bags == "per_scene" else [scenes]
    bags: list[str] = []
    bag_of: list[str] = []
    done = 0
    for batch in batches:
        name = _bag_name(sc, batch[0] if sc.output.bags == "per_scene" else None)
        bags.append(name)
        bag_of += [name] * len(batch)
        if status is not None:
            status(f"rendering {name}")
        with BagWriter(tmp / name, sc.output.storage, sc.output.detection_msg,
                       sc.output.thesis_package, sc.output.header, class_ids=_class_ids(sc)) as writer:
            render_scenes(sc, model, batch, writer, counts, _scene_progress(progress, done, len(scenes), len(batch)))
        done += len(batch)
        if progress is not None:
            progress("write", done, len(scenes))
    return bags, bag_of, counts


def _write_truth_and_config(sc: Scenario, model: Model, scenes: list[Scene], bag_of: list[str], tmp: Path,
                            scenario_path: Path) -> None:
    """nominal.urdf, truth.urdf, truth.yaml and config.yaml into ``tmp``; the config is loaded back as a check."""
    assert model.tree.source is not None
    (tmp / "nominal.urdf").write_bytes(model.tree.source)  # the scenario's URDF (+ camera mounts)
    (tmp / "truth.urdf").write_bytes(model.tree.calibrated_urdf(
        model.truth, comment=" fg_calib simulate: the REAL robot of this dataset = the nominal URDF with the "
                             "true offsets of truth.yaml (angle offsets baked into the origins); drive it "
                             "with the reported /joint_states "))
    src = scenario_path.name
    _dump(tmp / "truth.yaml", _truth_yaml(sc, model, scenes, bag_of),
          f"Ground truth written by `fgcalib simulate {src}` (seed {sc.seed}).\n"
          "parameters: the real robot's errors vs nominal.urdf, in the calibration's parameterisation\n"
          "(origin: origin <- origin * Pose3(x, y, z, rpy); angle: real angle = reported + estimate).\n"
          "scenes: object centres in the base frame (m); poses: the TRUE arm configuration of each hold.")
    _dump(tmp / "config.yaml", _config_yaml(sc, model, scenes),
          f"Calibration config written by `fgcalib simulate {src}` (seed {sc.seed}); truth in truth.yaml.\n"
          "Run: fgcalib run config.yaml")
    try:
        load_config(tmp / "config.yaml")
    except ConfigError as err:  # cannot happen for a checked scenario; keep the message clear anyway
        raise SimError.in_file(scenario_path, f"calibrate: the generated config.yaml is invalid: {err}") from None


def _layouts(sc: Scenario, path: Path, objects: Sequence[Sequence[tuple[str, Sequence[float]]]],
             poses: int) -> list[list[Object]]:
    """--poses' object placements as the scenes' layouts (a class's radius from the scenario)."""
    if len(objects) != poses:
        raise SimError.in_file(path, f"--poses: {len(objects)} object layouts for {poses} poses: give one per pose "
                                     "(or none)")
    out = []
    for i, layout in enumerate(objects):
        row = []
        for k, (label, centre) in enumerate(layout):
            cls = sc.objects.classes.get(label)
            if cls is None:
                raise SimError.in_file(path, f"--poses: poses[{i}].objects[{k}]: class {label!r} is not one of the "
                                             f"scenario's objects.classes ({', '.join(sc.objects.classes)})")
            c = np.asarray(centre, dtype=float)
            if c.shape != (3,) or not np.isfinite(c).all():
                raise SimError.in_file(path, f"--poses: poses[{i}].objects[{k}].xyz: expected 3 finite numbers (m)")
            row.append(Object(label, cls.radius, c))
        out.append(row)
    return out


def simulate(scenario_path: Path, out: Path | None = None, progress: Progress | None = None,
             status: Callable[[str], None] | None = None,
             poses: Sequence[Mapping[str, float]] | None = None,
             objects: Sequence[Sequence[tuple[str, Sequence[float]]]] | None = None) -> SimResult:
    """Write bags, ground truth and a calibration config for a scenario into a new folder (atomically).

    ``out`` defaults to the scenario's ``output.dir``. ``progress(stage, done, total)`` is called with
    stage 'plan' and then 'write', once per scene. Raises SimError for a bad scenario or an existing
    non-empty output folder; on any failure nothing is left behind. ``status(text)`` names the other steps.
    ``poses`` (e.g. a plan.yaml's, ``fgcalib simulate --poses``) replace the scenario's scenes: one scene
    per pose, in order, each with its own object layout (group 'plan'). ``objects`` (with ``poses``, one
    list per pose of (class label, base-frame centre in m): a plan's ``--objects`` placements) replace
    those random layouts.
    """
    scenario_path = Path(scenario_path)
    sc = load_scenario(scenario_path)
    if poses is not None:
        if not poses:
            raise SimError.in_file(scenario_path, "--poses: the pose list is empty")
        plan_scenes_spec = tuple(SceneSpec((dict(q),), "plan") for q in poses)
        sc = replace(sc, scenes=replace(sc.scenes, explicit=plan_scenes_spec, sample=None))
    layouts = None
    if objects is not None:
        layouts = _layouts(sc, scenario_path, objects, 0 if poses is None else len(poses))
    out = Path(out) if out is not None else sc.output.dir
    _check_out(out, scenario_path)
    say = status or (lambda _text: None)
    rng = np.random.default_rng(sc.seed)
    try:
        say("building the true robot")
        model = build_model(sc, rng)
        scenes = plan_scenes(sc, model, rng, progress, layouts)
    except SchemaError as err:
        raise SimError.in_file(scenario_path, err) from None
    schedule(sc, scenes)

    try:
        # staging beside, manifest, rename (export.atomic_dir); a dataset folder is never replaced
        with export.atomic_dir(out, "simulate", replace=False) as tmp:
            bags, bag_of, counts = _write_bags(sc, model, scenes, tmp, progress, status)
            say("writing truth.yaml, config.yaml and the URDFs")
            _write_truth_and_config(sc, model, scenes, bag_of, tmp, scenario_path)
    except BagError as err:
        raise SimError.in_file(scenario_path, f"writing the bags failed: {err}") from None
    except OutputError as err:
        raise SimError.in_file(scenario_path, f"{err}: choose another --out (or output.dir in the scenario)") from err
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    return SimResult(out, out / "config.yaml", out / "truth.yaml", tuple(out / b for b in bags), len(scenes),
                     sum(len(x.poses) for x in scenes), sum(len(x.objects) for x in scenes),
                     counts.detections, counts.false_positives, counts.messages, size)
