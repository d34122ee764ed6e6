"""stereo_tag_detector: Image adapter, AprilTag detection on rendered stereo pairs, exact-stamp
pairing, and images -> detector -> stereo_localizer in one executor -> certified pose within mm."""

import numpy as np
import pytest
from node_harness import NodeHarness
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image, PointCloud2
from tag_scene import CAMERA_720P, CAMERA_VGA, camera_pose, wall_tags

from autotight_ros.geometry.stereo import project
from autotight_ros.nodes.params import ParameterError
from autotight_ros.nodes.stereo_localizer import StereoLocalizerNode
from autotight_ros.nodes.stereo_tag_detector import StereoTagDetectorNode
from autotight_ros.sim.tag_images import render_stereo, tag_map
from autotight_ros.vision.apriltags import detect_tags, make_detector, quad_centre, stereo_keypoints
from msg_adapters.estimates import diagnostic_values, pose_from_msg
from msg_adapters.images import (
    ImageFormatError,
    array_from_image,
    gray_from_image,
    image_from_array,
)
from msg_adapters.keypoints import keypoints_from_cloud
from msg_adapters.maps import save_point_map_yaml
from msg_adapters.stamps import sec_to_stamp


def _world_to_pixels(camera, pose, points):
    return project(camera, (pose.C @ np.asarray(points).T).T - pose.t)


# -- image adapter ------------------------------------------------------------------------------
def test_image_round_trip_and_padded_rows():
    rng = np.random.default_rng(0)
    bgr = rng.integers(0, 256, size=(5, 7, 3), dtype=np.uint8)
    assert np.array_equal(array_from_image(image_from_array(bgr)), bgr)
    mono = rng.integers(0, 256, size=(4, 6), dtype=np.uint8)
    padded = np.zeros((4, 8), np.uint8)
    padded[:, :6] = mono
    msg = Image(height=4, width=6, encoding="mono8", step=8, data=padded.tobytes())
    assert np.array_equal(array_from_image(msg), mono)
    grey = gray_from_image(image_from_array(np.full((2, 2, 3), (255, 0, 0), np.uint8)))  # blue
    assert np.all(grey == 29)  # 0.114 * 255


@pytest.mark.parametrize(
    "msg, match",
    [
        (Image(height=2, width=2, encoding="16UC1", step=4, data=bytes(8)), "encoding"),
        (Image(height=2, width=2, encoding="mono8", step=1, data=bytes(4)), "step"),
        (Image(height=2, width=2, encoding="bgr8", step=6, data=bytes(5)), "bytes"),
        (Image(height=0, width=2, encoding="mono8", step=2, data=b""), "empty"),
    ],
)
def test_bad_images_are_refused_with_a_reason(msg, match):
    with pytest.raises(ImageFormatError, match=match):
        array_from_image(msg)


# -- detection ----------------------------------------------------------------------------------
def test_quad_centre_is_the_image_of_the_planar_centre():
    square = np.array([[0, 0, 1], [100, 0, 1], [100, 100, 1], [0, 100, 1]], float)
    H = np.array([[1.2, 0.3, 5.0], [-0.1, 0.9, 2.0], [0.002, 0.001, 1.0]])
    image = (H @ square.T).T
    quad = image[:, :2] / image[:, 2:]
    centre = H @ np.array([50.0, 50.0, 1.0])
    assert np.allclose(quad_centre(quad), centre[:2] / centre[2])
    assert not np.allclose(quad.mean(axis=0), centre[:2] / centre[2], atol=1e-3)


@pytest.mark.parametrize("corners", [False, True])
def test_rendered_tags_are_detected_at_their_projections(corners):
    tags, pose = wall_tags(), camera_pose()
    left, right = render_stereo(CAMERA_720P, pose, tags)
    detector = make_detector("36h11")
    found = stereo_keypoints(detect_tags(detector, left), detect_tags(detector, right), corners)
    expected = tag_map(tags, corners)
    assert sorted(found.ids) == sorted(expected.ids)
    lookup = dict(zip(expected.ids, expected.points))
    truth = _world_to_pixels(CAMERA_720P, pose, [lookup[i] for i in found.ids])
    assert np.abs(found.pixels - truth).max() < 0.5


def test_tags_off_the_epipolar_line_or_on_one_side_are_left_out():
    quad = np.array([[100, 100], [140, 100], [140, 140], [100, 140]], float)
    left = {1: quad, 2: quad, 3: quad}
    right = {1: quad - [20, 0], 2: quad - [20, -5]}  # tag 2 five rows off, tag 3 left only
    found = stereo_keypoints(left, right, corners=True, max_row_diff_px=2.0)
    assert list(found.ids) == [4, 5, 6, 7]
    assert (found.off_epipolar, found.left_only, found.right_only) == (1, 1, 0)
    behind = stereo_keypoints({1: quad}, {1: quad + [3, 0]})  # negative disparity
    assert len(behind.ids) == 0 and behind.off_epipolar == 1


def test_unknown_family_is_refused():
    with pytest.raises(ValueError, match="family"):
        make_detector("99h1")


# -- node: pairing ------------------------------------------------------------------------------
def _stereo_msgs(camera, pose, tags, t, width, height):
    left, right = render_stereo(camera, pose, tags, width=width, height=height)
    stamp = sec_to_stamp(t)
    return (
        image_from_array(left, stamp, "camera_left_optical"),
        image_from_array(right, stamp, "camera_right_optical"),
    )


