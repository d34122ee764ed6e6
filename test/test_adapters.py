"""msg_adapters: round trips, layout validation of PointCloud2, YAML maps, ranges, camera info,
and the pose/certificate messages built from an Estimate."""

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from hypothesis import given, settings
from hypothesis import strategies as st
from sensor_msgs.msg import PointCloud2, PointField

from autotight_ros.types import Estimate, PointMap, Pose, StereoCamera
from msg_adapters.camera_info import camera_info_pair, stereo_camera_from_camera_info
from msg_adapters.errors import (
    AdapterError,
    CameraInfoError,
    CloudFormatError,
    MapFormatError,
    RangeFormatError,
)
from msg_adapters.estimates import (
    CERTIFICATE_KEYS,
    UNKNOWN_VARIANCE,
    CertificateMessages,
    diagnostic_array_from_estimate,
    diagnostic_values,
    pose_from_msg,
    pose_msg_from_estimate,
)
from msg_adapters.keypoints import cloud_from_keypoints, cloud_view_from_cdr, keypoints_from_cloud
from msg_adapters.maps import (
    cloud_from_point_map,
    load_point_map_yaml,
    point_map_from_cloud,
    point_map_to_yaml,
    save_point_map_yaml,
)
from msg_adapters.ranges import anchor_id_from_frame, msg_from_range_reading, range_reading_from_msg
from msg_adapters.stamps import sec_to_stamp, stamp_to_ns

RNG = np.random.default_rng(0)


def _pixels(n):
    return RNG.uniform(0, 640, size=(n, 4))


# -- keypoint clouds --------------------------------------------------------------------------
@pytest.mark.parametrize("float_type", [np.float32, np.float64])
@pytest.mark.parametrize("id_type", [np.int32, np.uint32])
def test_keypoint_round_trip(float_type, id_type):
    ids = np.array([3, 0, 17, 2**20])
    pixels = _pixels(4)
    msg = cloud_from_keypoints(
        ids,
        pixels,
        stamp=sec_to_stamp(12.5),
        frame_id="camera_left",
        float_type=float_type,
        id_type=id_type,
    )
    got_ids, got_pixels = keypoints_from_cloud(msg)
    np.testing.assert_array_equal(got_ids, ids)
    np.testing.assert_allclose(got_pixels, pixels.astype(float_type), rtol=0, atol=0)
    assert msg.header.frame_id == "camera_left" and msg.header.stamp.sec == 12
    assert msg.point_step == np.dtype(id_type).itemsize + 4 * np.dtype(float_type).itemsize


def test_empty_keypoint_cloud_is_valid_and_empty():
    ids, pixels = keypoints_from_cloud(cloud_from_keypoints([], np.zeros((0, 4))))
    assert ids.shape == (0,) and pixels.shape == (0, 4)


def test_nan_pixels_pass_through_unjudged():
    pixels = _pixels(2)
    pixels[1, 2] = np.nan
    msg = cloud_from_keypoints([1, 2], pixels)
    assert not msg.is_dense
    assert np.isnan(keypoints_from_cloud(msg)[1][1, 2])


def _good_cloud():
    return cloud_from_keypoints([1, 2, 3], _pixels(3))


def _replace_field(msg, name, **changes):
    fields = []
    for f in msg.fields:
        if f.name == name:
            f = PointField(
                name=changes.get("name", f.name),
                offset=changes.get("offset", f.offset),
                datatype=changes.get("datatype", f.datatype),
                count=changes.get("count", f.count),
            )
        fields.append(f)
    msg.fields = fields
    return msg


