"""Plain-file datasets: rigs without ROS (docs/config.md, "Plain-file datasets").

The second back end of the bags layer's reader: a YAML or CSV file of samples -- a stamp or a sample id,
joint positions, and per sensor the observations (3-D points, image points, 6-DOF poses) with labels -- or a foreign
measurement file read through a mapping in the config (``format: measurements``, e.g.
industrial_calibration's ``measurements.yaml``). It yields the records a bag yields
(:class:`JointState`, :class:`DetectionArray`, :class:`PixelDetectionArray`, :class:`PoseDetectionArray`), in
stamp order, so the
stages after reading do not know where the data came from.

Every sample is one still pose of the robot (a plain file lists measurements, not a stream): its joint
record and its observations share its stamp. Bad input -- a missing key, a non-finite number, a pose
whose quaternion is off unit norm by more than ``QUATERNION_NORM_TOLERANCE``, a joint the robot does not
have, a list of positions of the wrong length -- raises BagError naming the file and the entry.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from fg_calib.bags.records import (
    BagError,
    BagInfo,
    DetectionArray,
    JointState,
    PixelDetectionArray,
    PoseDetectionArray,
    Record,
    TopicInfo,
    pose_matrix,
)
from fg_calib.config import MeasurementMapping, read_yaml

PLAIN_SUFFIXES = (".yaml", ".yml", ".csv")
PlainFormat = Literal["samples", "measurements"]
POSE_KEYS = ("x", "y", "z", "qw", "qx", "qy", "qz")
POINT_KEYS = ("x", "y", "z")
PIXEL_KEYS = ("u", "v")
POSE_TYPE = "fg_calib/plain/pose"  # the "message type" bag_info lists for a plain file's topics
POINT_TYPE = "fg_calib/plain/point"
PIXEL_TYPE = "fg_calib/plain/pixel"
_PROGRESS_EVERY = 1000
_FIX = "fix the file (docs/config.md, \"Plain-file datasets\")"


@dataclass(frozen=True)
class PlainLayout:
    """How to read a plain file: fg_calib's own sample format, or a foreign one through ``mapping``."""

    format: PlainFormat
    mapping: MeasurementMapping | None = None


def layout_of(path: Path, fmt: str = "auto", mapping: MeasurementMapping | None = None) -> PlainLayout | None:
    """The plain layout of a config's bag entry (``bags[].format``), None for a ROS bag."""
    if fmt == "measurements":
        return PlainLayout("measurements", mapping)
    if fmt == "samples" or (fmt == "auto" and Path(path).suffix.lower() in PLAIN_SUFFIXES):
        return PlainLayout("samples")
    return None


@dataclass(frozen=True)
class Observation:
    topic: str
    label: str
    kind: Literal["pose", "point", "pixel"]
    value: np.ndarray  # pose: 4x4 camera_T_target; point: (3,) m; pixel: (2,) px (u right, v down)
    frame: str | None
    score: float = 1.0


@dataclass
class Sample:
    stamp: float  # s
    entry: str  # how messages name it: "entry '1593701755'", "samples[3]", "line 7"
    joints: dict[str, float] = field(default_factory=dict)
    observations: list[Observation] = field(default_factory=list)