def test_detector_pairs_by_exact_stamp_with_a_bounded_buffer():
    h = NodeHarness(StereoTagDetectorNode, parameter_overrides=[Parameter("pair_buffer", value=2)])
    try:
        node = h.node
        tags, pose = wall_tags(), camera_pose()
        left, right = _stereo_msgs(CAMERA_VGA, pose, tags, 10.0, 640, 480)
        lonely = [_stereo_msgs(CAMERA_VGA, pose, tags, 5.0 + k, 640, 480)[0] for k in range(3)]
        for msg in lonely:  # three unpaired left images, buffer of two: one dropped
            node._on_image("left", msg)
        assert node.counters["unpaired_dropped"] == 1 and node.counters["pairs"] == 0
        node._on_image("right", right)
        assert node.counters["pairs"] == 0  # no left image with stamp 10 yet
        clouds = []
        h.probe.create_subscription(PointCloud2, "keypoints", clouds.append, 10)
        node._on_image("left", left)
        assert node.counters["pairs"] == 1
        assert node.counters["unpaired_dropped"] == 3  # the two older left images can never pair
        assert h.spin_until(lambda: clouds, timeout=10)
        assert clouds[0].header.stamp == left.header.stamp
        assert clouds[0].header.frame_id == "camera_left_optical"
        ids, _ = keypoints_from_cloud(clouds[0])
        assert sorted(ids) == [t.id for t in tags]
        node._on_image(
            "left",
            Image(header=left.header, height=2, width=2, encoding="32FC1", step=8, data=bytes(16)),
        )
        node._on_image("right", right)  # pairs with the bad image: counted, node keeps serving
        assert node.counters["bad_images"] == 1
    finally:
        h.close()


# -- images -> detector -> localizer -> certified pose --------------------------------------------
@pytest.mark.parametrize("corners", [False, True])
def test_images_to_certified_pose_in_one_executor(tmp_path, corners):
    camera = CAMERA_VGA
    tags = wall_tags(n_cols=3, n_rows=2, size=0.2, x=2.0)
    pose = camera_pose(position=(0.3, 0.05, 0.1), yaw_deg=3.0)
    map_file = tmp_path / "tags.yaml"
    save_point_map_yaml(tag_map(tags, corners), map_file)
    params = dict(
        map_file=str(map_file),
        fu=camera.fu,
        fv=camera.fv,
        cu=camera.cu,
        cv=camera.cv,
        baseline=camera.baseline,
        pixel_sigma_u=0.3,
        pixel_sigma_v=0.3,
    )
    h = NodeHarness(
        StereoLocalizerNode, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]
    )
    try:
        detector = StereoTagDetectorNode(
            context=h.context,
            namespace=h.namespace,
            parameter_overrides=[Parameter("corners", value=corners)],
        )
        h.nodes.append(detector)
        h.executor.add_node(detector)
        left_pub = h.publisher(Image, "left/image_rect")
        right_pub = h.publisher(Image, "right/image_rect")
        assert h.spin_until(
            lambda: (
                left_pub.get_subscription_count() > 0
                and right_pub.get_subscription_count() > 0
                and detector.count_subscribers("keypoints") > 0
            ),
            timeout=10,
        )
        certified = None
        for k in range(10):
            left, right = _stereo_msgs(camera, pose, tags, 100.0 + k, 640, 480)
            left_pub.publish(left)
            right_pub.publish(right)
            h.spin_until(
                lambda: (
                    h.pose_for(left.header.stamp) is not None
                    and h.certificate_for(left.header.stamp) is not None
                ),
                timeout=3,
            )
            cert = h.certificate_for(left.header.stamp)
            if cert is not None and diagnostic_values(cert.status[0])["certified"] is True:
                certified = h.pose_for(left.header.stamp)
                break
        assert certified is not None, "no certified pose from the rendered images"
        position, R_world_cam, _ = pose_from_msg(certified)
        assert np.linalg.norm(position - pose.position) < 0.005  # metres
        angle = np.arccos(np.clip((np.trace(R_world_cam.T @ pose.R_world_cam) - 1) / 2, -1, 1))
        assert np.rad2deg(angle) < 0.3
    finally:
        h.close()


# -- node: tracked search -------------------------------------------------------------------------
@pytest.mark.parametrize("tracking", [True, False])
def test_node_tracks_tags_pair_to_pair_with_the_same_keypoints(tracking):
    h = NodeHarness(
        StereoTagDetectorNode,
        parameter_overrides=[
            Parameter("corners", value=True),
            Parameter("roi_tracking", value=tracking),
            Parameter("full_frame_period", value=3),
        ],
    )
    try:
        node = h.node
        tags, pose = wall_tags(), camera_pose()
        expected = tag_map(tags, corners=True)
        lookup = dict(zip(expected.ids, expected.points))
        for k in range(4):
            cloud = node.process_pair(*_stereo_msgs(CAMERA_720P, pose, tags, 1.0 + k, 1280, 720))
            ids, pixels = keypoints_from_cloud(cloud)
            assert sorted(ids) == sorted(expected.ids)
            truth = _world_to_pixels(CAMERA_720P, pose, [lookup[i] for i in ids])
            assert np.abs(pixels - truth).max() < 0.5
        c = node.counters
        if tracking:  # whole left image on pairs 0 and 3, right followed on pairs 1 and 2
            assert (c["full_frames"], c["roi_frames"]) == (2, 2)
            assert c["right_followed"] == 2 * len(tags) and c["lost_fallbacks"] == 0
        else:
            assert (c["full_frames"], c["roi_frames"], c["right_followed"]) == (4, 0, 0)
    finally:
        h.close()


def test_node_refuses_an_even_threshold_window():
    with pytest.raises(ParameterError, match="threshold_window_px"):
        NodeHarness(
            StereoTagDetectorNode, parameter_overrides=[Parameter("threshold_window_px", value=12)]
        )