@pytest.mark.parametrize(
    "mutate, needle",
    [
        (
            lambda m: setattr(m, "fields", [f for f in m.fields if f.name != "v_r"]),
            "lacks field 'v_r'",
        ),
        (lambda m: _replace_field(m, "id", datatype=PointField.FLOAT32), "field 'id' is float32"),
        (lambda m: _replace_field(m, "u_l", datatype=PointField.INT16), "field 'u_l' is int16"),
        (lambda m: _replace_field(m, "u_l", count=2), "count 2"),
        (lambda m: setattr(m, "point_step", 12), "does not fit in point_step"),
        (lambda m: setattr(m, "data", bytes(m.data)[:-3]), "truncated"),
        (lambda m: setattr(m, "data", bytes(m.data) + b"\0"), "padded"),
        (lambda m: setattr(m, "width", m.width + 1), "row_step"),
        (lambda m: setattr(m, "fields", []), "no fields"),
    ],
)
def test_malformed_keypoint_clouds_raise_clear_errors(mutate, needle):
    msg = _good_cloud()
    mutate(msg)
    with pytest.raises(CloudFormatError, match=needle):
        keypoints_from_cloud(msg)


def test_big_endian_and_organised_cloud_with_row_padding():
    """Layout generality: a 2x2 big-endian cloud whose rows carry 4 bytes of padding."""
    ids = np.array([[5, 6], [7, 8]])
    pix = _pixels(4).reshape(2, 2, 4)
    rec = np.dtype(
        {
            "names": ["u_l", "v_l", "u_r", "v_r", "id"],
            "formats": [">f8"] * 4 + [">u4"],
            "offsets": [8, 16, 24, 32, 0],
            "itemsize": 40,
        }
    )
    rows = []
    for r in range(2):
        arr = np.zeros(2, dtype=rec)
        arr["id"] = ids[r]
        for k, name in enumerate(["u_l", "v_l", "u_r", "v_r"]):
            arr[name] = pix[r, :, k]
        rows.append(arr.tobytes() + b"\xff" * 4)
    msg = PointCloud2(
        height=2, width=2, is_bigendian=True, point_step=40, row_step=84, data=b"".join(rows)
    )
    msg.fields = [PointField(name="id", offset=0, datatype=PointField.UINT32, count=1)] + [
        PointField(name=n, offset=8 + 8 * k, datatype=PointField.FLOAT64, count=1)
        for k, n in enumerate(["u_l", "v_l", "u_r", "v_r"])
    ]
    got_ids, got_pix = keypoints_from_cloud(msg)
    np.testing.assert_array_equal(got_ids, ids.reshape(-1))
    np.testing.assert_array_equal(got_pix, pix.reshape(-1, 4))


@settings(max_examples=200, deadline=None)
@given(
    data=st.binary(max_size=200),
    width=st.integers(0, 10),
    point_step=st.integers(0, 40),
    row_step=st.integers(0, 400),
    height=st.integers(0, 3),
)
def test_arbitrary_cloud_bytes_give_arrays_or_cloud_format_errors(
    data, width, point_step, row_step, height
):
    msg = _good_cloud()
    msg.data, msg.width, msg.point_step, msg.row_step, msg.height = (
        data,
        width,
        point_step,
        row_step,
        height,
    )
    try:
        ids, pixels = keypoints_from_cloud(msg)
    except CloudFormatError:
        return
    assert len(ids) == len(pixels) == width * height


# -- maps -------------------------------------------------------------------------------------
def _map(n=5):
    return PointMap(ids=RNG.permutation(100)[:n], points=RNG.normal(size=(n, 3)))


@pytest.mark.parametrize("float_type", [np.float32, np.float64])
def test_map_cloud_round_trip(float_type):
    m = _map()
    got = point_map_from_cloud(cloud_from_point_map(m, float_type=float_type))
    np.testing.assert_array_equal(got.ids, m.ids)
    np.testing.assert_allclose(got.points, m.points.astype(float_type))


def test_map_cloud_with_duplicate_ids_or_missing_z_is_rejected():
    m = _map(3)
    dup = cloud_from_point_map(PointMap(ids=[1, 2, 3], points=np.zeros((3, 3))))
    raw = bytearray(dup.data)
    raw[dup.point_step : dup.point_step + 4] = raw[0:4]  # second id := first id
    dup.data = bytes(raw)
    with pytest.raises(MapFormatError, match="duplicate"):
        point_map_from_cloud(dup)
    msg = cloud_from_point_map(m)
    msg.fields = [f for f in msg.fields if f.name != "z"]
    with pytest.raises(CloudFormatError, match="lacks field 'z'"):
        point_map_from_cloud(msg)


