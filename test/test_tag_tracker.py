"""StereoTagTracker: region-of-interest tracking (a lost or moved tag falls back to a whole-image
search, new tags appear at the periodic whole-image search), the right image searched on the left
tags' rows, decimation with full-resolution corners, against the rendered truth."""

import numpy as np
import pytest
from tag_scene import CAMERA_720P, camera_pose, wall_tags

from autotight_ros.geometry.stereo import project
from autotight_ros.sim.tag_images import render_stereo, tag_facing
from autotight_ros.vision.apriltags import detect_tags, make_detector
from autotight_ros.vision.tag_tracker import Region, StereoTagTracker, TrackerConfig, merge_boxes


def _truth(pose, tags):
    """{tag id: (4, 4) [u_l, v_l, u_r, v_r] of its corners} (paper 001 eq 38)."""
    return {t.id: project(CAMERA_720P, (pose.C @ t.corners.T).T - pose.t) for t in tags}


def _max_error(found_l, found_r, truth):
    return max(
        max(np.abs(q - truth[t][:, :2]).max() for t, q in found_l.items()),
        max(np.abs(q - truth[t][:, 2:]).max() for t, q in found_r.items()),
    )


def _scene(shift_y=0.0, n_cols=4, n_rows=3, size=0.22):
    tags = wall_tags(n_cols=n_cols, n_rows=n_rows, size=size)
    pose = camera_pose(position=(0.4, 0.05 + shift_y, 0.1), yaw_deg=2.0)
    return tags, pose


def test_tracking_finds_what_the_whole_image_search_finds():
    tags, pose = _scene()
    left, right = render_stereo(CAMERA_720P, pose, tags)
    truth = _truth(pose, tags)
    tracker = StereoTagTracker(config=TrackerConfig(full_frame_period=100))
    plain = make_detector("36h11")
    ref_l, ref_r = detect_tags(plain, left), detect_tags(plain, right)
    for _ in range(3):
        found_l, found_r = tracker.detect_pair(left, right)
        assert set(found_l) == set(found_r) == {t.id for t in tags}
        assert _max_error(found_l, found_r, truth) < 0.75
        # as accurate as OpenCV's sweep of threshold windows on the whole image
        assert _max_error(found_l, found_r, truth) <= _max_error(ref_l, ref_r, truth) + 0.05
    counts = tracker.take_counters()
    assert counts["full_frames"] == 1 and counts["roi_frames"] == 2
    assert counts["lost_fallbacks"] == 0
    assert counts["right_band_searches"] == 1  # first pair only: no left-right offset yet
    assert counts["right_followed"] == 2 * len(tags)  # tracked pairs: right followed from left


def test_followed_right_corners_stay_on_the_truth_as_the_camera_moves():
    tags = wall_tags(n_cols=4, n_rows=3, size=0.22)
    tracker = StereoTagTracker(config=TrackerConfig(full_frame_period=100))
    for k in range(6):  # 6 cm closer and 1.5 cm sideways per pair: disparity and size change
        pose = camera_pose(position=(0.4 + 0.06 * k, 0.05 + 0.015 * k, 0.1), yaw_deg=2.0)
        found_l, found_r = tracker.detect_pair(*render_stereo(CAMERA_720P, pose, tags))
        assert set(found_l) == set(found_r) == {t.id for t in tags}
        assert _max_error(found_l, found_r, _truth(pose, tags)) < 0.75
    assert tracker.take_counters()["right_followed"] > 0


def test_following_refuses_another_tag_at_the_predicted_place():
    tags, pose = _scene(n_cols=3, n_rows=2, size=0.25)
    tracker = StereoTagTracker(config=TrackerConfig(full_frame_period=100))
    tracker.detect_pair(*render_stereo(CAMERA_720P, pose, tags))
    swapped = [tag_facing(33, t.centre, [-1.0, 0.0, 0.0], 0.25) if t.id == 3 else t for t in tags]
    left = render_stereo(CAMERA_720P, pose, tags)[0]
    right = render_stereo(CAMERA_720P, pose, swapped)[1]  # tag 33 where the right sees tag 3
    found_l, found_r = tracker.detect_pair(left, right)
    assert 3 in found_l and 3 not in found_r and 33 not in found_r
    assert set(found_r) == {t.id for t in tags} - {3}
    assert tracker.take_counters()["right_followed"] == len(tags) - 1


