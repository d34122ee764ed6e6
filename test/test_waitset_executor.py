"""nodes/waitset_executor.py: the backlog stays bounded by the KEEP_LAST depth, one wait serves
every queued message, and entities created or destroyed inside a callback are picked up."""

import time

from rclpy.qos import QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy
from std_msgs.msg import String

from autotight_ros.nodes.harness import NodeRig


def _qos(depth: int) -> QoSProfile:
    return QoSProfile(
        history=QoSHistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=QoSReliabilityPolicy.RELIABLE,
    )


def _wait_matched(rig: NodeRig, pub) -> None:
    rig.spin_until(lambda: pub.get_subscription_count() > 0, 10.0, "the subscription")


def test_one_wait_takes_the_queue_and_the_queue_is_bounded_by_its_depth():
    with NodeRig("waitset") as rig:
        got: list = []
        node = rig.probe
        node.create_subscription(String, "burst", lambda m: got.append(m.data), _qos(3))
        pub = node.create_publisher(String, "burst", _qos(50))
        _wait_matched(rig, pub)
        rig.spin_for(0.2)
        for k in range(8):
            pub.publish(String(data=str(k)))
        time.sleep(0.3)  # all eight delivered to the reader's 3-deep history
        rig.spin_once(1.0)
        assert got == ["5", "6", "7"]  # the newest three, in one spin_once


def test_entities_made_and_destroyed_in_callbacks_are_served():
    with NodeRig("waitset") as rig:
        node = rig.probe
        got: list = []
        state: dict = {}

        def once():
            node.destroy_timer(state["timer"])
            node.create_subscription(String, "late", lambda m: got.append(m.data), _qos(5))

        state["timer"] = node.create_timer(0.01, once)
        assert rig.spin_until(lambda: node.count_subscribers("late") > 0, 5.0)
        assert state["timer"] not in list(node.timers)
        pub = node.create_publisher(String, "late", _qos(5))
        _wait_matched(rig, pub)
        pub.publish(String(data="x"))
        assert rig.spin_until(lambda: got == ["x"], 5.0)
        rig.spin_for(0.1)  # the destroyed timer never fires again
        assert got == ["x"]