@pytest.mark.parametrize("key", ["landmarks", "anchors"])
def test_yaml_map_round_trip(tmp_path, key):
    m = _map()
    path = tmp_path / "map.yaml"
    save_point_map_yaml(m, path, key=key)
    assert key in path.read_text()
    got = load_point_map_yaml(path)
    np.testing.assert_array_equal(got.ids, m.ids)
    np.testing.assert_array_equal(got.points, m.points)


@pytest.mark.parametrize(
    "text, needle",
    [
        ("landmarks: [{id: 1, xyz: [0, 0]}]", "3 numbers"),
        ("landmarks: [{id: 1.5, xyz: [0, 0, 0]}]", "integer"),
        ("landmarks: [{id: true, xyz: [0, 0, 0]}]", "integer"),
        ("landmarks: [{id: 1, xyz: [0, 0, 0]}, {id: 1, xyz: [1, 1, 1]}]", "duplicate"),
        ("landmarks: [{id: 1, xyz: [0, .nan, 0]}]", "non-finite"),
        ("landmarks: [{id: 1, xyz: [0, 0, 0], extra: 2}]", "exactly 'id' and 'xyz'"),
        ("landmarks: [{id: 1, xyz: [0, 0, 0]}]\nanchors: []", "exactly one"),
        ("points: []", "exactly one"),
        ("- 1\n- 2", "top level"),
        ("landmarks: [{id: 1, xyz: [0, 0, 0]", "not valid YAML"),
        ("landmarks: !!python/object/apply:os.system ['true']", "not valid YAML"),
    ],
)
def test_bad_yaml_maps_name_the_problem(tmp_path, text, needle):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(MapFormatError, match=needle) as err:
        load_point_map_yaml(path)
    assert str(path) in str(err.value)


def test_missing_map_file_is_a_map_format_error(tmp_path):
    with pytest.raises(MapFormatError, match="cannot read map file"):
        load_point_map_yaml(tmp_path / "nope.yaml")


def test_yaml_text_is_readable_by_hand():
    text = point_map_to_yaml(PointMap(ids=[3], points=[[1.0, 2.0, 0.5]]))
    assert "id: 3" in text and "xyz: [1.0, 2.0, 0.5]" in text


# -- ranges -----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "frame, anchor", [("3", 3), ("anchor_3", 3), ("uwb/anchor12", 12), (" anchor_7 ", 7)]
)
def test_anchor_id_from_frame(frame, anchor):
    assert anchor_id_from_frame(frame) == anchor


@pytest.mark.parametrize("frame", ["", "anchor", "anchor_3b", "map"])
def test_frame_without_anchor_id_is_rejected(frame):
    with pytest.raises(RangeFormatError, match="anchor id"):
        anchor_id_from_frame(frame)


def test_range_round_trip():
    msg = msg_from_range_reading(4, 3.25, 100.123456789, variance=0.01, max_range=50.0)
    reading = range_reading_from_msg(msg)
    assert reading.anchor_id == 4 and reading.range == pytest.approx(3.25)
    assert reading.stamp_ns == 100_123_456_789 == stamp_to_ns(msg.header.stamp)
    assert reading.variance == pytest.approx(0.01) and reading.within_limits
    msg.range = 60.0
    assert not range_reading_from_msg(msg).within_limits


# -- camera info ------------------------------------------------------------------------------
def test_camera_info_round_trip_and_baseline_from_right_projection():
    cam = StereoCamera(
        fu=480.0, fv=470.0, cu=320.5, cv=240.25, baseline=0.12, sigma_u=0.7, sigma_v=0.9
    )
    left, right = camera_info_pair(cam)
    assert right.p[3] == pytest.approx(-480.0 * 0.12)
    got = stereo_camera_from_camera_info(left, right, 0.7, 0.9)
    for name in ("fu", "fv", "cu", "cv", "baseline", "sigma_u", "sigma_v"):
        assert getattr(got, name) == pytest.approx(getattr(cam, name), rel=1e-12)


