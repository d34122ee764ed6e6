"""The node works end to end over DDS under every executor (keypoints in, pose
and certificate out, the processing timer, run-time parameter changes through the parameter
service), the ``executor`` parameter picks the one ``ros2 run`` spins, the message-info callback
adapter takes both call forms, and visualisation outputs are built only for subscribers."""

import time

import pytest
from node_harness import LATCHED, NodeHarness, stereo_scene
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import PointCloud2
from visualization_msgs.msg import MarkerArray

from autotight_ros.nodes.entry import EXIT_BAD_CONFIGURATION, node_executor
from autotight_ros.nodes.executors import EXECUTORS, make_executor, with_message_info
from autotight_ros.nodes.stereo_localizer import STEREO_PARAMS, StereoLocalizerNode
from autotight_ros.nodes.stereo_localizer import main as stereo_main
from msg_adapters.estimates import diagnostic_values
from msg_adapters.keypoints import cloud_from_keypoints
from msg_adapters.maps import cloud_from_point_map
from msg_adapters.stamps import sec_to_stamp

SCENE = stereo_scene(seed=11, pixel_noise=0.05)


def _rig(executor, **params):
    h = NodeHarness(
        StereoLocalizerNode,
        executor=executor,
        parameter_overrides=[Parameter(k, value=v) for k, v in params.items()],
    )
    try:
        h.publisher(PointCloud2, "landmarks", LATCHED).publish(
            cloud_from_point_map(SCENE.landmarks)
        )
        assert h.spin_until(lambda: h.node.point_map is not None), "no map"
        kp = h.publisher(PointCloud2, "keypoints")
        h.wait_for_subscriber(kp)
    except BaseException:
        h.close()
        raise
    return h, kp


def _cloud(t):
    return cloud_from_keypoints(SCENE.ids, SCENE.pixels, stamp=sec_to_stamp(t))


