"""Time sync, scene splitting, still segments, per-camera tracks, association."""

import numpy as np
import pytest

from fg_calib.association import cluster_views
from fg_calib.observations import JointTracks, View, split_scenes, still_segments, tracks_in_segment


def test_joint_sync_interpolates_within_tolerance_and_drops_outside():
    tracks = JointTracks.build({"j": [(0.0, 0.0), (0.02, 1.0), (1.0, 5.0)]})
    t = np.array([0.01, 0.02, 0.5, 1.03, 1.2, -0.04, -0.2])
    q = tracks.at("j", t, tolerance=0.05)
    assert q[0] == pytest.approx(0.5)  # interpolated between samples 20 ms apart
    assert q[1] == pytest.approx(1.0)
    assert np.isnan(q[2])  # 0.48 s from the nearest sample
    assert q[3] == pytest.approx(5.0)  # nearest (past the last sample, within tolerance)
    assert np.isnan(q[4])
    assert q[5] == pytest.approx(0.0)
    assert np.isnan(q[6])


def test_sync_does_not_interpolate_across_a_gap():
    tracks = JointTracks.build({"j": [(0.0, 0.0), (1.0, 1.0)]})
    q = tracks.at("j", np.array([0.04, 0.5, 0.97]), tolerance=0.05)
    assert q[0] == 0.0 and np.isnan(q[1]) and q[2] == 1.0


def test_scene_split_at_gaps():
    stamps = np.array([0.0, 0.1, 0.2, 1.5, 1.6, 5.0])
    assert split_scenes(stamps, 1.0).tolist() == [0, 0, 0, 1, 1, 2]
    assert split_scenes(stamps, None).tolist() == [0] * 6


def test_still_segments():
    q = np.array([[0.0, 0.0], [0.0005, 0.0], [0.3, 0.0], [0.3002, 0.0], [0.3, 0.2]])
    assert still_segments(q, 1e-3).tolist() == [0, 0, 1, 1, 2]
    assert still_segments(np.zeros((3, 0)), 1e-3).tolist() == [0, 0, 0]  # a camera with no joints


def test_tracks_separate_objects_and_one_detection_per_frame():
    rng = np.random.default_rng(0)
    a, b = np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.03, 0.0])  # 3 cm apart, within radius 0.05
    z, stamps = [], []
    for k in range(10):
        for p in (a, b):
            z.append(p + rng.normal(0, 0.002, 3))
            stamps.append(float(k))
    z, stamps = np.array(z), np.array(stamps)
    tracks = tracks_in_segment(range(len(z)), stamps, z, radius=0.05)
    assert sorted(len(t) for t in tracks) == [10, 10]
    for t in tracks:  # each track holds one object
        assert len({stamps[i] for i in t}) == len(t)


def _view(camera, segment, label, scene=0):
    return View(scene, camera, segment, label, np.ones(3), 5, np.zeros(0), 0.0, 0.0)


def test_cluster_constraints():
    pts = np.array([[0, 0, 0], [0.02, 0, 0], [0.04, 0, 0], [0.5, 0, 0]], dtype=float)
    views = [_view(0, 0, "apple"), _view(1, 0, "apple"), _view(1, 0, "apple"), _view(1, 1, "apple")]
    groups = sorted(sorted(g) for g in cluster_views(pts, views, gate=0.1, strict=True))
    # view 2 cannot join view 1's landmark (same camera segment); view 3 is far away
    assert groups == [[0, 1], [2], [3]]
    views = [_view(0, 0, "apple"), _view(1, 0, "orange"), _view(1, 1, "apple"), _view(0, 1, "x")]
    strict = sorted(sorted(g) for g in cluster_views(pts[:3], views[:3], 0.1, True))
    assert strict == [[0, 2], [1]]
    ignore = sorted(sorted(g) for g in cluster_views(pts[:3], views[:3], 0.1, False))
    assert ignore == [[0, 1, 2]]  # different segments of camera 1 may see the same object