def test_camera_info_errors():
    cam = StereoCamera(fu=480.0, fv=470.0, cu=320.0, cv=240.0, baseline=0.12)
    left, right = camera_info_pair(cam)
    with pytest.raises(CameraInfoError, match="uncalibrated"):
        stereo_camera_from_camera_info(type(left)(), right)
    bad = list(right.p)
    bad[3] = +10.0
    right.p = bad
    with pytest.raises(CameraInfoError, match="baseline"):
        stereo_camera_from_camera_info(left, right)
    left2, right2 = camera_info_pair(cam)
    p = list(right2.p)
    p[2] = 330.0
    right2.p = p
    with pytest.raises(CameraInfoError, match="rectified pair"):
        stereo_camera_from_camera_info(left2, right2)


# -- estimates --------------------------------------------------------------------------------
def _quat_to_matrix(x, y, z, w):
    """Textbook unit-quaternion rotation matrix (independent of the adapter's conversion)."""
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else -q


def test_pose_message_from_stereo_estimate():
    rng = np.random.default_rng(1)
    C, t = _rotation(rng), rng.normal(size=3)
    cov = np.diag(np.arange(1.0, 7.0))
    cov[0, 5] = cov[5, 0] = 0.25
    est = Estimate(status="certified", certified=True, pose=Pose(C=C, t=t), covariance=cov)
    stamp = sec_to_stamp(42.000000123)
    msg = pose_msg_from_estimate(est, stamp, "map")
    assert msg.header.frame_id == "map" and msg.header.stamp == stamp
    p = msg.pose.pose.position
    np.testing.assert_allclose([p.x, p.y, p.z], C.T @ t, atol=1e-12)
    o = msg.pose.pose.orientation
    assert math.isclose(o.x**2 + o.y**2 + o.z**2 + o.w**2, 1.0)
    np.testing.assert_allclose(_quat_to_matrix(o.x, o.y, o.z, o.w), C.T, atol=1e-12)
    flat = np.asarray(msg.pose.covariance)
    assert flat[5] == 0.25 and flat[30] == 0.25 and flat[7] == 2.0
    position, rotation, got_cov = pose_from_msg(msg)
    np.testing.assert_allclose(rotation, C.T, atol=1e-12)
    np.testing.assert_array_equal(got_cov, cov)


def test_pose_message_from_range_estimate_has_unknown_orientation():
    cov = np.diag([0.01, 0.02, 0.03])
    est = Estimate(status="not_certified", position=np.array([1.0, 2.0, 3.0]), covariance=cov)
    msg = pose_msg_from_estimate(est, sec_to_stamp(1.0), "map")
    o = msg.pose.pose.orientation
    assert (o.x, o.y, o.z, o.w) == (0.0, 0.0, 0.0, 1.0)
    full = np.asarray(msg.pose.covariance).reshape(6, 6)
    np.testing.assert_array_equal(full[:3, :3], cov)
    np.testing.assert_array_equal(np.diag(full)[3:], UNKNOWN_VARIANCE)


@pytest.mark.parametrize("status", ["invalid_input", "solver_error"])
def test_no_pose_message_for_failed_estimates(status):
    est = Estimate(status=status, position=np.zeros(3), reason="x")
    assert pose_msg_from_estimate(est, sec_to_stamp(1.0), "map") is None


@pytest.mark.parametrize(
    "status, level",
    [
        ("certified", DiagnosticStatus.OK),
        ("not_certified", DiagnosticStatus.WARN),
        ("invalid_input", DiagnosticStatus.WARN),
        ("solver_error", DiagnosticStatus.ERROR),
    ],
)
def test_certificate_diagnostic(status, level):
    est = Estimate(
        status=status,
        certified=status == "certified",
        method="sdp",
        svr=2.5e7,
        rdg=1e-6,
        cost=0.5,
        dual_cost=0.4999,
        n_measurements=9,
        reason="" if status == "certified" else "because",
        timings={"total": 3.5, "sdp": 3.0},
    )
    stamp = sec_to_stamp(7.5)
    arr = diagnostic_array_from_estimate(
        est, stamp, "stereo_localizer", "map", extra={"dropped_overload": 4}
    )
    assert arr.header.stamp == stamp and len(arr.status) == 1
    status_msg = arr.status[0]
    assert status_msg.level == level
    values = diagnostic_values(status_msg)
    assert set(CERTIFICATE_KEYS) <= set(values)
    assert values["certified"] is (status == "certified")
    assert values["svr"] == pytest.approx(2.5e7) and values["n_measurements"] == 9
    assert values["solve_ms"] == pytest.approx(3.5) and values["sdp_ms"] == pytest.approx(3.0)
    assert values["dropped_overload"] == 4 and values["method"] == "sdp"
    if status != "certified":
        assert "because" in status_msg.message and values["reason"] == "because"


