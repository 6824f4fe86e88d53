"""2-D detections (vision_msgs/Detection2DArray) and sensor_msgs/CameraInfo through the bags layer, ROS 1 and 2."""

from __future__ import annotations

import numpy as np
import pytest

from fg_calib.bags import BagError, BagWriter, read_bag
from fg_calib.bags.records import CameraInfo, PixelDetectionArray
from fg_calib.errors import DataError
from fg_calib.intrinsics import changed, from_camera_info

K = np.array([[600.0, 0.0, 320.5], [0.0, 610.0, 241.0], [0.0, 0.0, 1.0]])
D = [-0.28, 0.09, 0.0012, -0.0007, -0.015]


def _write(path, storage, pixels, ids=None):
    with BagWriter(path, storage, class_ids=ids) as w:
        w.write_camera_info("/cam/camera_info", 1.0, "cam_optical_frame", 640, 480, "plumb_bob", D, K)
        w.write_pixel_detections("/cam/detections", 1.0, "cam_optical_frame", ["ball", "cube"], pixels,
                                 np.array([0.9, 0.8]))


@pytest.mark.parametrize("storage", ["ros1", "mcap"])
def test_camera_info_and_pixels_round_trip(tmp_path, storage):
    path = tmp_path / ("a.bag" if storage == "ros1" else "a")
    uv = np.array([[100.25, 200.5], [400.0, 50.125]])
    _write(path, storage, uv, {"ball": 3, "cube": 7})
    recs = list(read_bag(path, joint_topic=None, tf=False, detection_topics=["/cam/detections"],
                         camera_info_topics=["/cam/camera_info"]))
    info = next(r for r in recs if isinstance(r, CameraInfo))
    dets = next(r for r in recs if isinstance(r, PixelDetectionArray))
    assert info.distortion_model == "plumb_bob" and info.width == 640 and info.height == 480
    assert np.array_equal(info.k, K) and np.allclose(info.d, D) and info.frame == "cam_optical_frame"
    assert np.array_equal(info.p[:, :3], K)
    assert np.array_equal(dets.pixels, uv)
    assert dets.labels == (("3", "7") if storage == "ros1" else ("ball", "cube"))
    assert np.allclose(dets.scores, [0.9, 0.8])
    assert np.array_equal(dets.result_pixels, np.zeros((2, 2)))


def test_nan_pixel_is_one_clear_error(tmp_path):
    path = tmp_path / "a"
    _write(path, "mcap", np.array([[np.nan, 1.0], [2.0, 3.0]]))
    with pytest.raises(BagError, match=r"topic '/cam/detections'.*'ball'.*non-finite bbox centre"):
        list(read_bag(path, joint_topic=None, tf=False, detection_topics=["/cam/detections"]))


def test_camera_info_topic_of_another_type(tmp_path):
    path = tmp_path / "a"
    _write(path, "mcap", np.zeros((2, 2)))
    with pytest.raises(BagError, match=r"topic '/cam/detections' has type vision_msgs/msg/Detection2DArray, "
                                       r"expected sensor_msgs/CameraInfo"):
        list(read_bag(path, joint_topic=None, tf=False, detection_topics=[], camera_info_topics=["/cam/detections"]))


def test_uncalibrated_camera_info_names_camera_topic_and_key():
    info = CameraInfo(1.0, "/cam/camera_info", "cam_optical_frame", 640, 480, "plumb_bob", np.zeros(5),
                      np.zeros((3, 3)), np.zeros((3, 4)))
    with pytest.raises(DataError, match=r"camera 'wrist' \(cameras\[1\]\.intrinsics\.camera_info: /cam/camera_info\)"
                                        r".*focal length fx = 0, fy = 0 px"):
        from_camera_info(info, "a.bag", "wrist", "cameras[1].intrinsics.camera_info")
    odd = CameraInfo(1.0, "/cam/camera_info", None, 640, 480, "fisheye", np.zeros(4), K, np.zeros((3, 4)))
    with pytest.raises(DataError, match="unknown distortion_model 'fisheye'"):
        from_camera_info(odd, "a.bag", "wrist", "cameras[1].intrinsics.camera_info")
    later = CameraInfo(2.0, "/cam/camera_info", None, 640, 480, "plumb_bob", np.array(D), K * 1.01, np.zeros((3, 4)))
    first = CameraInfo(1.0, "/cam/camera_info", None, 640, 480, "plumb_bob", np.array(D), K, np.zeros((3, 4)))
    assert changed(first, later) and not changed(first, first)
