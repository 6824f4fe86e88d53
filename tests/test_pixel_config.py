"""cameras[i].intrinsics / observation: pixel in the config: what parses, and each mistake named by its key."""

from __future__ import annotations

import copy

import pytest

from fg_calib.config import ConfigError, parse

BASE = {
    "robot": {"urdf": "robot.urdf"},
    "bags": [{"path": "scenes/*.bag"}],
    "cameras": [{"name": "chest", "frame": "c", "topic": "/a"},
                {"name": "wrist", "frame": "wrist_optical_frame", "topic": "/b", "observation": "pixel",
                 "intrinsics": {"camera_info": "/b/camera_info", "free": ["fx", "fy", "k1"]},
                 "noise": {"pixel_sigma": 1.5}}],
    "parameters": [{"joint": "j1", "offset": "origin"}],
}


def _with(**wrist):
    data = copy.deepcopy(BASE)
    data["cameras"][1].update(wrist)
    return data


def test_pixel_camera_parses():
    cfg = parse(BASE)
    cam = cfg.cameras[1]
    assert cam.observation == "pixel" and cam.pixel == "bbox_center"
    assert cam.intrinsics is not None and cam.intrinsics.camera_info == "/b/camera_info"
    assert cam.intrinsics.free == ("fx", "fy", "k1") and cam.intrinsics.optical is None
    assert cam.noise is not None and cam.noise.pixel_sigma == 1.5 and cfg.noise.pixel_sigma == 1.0
    given = parse(_with(intrinsics={"fx": 600.0, "fy": 601.0, "cx": 320.0, "cy": 240.0,
                                    "distortion_model": "rational_polynomial", "distortion": [0.0] * 8,
                                    "free": ["k6"], "optical": False}))
    assert given.cameras[1].intrinsics.names[-1] == "k6"


@pytest.mark.parametrize(("wrist", "message"), [
    ({"intrinsics": {"camera_info": "/x", "fx": 600.0}}, r"cameras\[1\]\.intrinsics: give either camera_info"),
    ({"intrinsics": {"fx": 600.0, "fy": 600.0, "cx": 320.0}}, r"cameras\[1\]\.intrinsics: missing cy"),
    ({"intrinsics": {"camera_info": "/x", "distortion_model": "fisheye"}},
     r"cameras\[1\]\.intrinsics\.distortion_model: unknown distortion_model 'fisheye'"),
    ({"intrinsics": {"fx": 600.0, "fy": 600.0, "cx": 320.0, "cy": 240.0, "distortion": [0.1, 0.2, 0.3]}},
     r"cameras\[1\]\.intrinsics\.distortion: distortion_model plumb_bob takes 5 coefficients"),
    ({"intrinsics": {"camera_info": "/x", "free": ["fx", "k4"]}},
     r"cameras\[1\]\.intrinsics\.free\[1\]: unknown intrinsic 'k4' for distortion_model plumb_bob"),
    ({"intrinsics": {"camera_info": "/x", "fx": 0.0}}, r"cameras\[1\]\.intrinsics\.fx: must be > 0"),
    ({"intrinsics": None}, r"cameras\[1\]\.intrinsics: required for observation: pixel"),
    ({"observation": "point"}, r"cameras\[1\]\.intrinsics: a camera of observation 'point' has no intrinsics"),
    ({"pixel": "corner"}, r"cameras\[1\]\.pixel: 'corner' is not one of bbox_center, result_pose"),
])
def test_mistakes_name_the_key(wrist, message):
    data = _with(**wrist)
    if wrist.get("intrinsics", {}) is None:
        del data["cameras"][1]["intrinsics"]
    with pytest.raises(ConfigError, match=message):
        parse(data)