class _Where:
    """Builds the one-line BagError of an entry."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def error(self, entry: str, problem: str, fix: str = _FIX) -> BagError:
        return BagError(f"{self.path}: {entry}: {problem}; {fix}", file=self.path)


def _number(where: _Where, entry: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise where.error(entry, f"{key} is {value!r}, not a number")
    out = float(value)
    if not math.isfinite(out):
        raise where.error(entry, f"{key} is {value!r}, not a finite number")
    return out


def _pose(where: _Where, entry: str, key: str, raw: Any) -> np.ndarray:
    if not isinstance(raw, Mapping):
        raise where.error(entry, f"{key} is {raw!r}, not a mapping of {', '.join(POSE_KEYS)}")
    missing = [k for k in POSE_KEYS if k not in raw]
    if missing:
        raise where.error(entry, f"{key} lacks {', '.join(missing)} (a pose has {', '.join(POSE_KEYS)})")
    extra = sorted(str(k) for k in raw if k not in POSE_KEYS)
    if extra:
        raise where.error(entry, f"{key} has unknown keys {', '.join(extra)} (a pose has {', '.join(POSE_KEYS)})")
    values = [_number(where, entry, f"{key}.{k}", raw[k]) for k in POSE_KEYS]
    try:
        return pose_matrix(values[:3], values[3:])
    except ValueError as err:
        raise where.error(entry, f"{key}: {err}", "normalise the quaternion where the file is written, or "
                                                  "drop the entry") from None


def _point(where: _Where, entry: str, key: str, raw: Any) -> np.ndarray:
    if isinstance(raw, Mapping):
        missing = [k for k in POINT_KEYS if k not in raw]
        if missing or len(raw) != 3:
            raise where.error(entry, f"{key} is {dict(raw)!r}, expected {{x, y, z}} (m)")
        raw = [raw[k] for k in POINT_KEYS]
    if not isinstance(raw, list) or len(raw) != 3:
        raise where.error(entry, f"{key} is {raw!r}, expected [x, y, z] or {{x, y, z}} (m)")
    return np.array([_number(where, entry, f"{key}[{i}]", v) for i, v in enumerate(raw)], dtype=np.float64)


def _pixel(where: _Where, entry: str, key: str, raw: Any) -> np.ndarray:
    if isinstance(raw, Mapping):
        if set(raw) != set(PIXEL_KEYS):
            raise where.error(entry, f"{key} is {dict(raw)!r}, expected {{u, v}} (px)")
        raw = [raw[k] for k in PIXEL_KEYS]
    if not isinstance(raw, list) or len(raw) != 2:
        raise where.error(entry, f"{key} is {raw!r}, expected [u, v] or {{u, v}} (px)")
    return np.array([_number(where, entry, f"{key}[{i}]", v) for i, v in enumerate(raw)], dtype=np.float64)


def _joint_value(where: _Where, entry: str, name: str, value: Any, known: Collection[str] | None) -> float:
    if known is not None and name not in known:
        raise where.error(entry, f"joint {name!r} is not a joint of the robot",
                          "fix the joint name (the URDF's) or the mapping's joints")
    return _number(where, entry, f"joint {name!r}", value)


# -- fg_calib's own sample files ------------------------------------------------------------------

_SAMPLE_KEYS = ("stamp", "id", "joints", "observations")
_OBSERVATION_KEYS = ("topic", "label", "pose", "point", "pixel", "frame", "score")
_VALUE_KEYS = ("pose", "point", "pixel")


def _yaml_samples(where: _Where, doc: Any, known: Collection[str] | None) -> list[Sample]:
    if not isinstance(doc, Mapping) or set(doc) != {"samples"} or not isinstance(doc["samples"], list):
        raise where.error("the file", "expected one key 'samples' holding a list of samples")
    out: list[Sample] = []
    for i, raw in enumerate(doc["samples"]):
        entry = f"samples[{i}]"
        if not isinstance(raw, Mapping):
            raise where.error(entry, f"expected a mapping of {', '.join(_SAMPLE_KEYS)}")
        unknown = sorted(str(k) for k in raw if k not in _SAMPLE_KEYS)
        if unknown:
            raise where.error(entry, f"unknown key {unknown[0]!r} (a sample has {', '.join(_SAMPLE_KEYS)})")
        if ("stamp" in raw) == ("id" in raw):
            raise where.error(entry, "give exactly one of 'stamp' (s) or 'id'")
        stamp = _number(where, entry, "stamp", raw["stamp"]) if "stamp" in raw else float(i)
        if "id" in raw:
            entry = f"samples[{i}] (id {raw['id']!r})"
        joints = raw.get("joints", {})
        if not isinstance(joints, Mapping):
            raise where.error(entry, f"joints is {joints!r}, not a mapping of joint name -> position")
        sample = Sample(stamp, entry, {str(k): _joint_value(where, entry, str(k), v, known) for k, v in joints.items()})
        observations = raw.get("observations", [])
        if not isinstance(observations, list):
            raise where.error(entry, "observations is not a list")
        for k, obs in enumerate(observations):
            sample.observations.append(_yaml_observation(where, f"{entry}.observations[{k}]", obs))
        out.append(sample)
    return out


def _text(where: _Where, entry: str, key: str, raw: Mapping[str, Any], required: bool = True) -> str | None:
    if key not in raw:
        if required:
            raise where.error(entry, f"key {key!r} is missing")
        return None
    value = raw[key]
    if not isinstance(value, (str, int)) or isinstance(value, bool):
        raise where.error(entry, f"{key} is {value!r}, not a string")
    return str(value)


def _yaml_observation(where: _Where, entry: str, raw: Any) -> Observation:
    if not isinstance(raw, Mapping):
        raise where.error(entry, "expected a mapping {topic, label, pose | point | pixel}")
    unknown = sorted(str(k) for k in raw if k not in _OBSERVATION_KEYS)
    if unknown:
        raise where.error(entry, f"unknown key {unknown[0]!r} (an observation has {', '.join(_OBSERVATION_KEYS)})")
    if sum(k in raw for k in _VALUE_KEYS) != 1:
        raise where.error(entry, "give exactly one of 'pose' {x, y, z, qw, qx, qy, qz}, 'point' [x, y, z] or "
                                 "'pixel' [u, v]")
    topic, label = _text(where, entry, "topic", raw), _text(where, entry, "label", raw)
    assert topic is not None and label is not None
    score = _number(where, entry, "score", raw["score"]) if "score" in raw else 1.0
    frame = _text(where, entry, "frame", raw, required=False)
    if "pose" in raw:
        return Observation(topic, label, "pose", _pose(where, entry, "pose", raw["pose"]), frame, score)
    if "pixel" in raw:
        return Observation(topic, label, "pixel", _pixel(where, entry, "pixel", raw["pixel"]), frame, score)
    return Observation(topic, label, "point", _point(where, entry, "point", raw["point"]), frame, score)


_CSV_FIXED = ("stamp", "id", "topic", "label", "frame", "score", *POSE_KEYS, *PIXEL_KEYS)


def _csv_samples(where: _Where, path: Path, known: Collection[str] | None) -> list[Sample]:
    try:
        with path.open(newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise BagError(f"{path}: cannot read it as a CSV file ({err})", file=path) from err
    if not rows:
        raise where.error("the file", "it is empty (expected a header line)")
    header = [h.strip() for h in rows[0]]
    if ("stamp" in header) == ("id" in header):
        raise where.error("line 1", "the header needs exactly one of the columns 'stamp' (s) or 'id'")
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise where.error("line 1", f"column {dup[0]!r} appears twice")
    col = {h: i for i, h in enumerate(header)}
    joints = [h for h in header if h not in _CSV_FIXED]
    by_key: dict[str, Sample] = {}
    for n, row in enumerate(rows[1:], start=2):
        if not any(c.strip() for c in row):
            continue
        entry = f"line {n}"
        if len(row) != len(header):
            raise where.error(entry, f"{len(row)} columns, the header has {len(header)}")
        cell = {h: row[i].strip() for h, i in col.items()}
        key = cell.get("stamp") or cell.get("id") or ""
        if not key:
            raise where.error(entry, f"no {'stamp' if 'stamp' in col else 'id'}")
        sample = by_key.get(key)
        if sample is None:
            stamp = _csv_number(where, entry, "stamp", key) if "stamp" in col else float(len(by_key))
            sample = by_key[key] = Sample(stamp, entry if "stamp" in col else f"{entry} (id {key!r})")
        for j in joints:
            if cell[j]:
                value = _joint_value(where, entry, j, _csv_number(where, entry, f"joint {j!r}", cell[j]), known)
                if j in sample.joints and sample.joints[j] != value:
                    raise where.error(entry, f"joint {j!r} is {value!r} here but {sample.joints[j]!r} in an "
                                             "earlier line of the same sample")
                sample.joints[j] = value
        if cell.get("topic"):
            sample.observations.append(_csv_observation(where, entry, cell))
    return list(by_key.values())


def _csv_number(where: _Where, entry: str, key: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise where.error(entry, f"{key} is {text!r}, not a number") from None
    return _number(where, entry, key, value)


def _csv_observation(where: _Where, entry: str, cell: Mapping[str, str]) -> Observation:
    if not cell.get("label"):
        raise where.error(entry, "an observation needs a label")
    given = {k: cell[k] for k in POSE_KEYS if cell.get(k)}
    score = _csv_number(where, entry, "score", cell["score"]) if cell.get("score") else 1.0
    frame = cell.get("frame") or None
    quat = [k for k in POSE_KEYS[3:] if k in given]
    uv = {k: cell[k] for k in PIXEL_KEYS if cell.get(k)}
    if uv:  # an image point: u, v and no 3-D column
        if given:
            raise where.error(entry, f"both u, v (a pixel) and {', '.join(given)} (a point or pose) are given")
        numbers = {k: _csv_number(where, entry, k, v) for k, v in uv.items()}
        return Observation(cell["topic"], cell["label"], "pixel", _pixel(where, entry, "the pixel", numbers), frame,
                           score)
    numbers = {k: _csv_number(where, entry, k, v) for k, v in given.items()}
    if quat:
        return Observation(cell["topic"], cell["label"], "pose", _pose(where, entry, "the pose", numbers), frame, score)
    return Observation(cell["topic"], cell["label"], "point", _point(where, entry, "the point", numbers), frame, score)


# -- foreign measurement files (format: measurements) ---------------------------------------------

def _measurement_samples(where: _Where, doc: Any, mapping: MeasurementMapping,
                         known: Collection[str] | None) -> list[Sample]:
    if not isinstance(doc, Mapping) or not doc:
        raise where.error("the file", "expected a mapping of entries (key: {joint lists, observations})")
    out: list[Sample] = []
    for i, (key, raw) in enumerate(doc.items()):
        entry = f"entry {str(key)!r}"
        if not isinstance(raw, Mapping):
            raise where.error(entry, "expected a mapping of the keys the config's mapping names")
        if mapping.keys == "stamp":
            try:
                stamp = float(key)
            except (TypeError, ValueError):
                raise where.error(entry, "the key is not a time in s", "use mapping.keys: id for sample ids") from None
            stamp = _number(where, entry, "the key", stamp)
        else:
            stamp = float(i)
        sample = Sample(stamp, entry)
        for list_key, names in mapping.joints.items():
            if list_key not in raw:
                raise where.error(entry, f"key {list_key!r} (joint positions) is missing")
            values = raw[list_key]
            if not isinstance(values, list) or len(values) != len(names):
                count = len(values) if isinstance(values, list) else "no list"
                raise where.error(entry, f"{list_key} has {count} positions, the mapping names {len(names)} joints "
                                         f"({', '.join(names) or 'none'})", "fix the mapping's joints")
            for name, value in zip(names, values):
                sample.joints[name] = _joint_value(where, entry, name, value, known)
        for obs in mapping.observations:
            if obs.key not in raw:
                raise where.error(entry, f"key {obs.key!r} ({obs.kind}) is missing")
            value = (_pose if obs.kind == "pose" else _point)(where, entry, obs.key, raw[obs.key])
            sample.observations.append(Observation(obs.topic, obs.label, obs.kind, value, obs.frame))
        out.append(sample)
    return out


# -- reading ---------------------------------------------------------------------------------------

def load_samples(path: Path, layout: PlainLayout, known_joints: Collection[str] | None = None) -> list[Sample]:
    """The samples of a plain file, in stamp order; BagError naming the file and entry for bad input."""
    path = Path(path)
    where = _Where(path)
    if not path.is_file():
        raise BagError(f"dataset {path}: no such file; check the bag path in the config (paths are relative "
                       "to the config file)", file=path)
    if layout.format == "samples" and path.suffix.lower() == ".csv":
        samples = _csv_samples(where, path, known_joints)
    else:
        doc = read_yaml(path, BagError, "dataset")
        if layout.format == "samples":
            samples = _yaml_samples(where, doc, known_joints)
        else:
            if layout.mapping is None:
                raise BagError(f"{path}: format measurements needs a mapping in the config's bag entry "
                               "(bags[].mapping)", file=path)
            samples = _measurement_samples(where, doc, layout.mapping, known_joints)
    seen: dict[float, str] = {}
    for s in samples:
        if s.stamp in seen:
            raise where.error(s.entry, f"its stamp {s.stamp!r} s is also {seen[s.stamp]}'s",
                              "give every sample its own stamp")
        seen[s.stamp] = s.entry
    return sorted(samples, key=lambda s: s.stamp)


def _records(sample: Sample, topics: Collection[str], pose_topics: Collection[str], where: _Where,
             pixel_topics: Collection[str] = ()) -> Iterator[Record]:
    if sample.joints:
        names = tuple(sample.joints)
        yield JointState(sample.stamp, names, np.array([sample.joints[n] for n in names], dtype=np.float64))
    groups: dict[tuple[str, str, str | None], list[Observation]] = {}
    for obs in sample.observations:
        want = "pose" if obs.topic in pose_topics else "pixel" if obs.topic in pixel_topics else "point"
        if obs.topic in topics and obs.kind != want:
            raise where.error(sample.entry, f"the observation on topic {obs.topic!r} is a {obs.kind}, but the camera "
                                            f"of that topic reads {want}s (cameras[].observation)",
                              "fix the camera's observation or the file")
        if obs.topic in topics:
            groups.setdefault((obs.topic, obs.kind, obs.frame), []).append(obs)
    for (topic, kind, frame), items in groups.items():
        labels = tuple(o.label for o in items)
        scores = np.array([o.score for o in items], dtype=np.float64)
        if kind == "pose":
            yield PoseDetectionArray(sample.stamp, topic, frame, labels, np.stack([o.value for o in items]), scores)
        elif kind == "pixel":  # the file's image point is both the bbox centre and the result pose's point
            uv = np.stack([o.value for o in items])
            yield PixelDetectionArray(sample.stamp, topic, frame, labels, uv, uv.copy(), scores)
        else:
            yield DetectionArray(sample.stamp, topic, frame, labels, np.stack([o.value for o in items]), scores)


def plain_topics(samples: Sequence[Sample]) -> dict[str, TopicInfo]:
    types: dict[str, set[str]] = {}
    counts: dict[str, int] = {}
    for s in samples:
        for topic, kind in dict.fromkeys((o.topic, o.kind) for o in s.observations):
            types.setdefault(topic, set()).add({"pose": POSE_TYPE, "pixel": PIXEL_TYPE}.get(kind, POINT_TYPE))
            counts[topic] = counts.get(topic, 0) + 1
    return {t: TopicInfo(t, " | ".join(sorted(types[t])), counts[t]) for t in sorted(types)}


def plain_info(path: Path, layout: PlainLayout) -> BagInfo:
    """bag_info of a plain file: its observation topics (one message per sample that has them), its span."""
    samples = load_samples(path, layout)
    topics = plain_topics(samples)
    count = len(samples)
    return BagInfo(Path(path), "plain", topics, samples[0].stamp if samples else 0.0,
                   samples[-1].stamp if samples else 0.0, count)


def read_plain(path: Path, layout: PlainLayout, *, tf: bool, detection_topics: Sequence[str],
               progress: Callable[[int, int], None] | None = None,
               on_absent_detections: Callable[[BagError], None] | None = None,
               known_joints: Collection[str] | None = None, pose_topics: Sequence[str] = (),
               pixel_topics: Sequence[str] = ()) -> Iterator[Record]:
    """read_bag for a plain file: per sample its JointState, then its observations of ``detection_topics``
    (one DetectionArray / PixelDetectionArray / PoseDetectionArray per topic and kind), in stamp order;
    ``pixel_topics``: the 2-D cameras' topics (their observations must be pixels)."""
    path = Path(path)
    if tf:
        raise BagError(f"dataset {path}: a plain-file dataset gives joint positions, not /tf: set "
                       "kinematics.source: joint_states", file=path)
    samples = load_samples(path, layout, known_joints)
    if not samples:
        empty = BagError(f"dataset {path}: holds no samples; add samples or remove it from the config", file=path)
        if on_absent_detections is None:
            raise empty
        on_absent_detections(empty)
        return
    topics = plain_topics(samples)
    detection_topics = list(dict.fromkeys([*detection_topics, *pose_topics]))
    for topic in detection_topics:
        if topic not in topics:
            listing = ", ".join(topics) or "none"
            error = BagError(f"dataset {path}: no observation is on topic {topic!r}; fix the camera's topic in the "
                             f"config (or the mapping's). The file has: {listing}", file=path, topic=topic)
            if on_absent_detections is None:
                raise error
            on_absent_detections(error)
    wanted = set(detection_topics)
    for done, sample in enumerate(samples, start=1):
        yield from _records(sample, wanted, set(pose_topics), _Where(path), set(pixel_topics))
        if progress is not None and done % _PROGRESS_EVERY == 0:
            progress(done, len(samples))
    if progress is not None:
        progress(len(samples), len(samples))