def test_a_tag_that_moves_past_its_box_is_found_by_the_fallback():
    tags, pose = _scene(n_cols=3, n_rows=2, size=0.25)
    tracker = StereoTagTracker(config=TrackerConfig(full_frame_period=100, roi_margin_px=10))
    tracker.detect_pair(*render_stereo(CAMERA_720P, pose, tags))
    moved = [
        tag_facing(t.id, t.corners.mean(axis=0) + [0.0, 0.0, 0.4], [-1.0, 0.0, 0.0], 0.25)
        if t.id == 0
        else t
        for t in tags
    ]  # tag 0 moves ~90 px up: out of its box (margin 10 px, half side 30 px)
    found_l, found_r = tracker.detect_pair(*render_stereo(CAMERA_720P, pose, moved))
    assert set(found_l) == set(found_r) == {t.id for t in tags}
    assert _max_error(found_l, found_r, _truth(pose, moved)) < 0.75
    counts = tracker.take_counters()
    assert counts["lost_fallbacks"] == 1 and counts["full_frames"] == 2
    # tracking resumes from the fallback's detections
    tracker.detect_pair(*render_stereo(CAMERA_720P, pose, moved))
    assert tracker.take_counters()["roi_frames"] == 1


def test_a_tag_that_leaves_the_view_costs_one_whole_image_search():
    tags, pose = _scene(n_cols=3, n_rows=2, size=0.25)
    tracker = StereoTagTracker(config=TrackerConfig(full_frame_period=100))
    tracker.detect_pair(*render_stereo(CAMERA_720P, pose, tags))
    rest = [t for t in tags if t.id != 4]
    for _ in range(2):
        found_l, found_r = tracker.detect_pair(*render_stereo(CAMERA_720P, pose, rest))
        assert set(found_l) == set(found_r) == {t.id for t in rest}
    counts = tracker.take_counters()
    assert counts["lost_fallbacks"] == 1 and counts["roi_frames"] == 1


def test_a_new_tag_far_from_the_tracked_ones_waits_for_the_periodic_search():
    tags, pose = _scene(n_cols=3, n_rows=2, size=0.25)
    far = tag_facing(40, [3.0, -1.45, -0.5], [-1.0, 0.0, 0.0], 0.25)  # lower right corner
    tracker = StereoTagTracker(config=TrackerConfig(full_frame_period=3))
    seen = []
    for k in range(4):
        scene = tags if k == 0 else [*tags, far]
        found_l, found_r = tracker.detect_pair(*render_stereo(CAMERA_720P, pose, scene))
        seen.append(40 in found_l and 40 in found_r)
    assert seen == [False, False, False, True]  # whole image on pairs 0 and 3 (period 3)
    whole = StereoTagTracker(config=TrackerConfig(roi_tracking=False))
    assert 40 in whole.detect_pair(*render_stereo(CAMERA_720P, pose, [*tags, far]))[0]


def test_a_tag_seen_only_by_the_right_camera_is_not_searched_for():
    tags, pose = _scene(n_cols=3, n_rows=2, size=0.25)
    left, right = render_stereo(CAMERA_720P, pose, tags)
    left_only = render_stereo(CAMERA_720P, pose, [t for t in tags if t.id != 2])[0]
    tracker = StereoTagTracker()
    found_l, found_r = tracker.detect_pair(left_only, right)
    assert 2 not in found_l and 2 not in found_r
    assert set(found_r) == set(found_l) == {t.id for t in tags} - {2}
    assert 2 in StereoTagTracker(config=TrackerConfig(roi_tracking=False)).detect(right)