def _send_until_answered(h, kp, msg, timeout=10.0):
    """Best-effort input: resend until the certificate of ``msg`` arrives."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        kp.publish(msg)
        if h.spin_until(lambda: h.certificate_for(msg.header.stamp) is not None, 0.5):
            return h.certificate_for(msg.header.stamp)
    return None


@pytest.mark.parametrize("executor", EXECUTORS)
def test_keypoints_to_certified_pose_over_dds(executor):
    h, kp = _rig(executor)
    try:
        msg = _cloud(30.0)
        cert = _send_until_answered(h, kp, msg)
        assert cert is not None, f"no certificate under {executor}"
        assert diagnostic_values(cert.status[0])["certified"] is True
        assert h.spin_until(lambda: h.pose_for(msg.header.stamp) is not None, 5.0)
        # the keypoint callback got the message info (reception time) under this executor:
        # an idle arrival was solved at once, not parked for the timer
        assert h.node._pending is None and h.node._idle_since_ns > 0
    finally:
        h.close()


@pytest.mark.parametrize("executor", EXECUTORS)
def test_processing_timer_solves_a_parked_message(executor):
    h, kp = _rig(executor, process_period_s=0.02)
    try:
        node = h.node
        node._on_keypoints(_cloud(39.0), {"received_timestamp": time.time_ns()})  # idle: solved
        assert node._idle_since_ns > 0 and node._pending is None
        parked = _cloud(40.0)
        node._on_keypoints(parked, {"received_timestamp": 1})  # "arrived during a solve"
        assert node._pending is parked and not node._process_timer.is_canceled()
        assert h.spin_until(lambda: h.certificate_for(parked.header.stamp) is not None, 10.0), (
            f"the timer did not solve the parked message under {executor}"
        )
        assert node._pending is None and node._process_timer.is_canceled()
    finally:
        h.close()


@pytest.mark.parametrize("executor", EXECUTORS)
def test_parameter_service_changes_a_dynamic_threshold(executor):
    h, _ = _rig(executor)
    try:
        client = h.probe.create_client(
            SetParameters, h.namespace + "/stereo_localizer/set_parameters"
        )
        assert h.spin_until(client.service_is_ready, 10.0)
        good = client.call_async(
            SetParameters.Request(parameters=[Parameter("svr_min", value=2.0e7).to_parameter_msg()])
        )
        bad = client.call_async(
            SetParameters.Request(parameters=[Parameter("svr_min", value=0.5).to_parameter_msg()])
        )
        assert h.spin_until(lambda: good.done() and bad.done(), 10.0)
        assert good.result().results[0].successful
        assert not bad.result().results[0].successful
        assert "svr_min" in bad.result().results[0].reason
        assert h.node.params["svr_min"] == 2.0e7
    finally:
        h.close()


def test_executor_parameter_picks_the_executor_and_rejects_unknown_names(capfd):
    declared = {p.name: p for p in STEREO_PARAMS}["executor"]
    assert declared.default == "waitset" and set(declared.choices) == set(EXECUTORS)
    for name in EXECUTORS:
        h = NodeHarness(
            StereoLocalizerNode, parameter_overrides=[Parameter("executor", value=name)]
        )
        try:
            ex = node_executor(h.node)
            kind = type(ex).__name__
            expected = {"events": "EventsExecutor", "waitset": "WaitSetExecutor"}
            assert kind == expected.get(name, "SingleThreadedExecutor")
            ex.shutdown()
        finally:
            h.close()
    assert stereo_main(["--ros-args", "-p", "executor:=multi"]) == EXIT_BAD_CONFIGURATION
    err = capfd.readouterr().err
    assert "executor" in err and "events" in err and "single_threaded" in err
    with pytest.raises(ValueError, match="unknown executor"):
        make_executor("multi")


def test_message_info_adapter_takes_both_call_forms():
    import inspect

    seen = []
    cb = with_message_info(lambda msg, info: seen.append((msg, info)))
    assert len(inspect.signature(cb).parameters) == 2  # rclpy then passes the message info
    cb("m1", {"k": 1})  # SingleThreadedExecutor: two arguments
    cb(("m2", {"k": 2}))  # EventsExecutor (rclpy 7.1): one (msg, info) tuple
    assert seen == [("m1", {"k": 1}), ("m2", {"k": 2})]


def test_markers_are_built_only_for_a_subscriber_and_appear_when_one_comes():
    h, kp = _rig("events", visualization_period_s=0.0)
    try:
        first = _cloud(60.0)
        assert _send_until_answered(h, kp, first) is not None
        assert h.node.frames.markers_pub.get_subscription_count() == 0
        assert h.node.frames._markers is None  # nothing was built for nobody
        markers = []
        sub = h.probe.create_subscription(MarkerArray, "map_markers", markers.append, LATCHED)
        assert h.spin_until(lambda: h.node.frames.markers_pub.get_subscription_count() > 0, 10.0)
        h.spin_until(lambda: False, 0.3)
        assert markers == []  # latched topic: nothing stale was published before the subscriber
        second = _cloud(61.0)
        assert _send_until_answered(h, kp, second) is not None
        assert h.spin_until(lambda: markers, 5.0), "markers did not come with the next pose"
        assert markers[-1].markers[0].header.stamp == second.header.stamp
        assert len(markers[-1].markers[0].points) == len(SCENE.landmarks)
        h.probe.destroy_subscription(sub)
    finally:
        h.close()


def test_undecodable_raw_keypoints_give_a_warn_certificate_and_the_node_goes_on():
    h, kp = _rig("events")
    try:
        before = len(h.certificates)
        h.node._on_keypoints(b"\x00\x01\x00\x00garbage", {"received_timestamp": time.time_ns()})
        assert h.spin_until(lambda: len(h.certificates) > before, 5.0)
        values = diagnostic_values(h.certificates[-1].status[0])
        assert values["certified"] is False and "undecodable keypoint message" in values["reason"]
        msg = _cloud(70.0)  # the next valid input is handled normally
        cert = _send_until_answered(h, kp, msg)
        assert cert is not None and diagnostic_values(cert.status[0])["certified"] is True
    finally:
        h.close()


def test_events_executor_solves_a_parked_message_after_the_queue_without_the_timer():
    """EventsExecutor: the parked message is solved by a task queued behind the messages that
    arrived meanwhile, not by the (here: hour-long) timer; SingleThreadedExecutor waits for the
    timer, taking newer messages off the DDS queue meanwhile."""
    for executor, solved in (("events", True), ("single_threaded", False), ("waitset", False)):
        h, kp = _rig(executor, process_period_s=3600.0)
        try:
            node = h.node
            node._on_keypoints(_cloud(80.0), {"received_timestamp": time.time_ns()})  # idle
            older, newer = _cloud(81.0), _cloud(82.0)
            node._on_keypoints(older, {"received_timestamp": 1})  # "arrived during a solve"
            node._on_keypoints(newer, {"received_timestamp": 1})  # replaces it (newest wins)
            assert node.counters["dropped_overload"] == 1
            got = h.spin_until(lambda: h.certificate_for(newer.header.stamp) is not None, 1.0)
            assert got is solved, executor
            assert h.certificate_for(older.header.stamp) is None
        finally:
            h.close()