def _varied_certificate(k: int, rng, reason: str):
    """(estimate, extra) number ``k`` of a sequence that changes status, scalar types, extra keys."""
    status = ("certified", "not_certified", "invalid_input", "solver_error")[k % 4]
    est = Estimate(
        status=status,
        certified=status == "certified",
        consistent=(None, True, False)[k % 3],
        method="local_certify/family_newton",
        svr=float(rng.uniform(1e5, 1e9)),
        rdg=np.float64(rng.uniform(0, 1e-6)),
        cost=float(rng.normal()),
        n_measurements=int(k),
        outlier_ids=list(range(k % 3)),
        reason=reason,
        timings={"total": 1.5, "local": np.float32(0.25)} if k % 5 else {},
    )
    return est, {"pose_output": "published", f"counter_{k % 7}": k, "flag": np.bool_(k % 2)}


def test_refilled_certificate_equals_a_fresh_one_message_after_message():
    """CertificateMessages.build gives the message of diagnostic_array_from_estimate, each time,
    through changing statuses, numpy / python scalars, new and vanishing extra keys (serialised:
    what a subscriber receives)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import serialize_message

    builder = CertificateMessages()
    rng = np.random.default_rng(3)
    for k in range(40):
        est, extra = _varied_certificate(k, rng, "" if k % 2 else f"reason {k}")
        stamp = sec_to_stamp(1.0 + k)
        built = builder.build(est, stamp, "/stereo_localizer", "map", extra=extra)
        fresh = diagnostic_array_from_estimate(est, stamp, "/stereo_localizer", "map", extra)
        assert isinstance(built, DiagnosticArray)
        assert serialize_message(built) == serialize_message(fresh)


def test_serialized_certificate_is_the_message_a_subscriber_gets():
    """CertificateMessages.serialized: CDR bytes that rclpy deserialises to the message of
    diagnostic_array_from_estimate (every field), of the length rclpy's own serialisation has,
    through changing statuses, scalars, extra keys and texts (unicode, empty); a text with an
    embedded NUL gets the message itself (rosidl cuts such a string)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message, serialize_message

    builder = CertificateMessages()
    rng = np.random.default_rng(4)
    reasons = ["", "r", "ab", "abc", "abcd", "é ünïcode ✓ 日本", "x" * 200, "nul \x00 inside"]
    kinds = {"bytes": 0, "message": 0}
    for k in range(64):
        est, extra = _varied_certificate(k, rng, reasons[k % len(reasons)])
        stamp = sec_to_stamp(1.0 + 0.37 * k)
        name = ("/stereo_localizer", "/ns/stereo_localizer_ß")[k % 2]
        out = builder.serialized(est, stamp, name, ("map", "")[k % 3 == 0], extra=extra)
        fresh = diagnostic_array_from_estimate(est, stamp, name, ("map", "")[k % 3 == 0], extra)
        if isinstance(out, bytes):
            kinds["bytes"] += 1
            assert deserialize_message(out, DiagnosticArray) == fresh
            assert len(out) == len(serialize_message(fresh))
        else:
            kinds["message"] += 1
            assert "\x00" in est.reason and out == fresh
    assert kinds["bytes"] and kinds["message"], kinds


def _keypoints_or_error(msg):
    try:
        ids, px = keypoints_from_cloud(msg)
    except CloudFormatError as err:
        return str(err)
    return ids.tobytes(), ids.dtype.str, px.tobytes()


