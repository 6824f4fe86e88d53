"""Each pixel camera's intrinsics (camera_model.Intrinsics): from the config, or from the first
sensor_msgs/CameraInfo on the camera's ``intrinsics.camera_info`` topic (docs/config.md, "cameras[i].intrinsics").

CameraInfo's K and D describe the raw (distorted) image, which is what a detector running on the camera's
image sees; a detector on the rectified image has no distortion and P's upper 3x3 instead: give those in the
config (fx, fy, cx, cy from P, no distortion). Later CameraInfo messages of the same topic must agree with the
first (a camera's calibration does not change during a recording): a change is an error, not a silent pick.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from fg_calib.bags.records import CameraInfo
from fg_calib.camera_model import Intrinsics, full_distortion
from fg_calib.config import Config, IntrinsicsConfig
from fg_calib.errors import DataError

CHANGE_TOLERANCE = 1e-6  # relative: a CameraInfo differing more than this from the topic's first one is a change


def from_config(intr: IntrinsicsConfig) -> Intrinsics:
    """The config's given fx, fy, cx, cy, distortion (config.py checked that they are all there)."""
    assert intr.fx is not None and intr.fy is not None and intr.cx is not None and intr.cy is not None
    return Intrinsics(intr.fx, intr.fy, intr.cx, intr.cy, intr.distortion_model,
                      full_distortion(intr.distortion_model, intr.distortion), "config")


def from_camera_info(info: CameraInfo, bag: str, camera: str, key: str) -> Intrinsics:
    """A CameraInfo message as Intrinsics; DataError naming the camera, the topic and the key when it cannot
    project (an unknown distortion model, a D of the wrong length, a zero or non-finite focal length: an
    uncalibrated camera publishes K = 0)."""
    where = f"{bag}: camera {camera!r} ({key}: {info.topic})"
    try:
        d = full_distortion(info.distortion_model, info.d)
    except ValueError as err:
        raise DataError(f"{where}: sensor_msgs/CameraInfo: {err}; calibrate the camera (camera_calibration) or give "
                        "fx, fy, cx, cy, distortion_model and distortion in the config instead", topic=info.topic,
                        key=key) from None
    k = info.k
    out = Intrinsics(float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]), info.distortion_model, d,
                     f"camera_info {info.topic} ({bag})", info.width, info.height)
    problem = out.problem()
    if problem is not None:
        raise DataError(f"{where}: sensor_msgs/CameraInfo K has {problem} (an uncalibrated camera publishes K = 0): "
                        "calibrate the camera, or give fx, fy, cx, cy in the config instead", topic=info.topic, key=key)
    return out


def changed(first: CameraInfo, later: CameraInfo) -> bool:
    """Whether ``later`` describes another calibration than ``first`` (K, D or the model)."""
    if later.distortion_model != first.distortion_model or later.d.shape != first.d.shape:
        return True
    a = np.concatenate([first.k.reshape(-1), first.d])
    b = np.concatenate([later.k.reshape(-1), later.d])
    return bool(np.any(np.abs(a - b) > CHANGE_TOLERANCE * np.maximum(1.0, np.abs(a))))


def resolve(cfg: Config, infos: Mapping[str, tuple[CameraInfo, str]], bags: Sequence[str]) -> dict[int, Intrinsics]:
    """Camera index -> Intrinsics for every camera with ``intrinsics``; ``infos``: topic -> (its first
    CameraInfo, the bag it came from). DataError for a camera_info topic no bag has."""
    out: dict[int, Intrinsics] = {}
    for c, cam in enumerate(cfg.cameras):
        intr = cam.intrinsics
        if intr is None:
            continue
        key = f"cameras[{c}].intrinsics.camera_info"
        if intr.camera_info is None:
            out[c] = from_config(intr)
        elif intr.camera_info in infos:
            info, bag = infos[intr.camera_info]
            out[c] = from_camera_info(info, bag, cam.name, key)
        else:
            listed = ", ".join(bags[:3]) + (", ..." if len(bags) > 3 else "")
            raise DataError(f"camera {cam.name!r}: {key}: no sensor_msgs/CameraInfo on topic {intr.camera_info!r} "
                            f"in any of the {len(bags)} bag(s) ({listed}): record the camera's camera_info topic, "
                            "fix the topic, or give fx, fy, cx, cy in the "
                            "config", topic=intr.camera_info, key=key)
    return out
