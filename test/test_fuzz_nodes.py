"""Property tests of the localizer nodes' callbacks on hostile messages (in-process rclpy).

The subscription and timer callbacks the nodes registered are called directly with constructed
messages; what the node publishes is recorded at its publishers (and still sent). Expected for
every bad message: exactly one certificate with the input stamp, level WARN or ERROR, certified
false and a reason that names the problem, no pose, no exception out of the callback, and no
"internal error" (that would mean an exception reached the last-resort guard); and the next valid
message is certified.
"""

import inspect
import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from node_harness import CAMERA, NodeHarness, range_scene, stereo_scene
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message

from autotight_ros.nodes.range_localizer import RangeLocalizerNode
from autotight_ros.nodes.stereo_localizer import STEREO_PARAMS, StereoLocalizerNode
from msg_adapters.camera_info import camera_info_pair
from msg_adapters.estimates import diagnostic_values, pose_from_msg
from msg_adapters.keypoints import cloud_from_keypoints
from msg_adapters.maps import cloud_from_point_map, save_point_map_yaml
from msg_adapters.ranges import msg_from_range_reading
from msg_adapters.stamps import sec_to_stamp, stamp_to_ns

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")  # overflow on 1e300 inputs
SETTINGS = settings(
    max_examples=30,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
POSITION_TOL_M = 0.1
MIN_LANDMARKS = next(p.default for p in STEREO_PARAMS if p.name == "min_measurements")


@dataclass
class Recorder:
    """Wraps a node's publishers: every published certificate and pose is kept as a subscriber
    receives it (a copy through its serialisation: the node may refill a message object it
    published) and still sent."""

    certificates: list = field(default_factory=list)
    poses: list = field(default_factory=list)
    untrusted_poses: list = field(default_factory=list)  # poses whose certificate is not trusted

    def attach(self, node):
        for pub, store in ((node.certificate_pub, self.certificates), (node.pose_pub, self.poses)):
            real = pub.publish

            def publish(msg, real=real, store=store):
                copy = (  # the certificate is sent as its CDR bytes
                    deserialize_message(msg, DiagnosticArray)
                    if isinstance(msg, bytes)
                    else deserialize_message(serialize_message(msg), type(msg))
                )
                store.append(copy)
                if store is self.poses:
                    self._check_trusted(copy)
                real(msg)

            pub.publish = publish
        return self

    def _check_trusted(self, pose):
        """A pose on the robot topic must follow a trusted certificate of its stamp (the node
        publishes the certificate first)."""
        certs = [c for c in self.certificates if c.header.stamp == pose.header.stamp]
        if not certs or _values(certs[-1]).get("trusted") is not True:
            self.untrusted_poses.append(pose)

    def clear(self):
        self.certificates.clear()
        self.poses.clear()
        self.untrusted_poses.clear()


def callback(node, topic_suffix):
    """The callback a node registered for ``topic_suffix``, as ``deliver(msg)``: message info (a
    dict, no publication sequence number) is passed when the callback takes it."""
    subs = [s for s in node.subscriptions if s.topic_name.endswith("/" + topic_suffix)]
    assert len(subs) == 1, [s.topic_name for s in node.subscriptions]
    cb = subs[0].callback
    takes_info = len(inspect.signature(cb).parameters) == 2
    return (lambda msg: cb(msg, {})) if takes_info else cb


def _values(cert):
    return diagnostic_values(cert.status[0])


def assert_rejected(rec, stamp, needle=None):
    """One WARN/ERROR certificate for ``stamp``, not certified, with a reason; no pose."""
    certs = [c for c in rec.certificates if c.header.stamp == stamp]
    assert len(certs) == 1, f"{len(certs)} certificates for the stamp"
    status, values = certs[0].status[0], _values(certs[0])
    assert status.level in (DiagnosticStatus.WARN, DiagnosticStatus.ERROR)
    assert values["certified"] is False and values["reason"]
    assert "internal error" not in values["reason"], values["reason"]
    if needle is not None:
        assert needle in values["reason"].lower(), values["reason"]
    assert not [p for p in rec.poses if p.header.stamp == stamp]
    assert not rec.untrusted_poses, "an untrusted estimate reached the pose topic"
    return values


def assert_certified(rec, stamp, position):
    certs = [c for c in rec.certificates if c.header.stamp == stamp]
    assert len(certs) == 1
    assert certs[0].status[0].level == DiagnosticStatus.OK, certs[0].status[0].message
    poses = [p for p in rec.poses if p.header.stamp == stamp]
    assert len(poses) == 1
    got, _, _ = pose_from_msg(poses[0])
    assert np.linalg.norm(got - position) < POSITION_TOL_M
    assert not rec.untrusted_poses, "an untrusted estimate reached the pose topic"


# -- stereo node -------------------------------------------------------------------------------
SCENE = stereo_scene(seed=21, n=10, pixel_noise=0.1)


class StereoUnderTest:
    def __init__(self, tmp_path, **params):
        map_file = tmp_path / "landmarks.yaml"
        save_point_map_yaml(SCENE.landmarks, map_file)
        overrides = [
            Parameter(k, value=v) for k, v in {"map_file": str(map_file), **params}.items()
        ]
        self.h = NodeHarness(StereoLocalizerNode, parameter_overrides=overrides)
        self.node = self.h.node
        self.rec = Recorder().attach(self.node)
        self.on_keypoints = callback(self.node, "keypoints")
        self.process = next(iter(self.node.timers)).callback
        self.t = 100.0

    def next_stamp(self):
        self.t += 0.1
        return sec_to_stamp(self.t)

    def feed(self, msg):
        self.on_keypoints(msg)
        self.process()

    def good(self, stamp=None):
        return cloud_from_keypoints(SCENE.ids, SCENE.pixels, stamp=stamp or self.next_stamp())

    def assert_next_good_certified(self):
        msg = self.good()
        self.feed(msg)
        assert_certified(self.rec, msg.header.stamp, SCENE.pose.position)


@pytest.fixture(scope="module")
def stereo_node(tmp_path_factory):
    s = StereoUnderTest(tmp_path_factory.mktemp("stereo"))
    yield s
    s.h.close()


def _drop_field(msg, draw):
    name = draw(st.sampled_from([f.name for f in msg.fields]))
    msg.fields = [f for f in msg.fields if f.name != name]
    return name


def _retype_field(msg, draw):
    k = draw(st.integers(0, len(msg.fields) - 1))
    f = msg.fields[k]
    bad = [t for t in range(0, 12) if t not in ((5, 6) if f.name == "id" else (7, 8))]
    f.datatype = draw(st.sampled_from(bad))
    return "field"


def _count(msg, draw):
    msg.fields[draw(st.integers(0, len(msg.fields) - 1))].count = draw(st.sampled_from([0, 2, 7]))
    return "count"


def _offset(msg, draw):
    msg.fields[draw(st.integers(0, len(msg.fields) - 1))].offset = msg.point_step + draw(
        st.integers(0, 64)
    )
    return "point_step"


def _point_step(msg, draw):
    msg.point_step = draw(st.sampled_from([0, 1, msg.point_step - 1, msg.point_step + 4]))
    return None


def _truncate(msg, draw):
    data = bytes(msg.data)
    msg.data = data[: draw(st.integers(0, max(len(data) - 1, 0)))]
    return None


def _pad(msg, draw):
    msg.data = bytes(msg.data) + bytes(draw(st.integers(1, 40)))
    return "padded"


def _dims(msg, draw):
    msg.width = msg.width + draw(st.integers(1, 5))
    return None


def _row_step(msg, draw):
    msg.row_step = draw(st.integers(0, max(msg.row_step - 1, 0)))
    return "row_step"


def _height(msg, draw):
    msg.height = draw(st.sampled_from([0, 2, 3]))
    return None


def _rename(msg, draw):
    msg.fields[draw(st.integers(0, len(msg.fields) - 1))].name = "intensity"
    return "lacks field"


def _no_fields(msg, draw):
    msg.fields = []
    return "lacks field"


LAYOUT_FAULTS = {
    "drop_field": _drop_field,
    "retype_field": _retype_field,
    "count": _count,
    "offset": _offset,
    "point_step": _point_step,
    "truncate": _truncate,
    "pad": _pad,
    "width": _dims,
    "row_step": _row_step,
    "height": _height,
    "rename": _rename,
    "no_fields": _no_fields,
}


@st.composite
def malformed_cloud(draw):
    n = draw(st.integers(0, len(SCENE.ids)))
    msg = cloud_from_keypoints(
        SCENE.ids[:n], SCENE.pixels[:n], float_type=draw(st.sampled_from([np.float32, np.float64]))
    )
    kind = draw(st.sampled_from(sorted(LAYOUT_FAULTS)))
    needle = LAYOUT_FAULTS[kind](msg, draw)
    return kind, msg, needle


@SETTINGS
@given(case=malformed_cloud())
def test_malformed_keypoint_clouds_are_rejected_then_good_input_certified(stereo_node, case):
    kind, msg, needle = case
    n_points = msg.width * msg.height
    msg.header.stamp = stereo_node.next_stamp()
    stereo_node.rec.clear()
    stereo_node.feed(msg)
    values = assert_rejected(stereo_node.rec, msg.header.stamp)
    # a zero-point cloud with row_step 0 is still a valid (empty) cloud: rejected for having no
    # landmarks instead
    if needle and not (n_points == 0 and kind == "row_step"):
        assert needle in values["reason"] or "malformed" in values["reason"], values["reason"]
    stereo_node.assert_next_good_certified()


@st.composite
def bad_keypoint_values(draw):
    """A well-formed cloud whose values are bad: too few usable rows left for an estimate."""
    n = len(SCENE.ids)
    ids, px = SCENE.ids.copy(), SCENE.pixels.copy()
    n_keep_good = draw(st.integers(0, MIN_LANDMARKS - 1))
    bad_rows = draw(st.permutations(range(n)))[: n - n_keep_good]
    for row in bad_rows:
        fault = draw(st.sampled_from(["nan", "inf", "zero_disp", "neg_disp", "unknown", "drop"]))
        if fault == "nan":
            px[row, draw(st.integers(0, 2))] = np.nan
        elif fault == "inf":
            px[row, draw(st.integers(0, 2))] = draw(st.sampled_from([np.inf, -np.inf]))
        elif fault == "zero_disp":
            px[row, 2] = px[row, 0]
        elif fault == "neg_disp":
            px[row, 2] = px[row, 0] + draw(st.floats(0.01, 500.0))
        elif fault == "unknown":
            ids[row] = 50_000 + row
        else:
            ids[row] = -1  # marker: removed below
    keep = ids != -1
    dup = draw(st.booleans()) and keep.sum() >= 2
    ids, px = ids[keep], px[keep]
    if dup:
        ids[-1] = ids[0]
    return cloud_from_keypoints(ids, px, float_type=draw(st.sampled_from([np.float32, np.float64])))


@SETTINGS
@given(msg=bad_keypoint_values())
def test_bad_keypoint_values_are_rejected_then_good_input_certified(stereo_node, msg):
    msg.header.stamp = stereo_node.next_stamp()
    stereo_node.rec.clear()
    stereo_node.feed(msg)
    assert_rejected(stereo_node.rec, msg.header.stamp)
    stereo_node.assert_next_good_certified()


@pytest.fixture(scope="module")
def stereo_node_no_jump_rule(tmp_path_factory):
    """A stereo node whose forward-jump confirmation (max_stamp_jump_s) never applies: the
    backwards rule alone (the jump rule has tests of its own in test_hostile_inputs.py)."""
    s = StereoUnderTest(tmp_path_factory.mktemp("stereo_nojump"), max_stamp_jump_s=1e6)
    yield s
    s.h.close()


@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(offsets=st.lists(st.integers(-3_000_000_000, 3_000_000_000), min_size=2, max_size=8))
def test_stamps_going_backwards_are_rejected_and_counted(stereo_node_no_jump_rule, offsets):
    """Stamps in any order: an input older than the newest one handled is refused by name."""
    stereo_node = stereo_node_no_jump_rule
    base = stamp_to_ns(stereo_node.next_stamp()) + 10_000_000_000
    stereo_node.t = (base + max(offsets)) * 1e-9 + 1.0  # later tests start after this sequence
    newest = None
    before = stereo_node.node.counters["stamps_backwards"]
    expected_backwards = 0
    for off in offsets:
        ns = base + off
        stamp = sec_to_stamp(ns * 1e-9)
        ns = stamp_to_ns(stamp)
        stereo_node.rec.clear()
        stereo_node.feed(stereo_node.good(stamp))
        if newest is not None and ns < newest:
            expected_backwards += 1
            assert_rejected(stereo_node.rec, stamp, "backwards")
        else:
            assert_certified(stereo_node.rec, stamp, SCENE.pose.position)
            newest = ns
    assert stereo_node.node.counters["stamps_backwards"] - before == expected_backwards
    stereo_node.assert_next_good_certified()


@st.composite
def malformed_map_cloud(draw):
    msg = cloud_from_point_map(SCENE.landmarks)
    kind = draw(st.sampled_from(["drop_field", "truncate", "retype_field", "dup_ids", "nan"]))
    if kind in ("dup_ids", "nan"):
        pts = SCENE.landmarks.points.copy()
        ids = SCENE.landmarks.ids.astype(np.int32)
        if kind == "dup_ids":
            ids = ids.copy()
            ids[1] = ids[0]
        else:
            pts[draw(st.integers(0, len(pts) - 1)), draw(st.integers(0, 2))] = np.nan
        from msg_adapters.pointcloud import write_cloud

        msg = write_cloud({"id": ids, "x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2]})
    else:
        LAYOUT_FAULTS[kind](msg, draw)
    return msg


@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(msg=malformed_map_cloud())
def test_malformed_map_clouds_keep_no_map_then_a_good_map_serves(tmp_path_factory, msg):
    """A node waiting on the map topic refuses bad map clouds (WARN, map stays unset), answers
    keypoints with 'no landmark map yet', and serves once a good map arrives."""
    h = NodeHarness(StereoLocalizerNode)
    try:
        rec = Recorder().attach(h.node)
        on_map, on_kp = callback(h.node, "landmarks"), callback(h.node, "keypoints")
        msg.header.stamp = sec_to_stamp(1.0)
        on_map(msg)
        assert_rejected(rec, msg.header.stamp, "map cloud rejected")
        assert h.node.point_map is None
        kp = cloud_from_keypoints(SCENE.ids, SCENE.pixels, stamp=sec_to_stamp(2.0))
        on_kp(kp)
        next(iter(h.node.timers)).callback()
        assert_rejected(rec, kp.header.stamp, "no landmark map")
        on_map(cloud_from_point_map(SCENE.landmarks))
        good = cloud_from_keypoints(SCENE.ids, SCENE.pixels, stamp=sec_to_stamp(3.0))
        on_kp(good)
        next(iter(h.node.timers)).callback()
        assert_certified(rec, good.header.stamp, SCENE.pose.position)
    finally:
        h.close()


# -- missing / malformed intrinsics ------------------------------------------------------------
def _bad_camera_info(draw):
    left, right = camera_info_pair(CAMERA)
    kind = draw(st.sampled_from(["zero_P", "nan_P", "mismatch", "neg_baseline", "short_P"]))
    if kind == "zero_P":
        left.p = [0.0] * 12
    elif kind == "nan_P":
        p = list(right.p)
        p[draw(st.sampled_from([0, 2, 3, 5, 6]))] = math.nan
        right.p = p
    elif kind == "mismatch":
        p = list(right.p)
        p[0] *= 1.5
        right.p = p
    elif kind == "neg_baseline":
        p = list(right.p)
        p[3] = -p[3]
        right.p = p
    else:
        left.p = [CAMERA.fu] + [0.0] * 11  # uncalibrated: no fv
    return left, right


@settings(
    max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_missing_then_malformed_then_good_intrinsics(tmp_path_factory, data):
    map_file = tmp_path_factory.mktemp("ci") / "landmarks.yaml"
    save_point_map_yaml(SCENE.landmarks, map_file)
    params = {
        "map_file": str(map_file),
        "camera_info_left_topic": "left/camera_info",
        "camera_info_right_topic": "right/camera_info",
    }
    h = NodeHarness(
        StereoLocalizerNode, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]
    )
    try:
        rec = Recorder().attach(h.node)
        on_kp = callback(h.node, "keypoints")
        on_left, on_right = (
            callback(h.node, "left/camera_info"),
            callback(h.node, "right/camera_info"),
        )
        process = next(iter(h.node.timers)).callback
        kp = cloud_from_keypoints(SCENE.ids, SCENE.pixels, stamp=sec_to_stamp(1.0))
        on_kp(kp)
        process()
        assert_rejected(rec, kp.header.stamp, "no camera intrinsics")
        left, right = _bad_camera_info(data.draw)
        left.header.stamp = right.header.stamp = sec_to_stamp(1.5)
        on_left(left)
        on_right(right)
        assert_rejected(rec, right.header.stamp, "camera info rejected")
        kp = cloud_from_keypoints(SCENE.ids, SCENE.pixels, stamp=sec_to_stamp(2.0))
        on_kp(kp)
        process()
        assert_rejected(rec, kp.header.stamp, "no camera intrinsics")
        good_l, good_r = camera_info_pair(CAMERA)
        on_left(good_l)
        on_right(good_r)
        kp = cloud_from_keypoints(SCENE.ids, SCENE.pixels, stamp=sec_to_stamp(3.0))
        on_kp(kp)
        process()
        assert_certified(rec, kp.header.stamp, SCENE.pose.position)
    finally:
        h.close()


# -- range node --------------------------------------------------------------------------------
RSCENE = range_scene(seed=22, n_anchors=6, noise=0.005)


class RangeUnderTest:
    def __init__(self, tmp_path, **params):
        map_file = tmp_path / "anchors.yaml"
        save_point_map_yaml(RSCENE.anchors, map_file, key="anchors")
        params = {"map_file": str(map_file), **params}
        self.h = NodeHarness(
            RangeLocalizerNode,
            parameter_overrides=[Parameter(k, value=v) for k, v in params.items()],
        )
        self.node = self.h.node
        self.rec = Recorder().attach(self.node)
        self.on_range = callback(self.node, "ranges")
        self.t = 1000.0

    def window(self, ranges=None, ids=None, frames=None):
        """One range per entry at 1 ms spacing; the open window is flushed at the end."""
        ranges = RSCENE.ranges if ranges is None else ranges
        ids = RSCENE.anchors.ids if ids is None else ids
        self.t += 1.0
        stamp = None
        for k, (a, r) in enumerate(zip(ids, ranges)):
            msg = msg_from_range_reading(int(a), float(r), self.t + 1e-3 * k)
            if frames is not None and frames[k] is not None:
                msg.header.frame_id = frames[k]
            self.on_range(msg)
            stamp = msg.header.stamp
        self.node.flush()
        return stamp

    def assert_next_good_certified(self):
        self.rec.clear()
        stamp = self.window()
        assert_certified(self.rec, stamp, RSCENE.position)


@pytest.fixture(scope="module")
def range_node(tmp_path_factory):
    r = RangeUnderTest(tmp_path_factory.mktemp("range"))
    yield r
    r.h.close()


@st.composite
def bad_range_window(draw):
    """A window in which fewer than 4 readings are usable (rest: bad value or anchor)."""
    n = len(RSCENE.ranges)
    order = draw(st.permutations(range(n)))
    n_good = draw(st.integers(0, 3))
    ids = list(RSCENE.anchors.ids[order])
    r = list(RSCENE.ranges[order])
    frames = [None] * n
    for k in range(n_good, n):
        fault = draw(
            st.sampled_from(["nan", "inf", "zero", "negative", "unknown", "no_id", "drop"])
        )
        if fault == "nan":
            r[k] = math.nan
        elif fault == "inf":
            r[k] = draw(st.sampled_from([math.inf, -math.inf]))
        elif fault == "zero":
            r[k] = 0.0
        elif fault == "negative":
            r[k] = -draw(st.floats(1e-9, 1e9))
        elif fault == "unknown":
            ids[k] = 777 + k
        elif fault == "no_id":
            frames[k] = draw(st.sampled_from(["base_link", "", "anchor_", "uwb/tag"]))
        else:
            r[k] = None
    keep = [k for k in range(n) if r[k] is not None]
    return [ids[k] for k in keep], [r[k] for k in keep], [frames[k] for k in keep]


@SETTINGS
@given(window=bad_range_window())
def test_bad_range_windows_are_rejected_then_good_window_certified(range_node, window):
    ids, ranges, frames = window
    range_node.rec.clear()
    stamp = range_node.window(ranges, ids, frames)
    for cert in range_node.rec.certificates:
        values = _values(cert)
        assert values["certified"] is False and values["reason"]
        assert "internal error" not in values["reason"], values["reason"]
        assert cert.status[0].level in (DiagnosticStatus.WARN, DiagnosticStatus.ERROR)
    assert not range_node.rec.poses
    if stamp is not None and frames[-1] is None:
        # the window closed with a usable reading: its certificate names the shortage; a window
        # of readings to anchors outside the map never opens, and those are reported instead
        reasons = [_values(c)["reason"] for c in range_node.rec.certificates]
        assert any("need at least" in r or "not in the anchor map" in r for r in reasons)
    for cert in range_node.rec.certificates:
        if "anchor id" in _values(cert)["reason"]:
            assert cert.header.stamp in [
                sec_to_stamp(range_node.t + 1e-3 * k) for k in range(len(ids))
            ]
    range_node.assert_next_good_certified()


@settings(
    max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(huge=st.sampled_from([1e5, 1e9, 1e15, 1e100, 1e300, 1.7e308]), k=st.integers(0, 5))
def test_absurd_range_is_not_certified_as_the_true_position(range_node, huge, k):
    ranges = RSCENE.ranges.copy()
    ranges[k] = huge
    range_node.rec.clear()
    stamp = range_node.window(ranges)
    certs = [c for c in range_node.rec.certificates if c.header.stamp == stamp]
    assert len(certs) == 1
    values = _values(certs[0])
    assert "internal error" not in values["reason"]
    if values["certified"]:
        # a certificate is about the data: the certified position must fit the absurd data at
        # least as well as the true position does (eq 26)
        from autotight_ros.problems.range_only import range_cost
        from autotight_ros.types import RangeMeasurements

        got, _, _ = pose_from_msg(range_node.rec.poses[-1])
        meas = RangeMeasurements(anchors=RSCENE.anchors.points, ranges=ranges)
        assert range_cost(meas, got) <= range_cost(meas, RSCENE.position) * (1 + 1e-6)
    range_node.assert_next_good_certified()


@settings(
    max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(back=st.floats(1e-6, 9.99))  # beyond stamp_reset_s (10 s) the ordering restarts instead
def test_range_stamp_going_backwards_is_rejected(range_node, back):
    range_node.assert_next_good_certified()
    msg = msg_from_range_reading(
        int(RSCENE.anchors.ids[0]), float(RSCENE.ranges[0]), range_node.t - back
    )
    range_node.rec.clear()
    range_node.on_range(msg)
    assert_rejected(range_node.rec, msg.header.stamp, "backwards")
    range_node.assert_next_good_certified()