@settings(max_examples=150, deadline=None)
@given(
    n=st.integers(0, 30),
    float_type=st.sampled_from([np.float32, np.float64]),
    id_type=st.sampled_from([np.int32, np.uint32]),
    frame_id=st.text(max_size=12),
    with_points=st.booleans(),
    sec=st.integers(-(2**31), 2**31 - 1),
    nanosec=st.integers(0, 2**32 - 1),
    bigendian=st.booleans(),
    height=st.sampled_from([None, 0, 2]),
    dense=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_cdr_view_reads_what_rclpy_deserialises(
    n, float_type, id_type, frame_id, with_points, sec, nanosec, bigendian, height, dense, seed
):
    """cloud_view_from_cdr on serialize_message bytes: the stamp, layout members and the
    keypoints (or the layout error) of deserialize_message, over field types, frame ids (any
    unicode), points fields, byte order flag, organised / empty clouds; truncated buffers are
    refused (None) or give the same."""
    from rclpy.serialization import deserialize_message, serialize_message

    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(n, 3)) if with_points else None
    msg = cloud_from_keypoints(
        rng.integers(0, 1000, n), rng.uniform(-1e3, 1e3, (n, 4)), float_type=float_type,
        id_type=id_type, frame_id=frame_id, points=pts,
    )  # fmt: skip
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    msg.is_bigendian, msg.is_dense = bigendian, dense
    if height is not None:
        msg.height = height
    data = serialize_message(msg)
    ref = deserialize_message(data, PointCloud2)
    view = cloud_view_from_cdr(data)
    assert view is not None
    assert view.header.stamp == ref.header.stamp and view.header.frame_id == ref.header.frame_id
    for name in ("height", "width", "is_bigendian", "point_step", "row_step", "is_dense"):
        assert getattr(view, name) == getattr(ref, name), name
    assert [(f.name, f.offset, f.datatype, f.count) for f in view.fields] == [
        (f.name, f.offset, f.datatype, f.count) for f in ref.fields
    ]
    assert bytes(view.data) == bytes(ref.data)
    assert _keypoints_or_error(view) == _keypoints_or_error(ref)
    cut = int(rng.integers(0, len(data)))
    short_view = cloud_view_from_cdr(data[:cut])
    if short_view is not None:  # only padding cut: then it is the same message
        assert _keypoints_or_error(short_view) == _keypoints_or_error(ref)


def test_cdr_view_refuses_what_it_does_not_read():
    """Big-endian encapsulation, a bool byte that is not 0/1, garbage: None (rclpy decides)."""
    from rclpy.serialization import serialize_message

    data = bytearray(serialize_message(cloud_from_keypoints([1, 2], np.ones((2, 4)))))
    assert cloud_view_from_cdr(bytes(data)) is not None
    assert cloud_view_from_cdr(bytes([0, 0]) + bytes(data[2:])) is None
    bad = bytearray(data)
    bad[-1] = 7  # is_dense
    assert cloud_view_from_cdr(bytes(bad)) is None
    assert cloud_view_from_cdr(b"") is None and cloud_view_from_cdr(b"\x00\x01\x00\x00") is None


def test_adapter_errors_are_value_errors():
    assert issubclass(AdapterError, ValueError)


def test_pose_quaternion_matches_scipy_on_random_and_half_turn_rotations():
    from scipy.spatial.transform import Rotation

    from msg_adapters.estimates import quaternion_xyzw

    rng = np.random.default_rng(13)
    mats = list(Rotation.random(300, random_state=rng).as_matrix())
    axes = rng.normal(size=(100, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    mats += list(Rotation.from_rotvec(axes * (np.pi - rng.uniform(0, 1e-6, (100, 1)))).as_matrix())
    mats += [np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0])]
    for R in mats:
        q = np.array(quaternion_xyzw(R))
        assert abs(np.linalg.norm(q) - 1.0) < 1e-12
        # same rotation (q and -q are the same); checked by scipy, which shares no code with it
        assert np.allclose(Rotation.from_quat(q).as_matrix(), R, atol=1e-9)
