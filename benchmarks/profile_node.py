"""Where the node's closed-loop round trip goes: ``python -m benchmarks.profile_node``.

Runs the closed loop of ``benchmarks/node_cases.py`` (one cloud in flight) with wall-clock
accumulators (``time.perf_counter``, ~1 us each) around the pieces of one round trip: every
``Publisher.publish`` (serialisation + DDS write, per topic), the node's keypoint callback and
inside it the cloud parsing, the estimator, the certificate / pose messages and the frame outputs,
and the driver's own callbacks. What is left of the round trip is the executor (wait, take =
DDS read + deserialisation, dispatch) and the transport; ``serialization_us`` gives the pure
(de)serialisation cost of the messages (``rclpy.serialization``) for scale. Prints microseconds
per round trip; ``--executor events|single_threaded|waitset`` picks the executor (default: all).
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


class Accumulator:
    """Seconds and calls per label; :meth:`wrap` times a function under a label."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)

    def wrap(self, label: str | Callable, fn: Callable) -> Callable:
        def timed(*args, **kwargs):
            name = label(*args) if callable(label) else label
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds[name] += time.perf_counter() - t0
                self.calls[name] += 1

        return timed


@contextmanager
def _patched(acc: Accumulator):
    """Install the accumulators; restore every patched attribute on exit."""
    import inspect

    import rclpy.node
    import rclpy.publisher

    from autotight_ros.estimators.stereo import StereoLocalizer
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
        (StereoLocalizer, "localize", lambda f: acc.wrap("  estimator (localize)", f)),
        (
            CertificateMessages,
            "build",
            lambda f: acc.wrap("  build certificate DiagnosticArray", f),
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


def profile(executor: str, seconds: float, overrides: dict | None = None) -> str:
    from .node_cases import node_benchmark

    acc = Accumulator()
    cfg = dataclasses.replace(SuiteConfig(), node_seconds=seconds, node_latency_samples=10)
    with _patched(acc):
        t0 = time.perf_counter()
        result = node_benchmark(
            cfg, log=lambda _m: None, node_overrides=overrides, executor=executor
        )
        wall = time.perf_counter() - t0
    hz = result["node_throughput_hz"]
    lat = result["node_latency_ms"]
    rounds = acc.calls["node keypoint callback (all below)"] or 1
    lines = [
        f"executor {executor}: {hz:.0f} certified poses/s, publish->pose p50 "
        f"{lat['p50']:.3f} ms; {rounds} round trips in {wall:.1f} s (incl. start-up)",
        f"  {'stage':46s} {'us/round trip':>13s} {'calls/round':>11s}",
    ]
    for name in sorted(
        acc.seconds, key=lambda n: (not n.startswith("node") and not n.startswith("  "), n)
    ):
        lines.append(
            f"  {name:46s} {acc.seconds[name] / rounds * 1e6:13.1f} "
            f"{acc.calls[name] / rounds:11.2f}"
        )
    lines.append(f"  {'round trip (1 / throughput)':46s} {1e6 / hz:13.1f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.profile_node", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--executor", choices=EXECUTORS, action="append")
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args(argv)
    for ex in args.executor or EXECUTORS:
        print(profile(ex, args.seconds))
    print("pure (de)serialisation, us:")
    for name, us in serialization_us().items():
        print(f"  {name:46s} {us:8.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
