"""Where the node's closed-loop round trip goes: ``python -m benchmarks.profile_node``.

Runs the closed loop of ``benchmarks/node_cases.py`` (one cloud in flight) with wall-clock
accumulators (``time.perf_counter``, ~1 us each) around the pieces of one round trip: every
``Publisher.publish`` (serialisation + DDS write, per topic), the node's keypoint callback and
inside it the cloud parsing, the estimator, the certificate / pose messages and the frame outputs,
and the driver's own callbacks. What is left of the round trip is the executor (wait, take =
DDS read + deserialisation, dispatch) and the transport; ``serialization_us`` gives the pure
(de)serialisation cost of the messages (``rclpy.serialization``) for scale. Prints microseconds
per round trip; ``--executor events|single_threaded|waitset`` picks the executor (default: all).
``--callback-ab POSES``: the keypoint callback alone, its reference paths against the shipped
ones, interleaved (CPU time, so that the two compare on a loaded machine). ``--floor``: the
closed loop with the solve replaced by canned answers (what rclpy and the driver cost alone).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections import defaultdict
from collections.abc import Callable
from contextlib import contextmanager

from autotight_ros.nodes.executors import EXECUTORS

from .config import SuiteConfig

#: the node's stages as printed, in nesting order (labels of ``_patched``)
STAGE_ORDER = (
    "node keypoint callback (all below)",
    "  parse PointCloud2 -> ids, pixels",
    "  localize (all below)",
    "    front end (map lookup, triangulation)",
    "    estimator (certified solve)",
    "    trust (assess_stereo, with below)",
    "      pixel-space check",
    "  build pose msg",
    "  build certificate (CDR bytes)",
    "  frame outputs (odometry, path, markers, tf)",
    "  log",
)


class Accumulator:
    """Seconds and calls per label; :meth:`wrap` times a function under a label. Labels that
    start with a space (stages inside the node's keypoint callback, :data:`STAGE_ORDER`) count
    only inside that callback (not, e.g., the node's kernel warm-up at start)."""

    def __init__(self, clock: Callable[[], float] = time.perf_counter) -> None:
        self.clock = clock
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self.inside = 0  # depth of the keypoint callback (STAGE_ORDER[0]) being timed

    def wrap(self, label: str | Callable, fn: Callable) -> Callable:
        def timed(*args, **kwargs):
            name = label(*args) if callable(label) else label
            outer = name == STAGE_ORDER[0]
            if name.startswith(" ") and not self.inside:
                return fn(*args, **kwargs)
            self.inside += outer
            t0 = self.clock()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds[name] += self.clock() - t0
                self.calls[name] += 1
                self.inside -= outer

        return timed


@contextmanager
def _patched(acc: Accumulator):
    """Install the accumulators; restore every patched attribute on exit."""
    import inspect

    import rclpy.node
    import rclpy.publisher

    from autotight_ros.estimators import pixel_consistency, trust
    from autotight_ros.estimators.stereo import StereoLocalizer
    from autotight_ros.estimators.wahba import WahbaEstimator
    from autotight_ros.nodes import frame_outputs, localizer_base, stereo_localizer
    from msg_adapters.estimates import CertificateMessages

    patches = [
        (
            rclpy.publisher.Publisher,
            "publish",
            lambda f: acc.wrap(lambda self, *a: f"publish {self.topic_name.rsplit('/', 1)[-1]}", f),
        ),
        (
            stereo_localizer.StereoLocalizerNode,
            "_on_keypoints",
            lambda f: acc.wrap("node keypoint callback (all below)", f),
        ),
        (
            stereo_localizer,
            "keypoints_from_cloud",
            lambda f: acc.wrap("  parse PointCloud2 -> ids, pixels", f),
        ),
        (StereoLocalizer, "localize", lambda f: acc.wrap("  localize (all below)", f)),
        (
            StereoLocalizer,
            "_measurements",
            lambda f: acc.wrap("    front end (map lookup, triangulation)", f),
        ),
        (WahbaEstimator, "estimate", lambda f: acc.wrap("    estimator (certified solve)", f)),
        (trust, "assess_stereo", lambda f: acc.wrap("    trust (assess_stereo, with below)", f)),
        (pixel_consistency, "refine", lambda f: acc.wrap("      pixel-space check", f)),
        (
            CertificateMessages,
            "serialized",
            lambda f: acc.wrap("  build certificate (CDR bytes)", f),
        ),
        (localizer_base, "pose_msg_from_estimate", lambda f: acc.wrap("  build pose msg", f)),
        (
            frame_outputs.FrameOutputs,
            "publish",
            lambda f: acc.wrap("  frame outputs (odometry, path, markers, tf)", f),
        ),
        (localizer_base.LocalizerNode, "_log", lambda f: acc.wrap("  log", f)),
    ]

    def timed_subscription(f):
        def create_subscription(self, msg_type, topic, callback, *args, **kwargs):
            if (
                len(inspect.signature(callback).parameters) == 1
                and self.get_name() != "stereo_localizer"
            ):
                callback = acc.wrap(f"driver callback {topic}", callback)
            return f(self, msg_type, topic, callback, *args, **kwargs)

        return create_subscription

    patches.append((rclpy.node.Node, "create_subscription", timed_subscription))
    saved = [(owner, name, getattr(owner, name)) for owner, name, _ in patches]
    try:
        for owner, name, make in patches:
            setattr(owner, name, make(getattr(owner, name)))
        yield
    finally:
        for owner, name, original in saved:
            setattr(owner, name, original)


def serialization_us(repeats: int = 2000) -> dict[str, float]:
    """Microseconds to serialise + deserialise the keypoint cloud and a certificate message."""
    import numpy as np
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import PointCloud2

    from autotight_ros.types import Estimate, Status
    from msg_adapters.estimates import diagnostic_array_from_estimate
    from msg_adapters.keypoints import cloud_from_keypoints
    from msg_adapters.stamps import sec_to_stamp

    rng = np.random.default_rng(0)
    cloud = cloud_from_keypoints(np.arange(20), rng.uniform(0, 600, (20, 4)), float_type=np.float64)
    cert = diagnostic_array_from_estimate(
        Estimate(status=Status.INVALID_INPUT, reason="x"),
        sec_to_stamp(1.0),
        name="/stereo_localizer",
        extra={f"counter_{k}": k for k in range(8)},
    )
    out = {}
    for name, msg, kind in (
        ("PointCloud2 (20 keypoints)", cloud, PointCloud2),
        ("certificate DiagnosticArray", cert, DiagnosticArray),
    ):
        data = serialize_message(msg)
        t0 = time.perf_counter()
        for _ in range(repeats):
            serialize_message(msg)
        t1 = time.perf_counter()
        for _ in range(repeats):
            deserialize_message(data, kind)
        t2 = time.perf_counter()
        out[f"serialize {name}"] = (t1 - t0) / repeats * 1e6
        out[f"deserialize {name}"] = (t2 - t1) / repeats * 1e6
    return out


def profile(
    executor: str,
    seconds: float,
    overrides: dict | None = None,
    reference: bool = False,
    cpu: bool = False,
) -> str:
    from contextlib import nullcontext

    from .node_cases import node_benchmark

    acc = Accumulator(time.thread_time if cpu else time.perf_counter)
    cfg = dataclasses.replace(SuiteConfig(), node_seconds=seconds, node_latency_samples=10)
    with reference_paths() if reference else nullcontext(), _patched(acc):
        t0 = time.perf_counter()
        result = node_benchmark(
            cfg, log=lambda _m: None, node_overrides=overrides, executor=executor
        )
        wall = time.perf_counter() - t0
    hz = result["node_throughput_hz"]
    lat = result["node_latency_ms"]
    rounds = acc.calls["node keypoint callback (all below)"] or 1
    lines = [
        f"executor {executor}{' (reference paths)' if reference else ''}: {hz:.0f} certified "
        "poses/s, publish->pose p50 "
        f"{lat['p50']:.3f} ms; {rounds} round trips in {wall:.1f} s (incl. start-up)",
        f"  {'stage' + (' (CPU time of the thread)' if cpu else ''):46s} {'us/round trip':>13s} "
        f"{'calls/round':>11s}",
    ]
    for name in sorted(
        acc.seconds,
        key=lambda n: (
            not n.startswith(("node", "  ")),
            STAGE_ORDER.index(n) if n in STAGE_ORDER else -1,  # stages in nesting order
            n,
        ),
    ):
        lines.append(
            f"  {name:46s} {acc.seconds[name] / rounds * 1e6:13.1f} "
            f"{acc.calls[name] / rounds:11.2f}"
        )
    lines.append(f"  {'round trip (1 / throughput)':46s} {1e6 / hz:13.1f}")
    return "\n".join(lines)


@contextmanager
def reference_paths():
    """The stereo node on its reference paths: rclpy deserialisation of the keypoint cloud, the
    step-wise pixel-space check, a fresh certificate message per pose serialised by rclpy (what
    the compiled / refilled / hand-serialised paths must equal bit for bit)."""
    import numpy as np

    from autotight_ros.estimators import pixel_consistency as pc
    from autotight_ros.nodes import stereo_localizer
    from msg_adapters.estimates import CertificateMessages, diagnostic_array_from_estimate

    def stepwise(camera, landmarks, pixels, pose, max_iterations=pc.MAX_ITERATIONS, **kw):
        m = np.ascontiguousarray(np.asarray(landmarks, dtype=float).reshape(-1, 3))
        px = np.ascontiguousarray(np.asarray(pixels, dtype=float).reshape(-1, 4))
        return pc._refine_stepwise(
            camera,
            m,
            px,
            pose,
            max_iterations,
            kw.get("restart_above", float("inf")),  # pc.refine's defaults (the twin fit)
            kw.get("delta", 0.0),
        )

    def fresh(_self, *args, **kwargs):
        return diagnostic_array_from_estimate(*args, **kwargs)

    saved = (pc.refine, stereo_localizer.cloud_view_from_cdr, CertificateMessages.serialized)
    pc.refine, stereo_localizer.cloud_view_from_cdr = stepwise, lambda _b: None
    CertificateMessages.serialized = fresh  # type: ignore[method-assign,assignment]
    try:
        yield
    finally:
        pc.refine, stereo_localizer.cloud_view_from_cdr, CertificateMessages.serialized = saved


@contextmanager
def canned_answers():
    """The stereo node's solve replaced by the least a round trip needs: the certificate of one
    certified pose (CDR bytes, built once) and its pose message, restamped with the input's
    stamp and published; what the closed loop then measures is the floor of the transport,
    the executor (wait, take) and the driver, with no estimator and no message building."""
    import numpy as np
    from rclpy.serialization import serialize_message

    from autotight_ros.nodes import stereo_localizer
    from autotight_ros.types import Estimate, Pose, Status
    from msg_adapters.estimates import CertificateMessages, pose_msg_from_estimate
    from msg_adapters.stamps import sec_to_stamp

    est = Estimate(
        status=Status.CERTIFIED,
        certified=True,
        consistent=True,
        method="local_certify",
        pose=Pose(C=np.eye(3), t=np.zeros(3)),
        covariance=np.eye(6),
    )
    stamp = sec_to_stamp(1.0)
    cert = CertificateMessages().serialized(est, stamp, "/stereo_localizer", "map")
    pose = serialize_message(pose_msg_from_estimate(est, stamp, "map"))
    assert isinstance(cert, bytes)

    def solve(node, raw):  # the input's stamp: bytes 4..12 of the CDR (after encapsulation)
        st = bytes(raw[4:12])
        node.certificate_pub.publish(cert[:4] + st + cert[12:])
        node.pose_pub.publish(pose[:4] + st + pose[12:])

    saved = stereo_localizer.StereoLocalizerNode._solve_now
    stereo_localizer.StereoLocalizerNode._solve_now = solve  # type: ignore[method-assign]
    try:
        yield
    finally:
        stereo_localizer.StereoLocalizerNode._solve_now = saved  # type: ignore[method-assign]


def floor(executor: str, seconds: float) -> str:
    """Closed-loop rate and latency with :func:`canned_answers` (the per-message floor)."""
    from .node_cases import node_benchmark

    cfg = dataclasses.replace(SuiteConfig(), node_seconds=seconds, node_latency_samples=10)
    with canned_answers():
        result = node_benchmark(cfg, log=lambda _m: None, executor=executor)
    hz, lat = result["node_throughput_hz"], result["node_latency_ms"]
    return (
        f"executor {executor}, canned answers (no solve, no message building): {hz:.0f} "
        f"round trips/s ({1e6 / hz:.0f} us each), publish->pose p50 {lat['p50']:.3f} ms"
    )


def paths_ab(rounds: int = 20) -> str:
    """CPU microseconds per frame of each per-pose path the node replaced, the old path
    (still in the code) against the shipped one, alternating on the benchmark scene (20
    frames): the pixel-space check (old: a frame whose twin is near pi away reruns the
    step-wise path), the certificate (old: the refilled message serialised by rclpy, as
    ``Publisher.publish`` does), the frame's map lookups (old: two) and the path pose of a
    trusted pose (old: built for every one; now only when a path is published)."""
    import numpy as np
    from rclpy.serialization import serialize_message

    from autotight_ros.estimators import pixel_consistency as pc
    from autotight_ros.estimators import trust
    from autotight_ros.estimators.stereo import StereoLocalizer
    from autotight_ros.kernels import pixel_refine as kr
    from autotight_ros.types import PointMap
    from msg_adapters.estimates import CertificateMessages, pose_msg_from_estimate
    from msg_adapters.frames import path_pose
    from msg_adapters.stamps import sec_to_stamp

    from .config import WAHBA_LANDMARKS
    from .instances import stereo_instances
    from .node_cases import NODE_INSTANCES

    ids = np.arange(WAHBA_LANDMARKS)
    stamp = sec_to_stamp(1.0)
    extra = {"radius_frame": "camera_left_optical", "pose_output": "published"}
    extra.update({f"counter_{k}": k for k in range(6)})  # the node's counters
    frames = []
    for inst in stereo_instances(SuiteConfig().seed + 7, NODE_INSTANCES, WAHBA_LANDMARKS):
        loc = StereoLocalizer(inst.camera, PointMap(ids=ids, points=inst.meas.landmarks))
        est = loc.localize(ids, inst.pixels)
        m, px = np.ascontiguousarray(inst.meas.landmarks), np.ascontiguousarray(inst.pixels)
        bound = trust.chi2_bound(4 * len(m) - 6, loc.config.consistency_level)
        delta = trust.confidence_delta(loc.config.consistency_level, trust.POSE_PARAMETERS)
        frames.append((loc, m, px, est, bound, delta, pose_msg_from_estimate(est, stamp, "map")))

    def check_old(loc, m, px, est, bound, delta, _msg):
        cam, pose = loc.camera, est.pose
        code = kr.consistency_fit(
            m, px, np.ascontiguousarray(pose.C), np.ascontiguousarray(pose.position),
            *pc._camera_args(cam), pc.pixel_information(cam), pc.MAX_ITERATIONS, pc.STEP_TOL,
            pc.COST_RTOL, float(bound), float(delta), pc._SEGMENT_PROBES,
        )[0]  # fmt: skip
        if code != kr.FUSED_DONE:
            pc._refine_stepwise(cam, m, px, pose, pc.MAX_ITERATIONS, bound, delta)

    def check_new(loc, m, px, est, bound, delta, _msg):
        pc.refine(loc.camera, m, px, est.pose, restart_above=bound, delta=delta)

    old_cert, new_cert = CertificateMessages(), CertificateMessages()
    cases = {
        "pixel-space check": (check_old, check_new),
        "certificate build + serialisation": (
            lambda *f: serialize_message(old_cert.build(f[3], stamp, "/n", "map", extra)),
            lambda *f: new_cert.serialized(f[3], stamp, "/n", "map", extra),
        ),
        "map lookups of the frame": (
            lambda *f: (f[0].map.lookup(ids), f[0].map.lookup(ids)),
            lambda *f: (f[0].map_lookup(ids), f[0].map_lookup(ids)),
        ),
        "path pose of a trusted pose (no path subscriber)": (
            lambda *f: path_pose(f[6]),
            lambda *f: None,
        ),
    }
    times: dict[str, dict[str, list[float]]] = {k: {"old": [], "new": []} for k in cases}
    for r in range(rounds + 2):  # the first two rounds warm both up
        for name, (old, new) in cases.items():
            for which, fn in (("old", old), ("new", new))[:: 1 if r % 2 else -1]:
                t0 = time.thread_time()
                for f in frames:
                    fn(*f)
                if r >= 2:
                    times[name][which].append((time.thread_time() - t0) / len(frames) * 1e6)
    lines = [f"CPU us per frame, old path / shipped path, median of {rounds} rounds:"]
    for name, t in times.items():
        o, n = float(np.median(t["old"])), float(np.median(t["new"]))
        lines.append(f"  {name:50s} {o:8.1f} {n:8.1f}  saved {o - n:7.1f}")
    return "\n".join(lines)


def callback_ab(poses: int, block: int = 20) -> str:
    """CPU microseconds (thread time) of the keypoint callback, called directly on serialised
    clouds of the benchmark scene, alternating blocks of ``block`` poses between the reference
    paths (:func:`reference_paths`) and the shipped ones; both see the same load."""
    import tempfile
    from pathlib import Path

    import numpy as np
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from rclpy.serialization import serialize_message

    from autotight_ros.nodes.harness import NodeRig
    from autotight_ros.nodes.qos import output_qos
    from autotight_ros.nodes.stereo_localizer import StereoLocalizerNode
    from msg_adapters.keypoints import cloud_from_keypoints
    from msg_adapters.stamps import sec_to_stamp

    from .node_cases import _ros_environment, _scene

    _ros_environment()
    times: dict[str, list[float]] = {"reference": [], "shipped": []}
    with tempfile.TemporaryDirectory() as tmp, NodeRig("waitset", namespace="") as rig:
        insts, ids = _scene(SuiteConfig(), Path(tmp) / "map.yaml")
        cam = insts[0].camera
        node = rig.add(
            StereoLocalizerNode,
            parameters={
                "map_file": str(Path(tmp) / "map.yaml"),
                **{k: getattr(cam, k) for k in ("fu", "fv", "cu", "cv", "baseline")},
                "pixel_sigma_u": cam.sigma_u,
                "pixel_sigma_v": cam.sigma_v,
            },
        )
        for kind, topic in ((PoseWithCovarianceStamped, "pose"), (DiagnosticArray, "certificate")):
            rig.probe.create_subscription(kind, topic, lambda _m: None, output_qos(5))
        raws = []
        for k in range(poses + 2 * block):
            cloud = cloud_from_keypoints(
                ids[k % len(ids)], insts[k % len(insts)].pixels, float_type=np.float64
            )
            cloud.header.stamp = sec_to_stamp(1.0 + 1e-3 * k)
            raws.append(serialize_message(cloud))
        for k, raw in enumerate(raws):
            reference = (k // block) % 2 == 0
            if reference:
                with reference_paths():
                    t0 = time.thread_time()
                    node._solve_now(raw)
                    dt = time.thread_time() - t0
            else:
                t0 = time.thread_time()
                node._solve_now(raw)
                dt = time.thread_time() - t0
            if k >= 2 * block:  # the first blocks warm both paths up
                times["reference" if reference else "shipped"].append(dt * 1e6)
        errors = node.counters.get("errors", 0)
    lines = [f"keypoint callback, CPU us per pose ({poses} poses, blocks of {block}):"]
    for name, values in times.items():
        v = np.asarray(values)
        lines.append(f"  {name:10s} median {np.median(v):8.1f}  mean {v.mean():8.1f}  n {len(v)}")
    lines.append(f"  errors counted by the node: {errors}")
    return "\n".join(lines)


#: certificate keys that carry wall-clock timings (excluded from :func:`digest`)
_TIMING_SUFFIX = "_ms"


def _digest_scenes(seed: int, frames: int):
    """(camera, ids per frame, pixels per frame, joint map points) of the digest: the benchmark
    scene, random stereo scenes (4-60 landmarks, 0.5-3 px noise, outliers, bad rows) and tag
    walls (``validation.trust_scenes``: right and swapped maps, 2-15 m, planar twins)."""
    import numpy as np

    from autotight_ros.validation.trust_scenes import CAM, swap_two, tag_wall

    from .config import WAHBA_LANDMARKS
    from .instances import stereo_instances

    rng = np.random.default_rng(seed)
    scenes = []
    bench = stereo_instances(SuiteConfig().seed + 7, 20, WAHBA_LANDMARKS)
    cubes = [
        inst
        for n in (4, 6, 10, 30, 60)
        for inst in stereo_instances(seed + n, max(frames // 25, 2), n)
    ]
    for k, inst in enumerate(bench + cubes):
        px = inst.pixels + rng.normal(scale=rng.uniform(0.0, 2.0), size=inst.pixels.shape)
        if k % 7 == 3:
            px[0, :2] += 40.0  # an outlier
        if k % 11 == 5:
            px[1, 0] = np.nan  # a non-finite pixel
        if k % 13 == 6:
            px[2, 2] = px[2, 0] + 1.0  # negative disparity
        scenes.append(("cube", inst.camera, inst.meas.landmarks, px))
    for k in range(frames - len(scenes)):
        _, pts, px = tag_wall(rng, *((2.0, 5.0), (5.0, 10.0), (10.0, 15.0))[k % 3])
        if k % 2:
            pts, _ = swap_two(rng, pts)
        scenes.append(("wall", CAM, pts, px))
    return scenes


def digest(out: str, frames: int = 400, seed: int = 0) -> str:
    """Every message the stereo node publishes over :func:`_digest_scenes` (two node set-ups per
    camera: defaults, and the opt-in trust limits ``max_position_error_m`` and confidence
    radius), as JSON: per input the certificate's key/values (timings ``*_ms`` left out) and the
    SHA-256 of the serialised pose, estimate and odometry messages. Two checkouts publish the
    same numbers iff their files are equal (``--digest-compare``)."""
    import hashlib
    import json
    import tempfile
    from pathlib import Path

    import numpy as np
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from nav_msgs.msg import Path as PathMsg
    from rclpy.serialization import deserialize_message, serialize_message
    from visualization_msgs.msg import MarkerArray

    from autotight_ros.nodes.harness import NodeRig
    from autotight_ros.nodes.stereo_localizer import StereoLocalizerNode
    from autotight_ros.types import PointMap
    from msg_adapters.keypoints import cloud_from_keypoints
    from msg_adapters.maps import save_point_map_yaml
    from msg_adapters.stamps import sec_to_stamp

    from .node_cases import _ros_environment

    _ros_environment()
    scenes = _digest_scenes(seed, frames)
    setups = {
        "defaults": {},
        "limits": {
            "max_position_error_m": 0.5,
            "conf_radius_max_pos_m": 1.0,
            "conf_radius_max_rot_deg": 10.0,
            "publish_untrusted": True,
            "publish_estimate": True,
            "path_length": 20,
        },
    }
    records: dict[str, list] = {}
    for kind in ("cube", "wall"):
        rows = [s for s in scenes if s[0] == kind]
        cam = rows[0][1]
        ids = [k * 100 + np.arange(len(s[2])) for k, s in enumerate(rows)]
        for setup, overrides in setups.items():
            got: list = []
            with tempfile.TemporaryDirectory() as tmp, NodeRig("waitset", namespace="") as rig:
                map_path = Path(tmp) / "map.yaml"
                save_point_map_yaml(
                    PointMap(ids=np.concatenate(ids), points=np.concatenate([s[2] for s in rows])),
                    map_path,
                )
                node = rig.add(
                    StereoLocalizerNode,
                    parameters={
                        "map_file": str(map_path),
                        **{k: getattr(cam, k) for k in ("fu", "fv", "cu", "cv", "baseline")},
                        "pixel_sigma_u": cam.sigma_u,
                        "pixel_sigma_v": cam.sigma_v,
                        **overrides,
                    },
                )
                for kind_msg, topic in (
                    (Odometry, "odometry"),
                    (PathMsg, "path"),
                    (MarkerArray, "map_markers"),
                ):
                    rig.probe.create_subscription(kind_msg, topic, lambda _m: None, 5)
                rig.executor.spin_once(timeout_sec=0.2)
                record: dict = {}

                def capture(pub, name, record=record):
                    publish = pub.publish

                    def wrapped(msg):
                        data = msg if isinstance(msg, bytes) else serialize_message(msg)
                        if name == "certificate":
                            status = deserialize_message(data, DiagnosticArray).status[0]
                            record[name] = {
                                kv.key: kv.value
                                for kv in status.values
                                if not kv.key.endswith(_TIMING_SUFFIX)
                            }
                            lv = status.level
                            record["level"] = lv.hex() if isinstance(lv, bytes) else int(lv)
                            record["message"] = status.message
                        else:
                            record[name] = hashlib.sha256(data).hexdigest()
                        publish(msg)

                    pub.publish = wrapped

                f = node.frames
                # path and markers are left out: published on a wall-clock schedule (and only
                # once discovery matched their subscriber), so they differ run to run
                for pub, name in (
                    (node.certificate_pub, "certificate"),
                    (node.pose_pub, "pose"),
                    (f.odometry_pub, "odometry"),
                ):
                    capture(pub, name)
                if f.estimate_pub is not None:
                    capture(f.estimate_pub, "estimate")
                for k, (s, i) in enumerate(zip(rows, ids, strict=True)):
                    cloud = cloud_from_keypoints(i, s[3], float_type=np.float64)
                    cloud.header.stamp = sec_to_stamp(1.0 + 1e-3 * k)
                    record.clear()
                    node._solve_now(serialize_message(cloud))
                    got.append(dict(record))
            records[f"{kind}/{setup}"] = got
    Path(out).write_text(json.dumps(records, indent=1, sort_keys=True) + "\n")
    n = sum(len(v) for v in records.values())
    trusted = sum(
        r.get("certificate", {}).get("trusted") == "true" for v in records.values() for r in v
    )
    return f"wrote {out}: {n} inputs ({trusted} trusted) over {list(records)}"


def digest_compare(a: str, b: str) -> str:
    """Key-for-key comparison of two :func:`digest` files; the differences, or that none."""
    import json

    A, B = json.loads(open(a).read()), json.loads(open(b).read())
    diffs = []
    for group in sorted(set(A) | set(B)):
        ra, rb = A.get(group, []), B.get(group, [])
        if len(ra) != len(rb):
            diffs.append(f"{group}: {len(ra)} vs {len(rb)} inputs")
        for k, (x, y) in enumerate(zip(ra, rb)):
            for key in sorted((set(x) | set(y)) - {"path", "markers"}):  # see digest()
                if x.get(key) != y.get(key):
                    if isinstance(x.get(key), dict) and isinstance(y.get(key), dict):
                        for kk in sorted(set(x[key]) | set(y[key])):
                            if x[key].get(kk) != y[key].get(kk):
                                diffs.append(
                                    f"{group}[{k}].{key}.{kk}: {x[key].get(kk)!r} vs "
                                    f"{y[key].get(kk)!r}"
                                )
                    else:
                        diffs.append(f"{group}[{k}].{key}: {x.get(key)!r} vs {y.get(key)!r}")
    n = sum(len(v) for v in A.values())
    if not diffs:
        return f"identical: {n} inputs, every published key and message"
    return f"{len(diffs)} differences:\n" + "\n".join(diffs[:50])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.profile_node", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--executor", choices=EXECUTORS, action="append")
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument(
        "--callback-ab",
        type=int,
        metavar="POSES",
        default=0,
        help="instead: the keypoint callback's CPU time on its reference paths (rclpy "
        "deserialisation, step-wise pixel check, fresh certificate) against the shipped ones, "
        "interleaved over POSES direct calls",
    )
    ap.add_argument(
        "--reference",
        action="store_true",
        help="run the closed loop on the reference paths of --callback-ab",
    )
    ap.add_argument(
        "--cpu",
        action="store_true",
        help="stages in CPU time of the spinning thread (thread_time) instead of wall time",
    )
    ap.add_argument(
        "--floor",
        action="store_true",
        help="instead: the closed loop with the solve replaced by canned certificate and pose "
        "bytes (rclpy take / publish / executor / driver floor of one round trip)",
    )
    ap.add_argument(
        "--paths-ab",
        action="store_true",
        help="instead: CPU time of each per-pose path the node replaced (pixel check with a "
        "twin near pi, certificate serialisation, map lookups, path pose), old against shipped",
    )
    ap.add_argument(
        "--digest",
        metavar="OUT",
        help="instead: what the node publishes over a scene set (certificate key/values, message "
        "hashes) written to OUT (JSON), to compare two checkouts with --digest-compare",
    )
    ap.add_argument("--digest-frames", type=int, default=400)
    ap.add_argument("--digest-compare", nargs=2, metavar=("A", "B"))
    args = ap.parse_args(argv)
    if args.digest:
        print(digest(args.digest, args.digest_frames))
        return 0
    if args.digest_compare:
        print(digest_compare(*args.digest_compare))
        return 0
    if args.paths_ab:
        print(paths_ab())
        return 0
    if args.floor:
        for ex in args.executor or EXECUTORS:
            print(floor(ex, args.seconds))
        return 0
    if args.callback_ab:
        print(callback_ab(args.callback_ab))
        return 0
    for ex in args.executor or EXECUTORS:
        print(profile(ex, args.seconds, reference=args.reference, cpu=args.cpu))
    print("pure (de)serialisation, us:")
    for name, us in serialization_us().items():
        print(f"  {name:46s} {us:8.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