@pytest.mark.parametrize("decimate", [2])
def test_decimated_search_keeps_full_resolution_corners(decimate):
    tags, pose = _scene()  # tags ~60 px: 30 px on the decimated image
    left, right = render_stereo(CAMERA_720P, pose, tags)
    truth = _truth(pose, tags)
    full = StereoTagTracker(config=TrackerConfig(roi_tracking=False))
    fast = StereoTagTracker(config=TrackerConfig(roi_tracking=False, decimate=decimate))
    raw = StereoTagTracker(
        config=TrackerConfig(roi_tracking=False, decimate=decimate, refine_corners=False)
    )
    found_full, found_fast, found_raw = (t.detect_pair(left, right) for t in (full, fast, raw))
    assert set(found_fast[0]) == set(found_fast[1]) == {t.id for t in tags}
    err_full, err_fast = _max_error(*found_full, truth), _max_error(*found_fast, truth)
    assert err_fast < 0.75 and err_fast <= err_full + 0.1
    assert _max_error(*found_raw, truth) > err_fast + 0.1  # the refinement is what makes it


def test_decimation_misses_tags_below_its_size_limit():
    tags = wall_tags(n_cols=3, n_rows=2, size=0.08)  # ~20 px at 2.6 m
    pose = camera_pose(position=(0.4, 0.05, 0.1), yaw_deg=2.0)
    left, right = render_stereo(CAMERA_720P, pose, tags)
    full = StereoTagTracker(config=TrackerConfig(roi_tracking=False)).detect_pair(left, right)
    assert set(full[0]) == {t.id for t in tags}
    fast = StereoTagTracker(config=TrackerConfig(roi_tracking=False, decimate=2))
    assert len(fast.detect_pair(left, right)[0]) < len(tags)


def test_boxes_merge_when_one_costs_less_than_two():
    a = Region(0, 0, 100, 100, 10.0, 400.0)
    b = Region(110, 0, 210, 100, 20.0, 300.0)  # 10 px gap: one box of 21000 px costs less
    far = Region(1000, 600, 1100, 700, 10.0, 400.0)
    merged = merge_boxes([a, b, far], slack_px=5000)
    assert sorted((r.x0, r.y0, r.x1, r.y1) for r in merged) == [
        (0, 0, 210, 100),
        (1000, 600, 1100, 700),
    ]
    assert min(r.lo for r in merged) == 10.0 and max(r.hi for r in merged) == 400.0
    assert len(merge_boxes([a, far], slack_px=0)) == 2
    assert len(merge_boxes([a, Region(50, 50, 150, 150, 1.0, 2.0)], slack_px=0)) == 1  # overlap


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"full_frame_period": 0}, "full_frame_period"),
        ({"roi_margin_px": -1.0}, "roi_margin_px"),
        ({"decimate": 5}, "decimate"),
        ({"threshold_window_px": 12}, "threshold_window_px"),
    ],
)
def test_bad_settings_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TrackerConfig(**kwargs)
    with pytest.raises(ValueError, match="family"):
        StereoTagTracker("99h1")


def test_following_refuses_corners_the_refinement_did_not_reach(monkeypatch):
    import autotight_ros.vision.tag_tracker as tracker_module

    monkeypatch.setattr(tracker_module, "FOLLOW_MIN_NCC", -2.0)  # the image match out of play
    tags, pose = _scene(n_cols=3, n_rows=2, size=0.25)
    left, right = render_stereo(CAMERA_720P, pose, tags)
    tracker = StereoTagTracker(config=TrackerConfig(full_frame_period=100))
    found_l, found_r = tracker.detect_pair(left, right)
    ids = sorted(found_l)
    assert set(tracker.follow(right, left, found_l, ids)) == set(ids)  # right offsets: followed
    for t in ids:  # a prediction 8 px off: cornerSubPix runs out of its window (or jumps)
        tracker._offset[t] = tracker._offset[t] + [8.0, 0.0]
    assert tracker.follow(right, left, found_l, ids) == {}


def test_the_node_defaults_are_the_tracker_defaults_the_benchmark_times():
    from dataclasses import fields

    from autotight_ros.nodes.stereo_tag_detector import DETECTOR_PARAMS

    node = {p.name: p.default for p in DETECTOR_PARAMS}
    shared = [f for f in fields(TrackerConfig) if f.name in node]
    assert len(shared) == 6
    for f in shared:
        assert node[f.name] == getattr(TrackerConfig(), f.name), f.name
