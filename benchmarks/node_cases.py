"""Node case: ``stereo_localizer`` in-process throughput and publish -> certificate latency.

One process, the one node rig (``autotight_ros/nodes/harness.py``), one executor -- the one the
node ships with (``executor`` parameter, ``DEFAULT_EXECUTOR``; ``node_benchmark(executor=...)`` picks
another) -- spinning the node under test and a driver node that publishes keypoint clouds (20
landmarks, the stereo instances of case 1) and subscribes to ``pose`` and ``certificate``.
Closed loop: exactly one cloud is in flight; the next is published as soon as the certificate
of the previous one arrives (a cloud lost by best-effort transport is resent after 0.5 s and
counted), so nothing queues or drops; latency is the time from ``publish`` to the
``certificate`` callback (matched by stamp; the node publishes it for every input, after the
pose when the pose is trusted: under table II's noise the default precision gate trusts few of
these poses, so ``pose`` cannot time them), and throughput = 1 / round trip: certified answers
per second of the sustained window (an answer that is not certified is not counted;
``trusted_frac`` says how many also went out on ``pose``). The node runs
with its default parameters (strategy, constraints, timer period); only the camera (table II)
and the map file are set. The driver reads only the ``certified`` and ``method`` keys of each
certificate (its own work is part of the round trip). Overload (10x) is ``overload.py``.
"""

from __future__ import annotations

import os
import random
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np

from autotight_ros.nodes.executors import DEFAULT_EXECUTOR  # the node as shipped

from .cases import missing
from .config import WAHBA_LANDMARKS, SuiteConfig
from .instances import stereo_instances

NODE_INSTANCES = 20
WARMUP_POSES = 20
KICK_AFTER_S = 0.5  # no certificate for this long: the cloud was lost (best effort), resend
STALL_TIMEOUT_S = 5.0  # no certificate for this long: the node is stuck (reported, not hung)


def _ros_environment() -> None:
    """DDS traffic stays on this machine, on a random domain (test/conftest.py conventions)."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random().randint(1, 100)))


def _scene(cfg: SuiteConfig, map_path: Path):
    """Stereo instances with globally unique landmark ids, and their joint map on disk."""
    from autotight_ros.types import PointMap
    from msg_adapters.maps import save_point_map_yaml

    insts = stereo_instances(cfg.seed + 7, NODE_INSTANCES, WAHBA_LANDMARKS)
    ids = [k * WAHBA_LANDMARKS + np.arange(WAHBA_LANDMARKS) for k in range(len(insts))]
    save_point_map_yaml(
        PointMap(ids=np.concatenate(ids), points=np.concatenate([i.meas.landmarks for i in insts])),
        map_path,
    )
    return insts, ids


def node_benchmark(
    cfg: SuiteConfig,
    log: Callable[[str], None] = print,
    node_overrides: dict | None = None,
    executor: str = DEFAULT_EXECUTOR,
) -> dict:
    """``node_throughput_hz`` and ``node_latency_ms`` (missing with a reason when unavailable).

    ``node_overrides``: extra node parameters (e.g. ``{"process_period_s": 0.001}``) for
    experiments; the suite itself runs the node defaults.
    """
    _ros_environment()
    try:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseWithCovarianceStamped
        from sensor_msgs.msg import PointCloud2

        from autotight_ros.nodes.harness import NodeRig
        from autotight_ros.nodes.qos import output_qos, sensor_input_qos
        from autotight_ros.nodes.stereo_localizer import StereoLocalizerNode
        from msg_adapters.estimates import diagnostic_values
        from msg_adapters.keypoints import cloud_from_keypoints
        from msg_adapters.stamps import sec_to_stamp, stamp_to_ns
    except ImportError as exc:
        reason = f"stereo node not importable: {exc}"
        return {"node_throughput_hz": missing(reason), "node_latency_ms": missing(reason)}

    log(f"node: stereo_localizer closed loop, {WAHBA_LANDMARKS} landmarks, {cfg.node_seconds} s")
    with tempfile.TemporaryDirectory() as tmp:
        map_path = Path(tmp) / "landmarks.yaml"
        insts, ids = _scene(cfg, map_path)
        cam = insts[0].camera
        # the one node rig: private context, the node and the driver (its probe) on one executor
        with NodeRig(executor, namespace="", probe_name="benchmark_driver") as rig:
            try:
                node = rig.add(
                    StereoLocalizerNode,
                    parameters={
                        "map_file": str(map_path),
                        "fu": cam.fu,
                        "fv": cam.fv,
                        "cu": cam.cu,
                        "cv": cam.cv,
                        "baseline": cam.baseline,
                        "pixel_sigma_u": cam.sigma_u,
                        "pixel_sigma_v": cam.sigma_v,
                        **(node_overrides or {}),
                    },
                )
            except ImportError as exc:  # a layer below the node is not written yet
                reason = f"stereo node cannot start: {exc}"
                return {"node_throughput_hz": missing(reason), "node_latency_ms": missing(reason)}
            result = _drive(
                cfg,
                rig.executor,
                node,
                rig.probe,
                insts,
                ids,
                log,
                PointCloud2,
                DiagnosticArray,
                PoseWithCovarianceStamped,
                output_qos,
                sensor_input_qos,
                cloud_from_keypoints,
                diagnostic_values,
                sec_to_stamp,
                stamp_to_ns,
            )
            if "missing" not in result["node_latency_ms"]:
                result["node_latency_ms"]["executor"] = executor
            return result


def _drive(
    cfg,
    executor,
    node,
    driver,
    insts,
    ids,
    log,
    PointCloud2,
    DiagnosticArray,
    PoseWithCovarianceStamped,
    output_qos,
    sensor_input_qos,
    cloud_from_keypoints,
    diagnostic_values,
    sec_to_stamp,
    stamp_to_ns,
) -> dict:
    depth = node.params["qos_depth"]
    pub = driver.create_publisher(PointCloud2, "keypoints", sensor_input_qos(depth))
    clouds = [
        cloud_from_keypoints(i, inst.pixels, float_type=np.float64) for i, inst in zip(ids, insts)
    ]
    sent: dict[int, float] = {}
    outstanding: list[int] = []  # stamps published and not yet answered (in publish order)
    latencies: list[float] = []
    state = {
        "k": 0,
        "certified": 0,
        "answered": 0,
        "poses": 0,
        "last_answer": time.perf_counter(),
        "measuring": False,
        "kicks": 0,
        "kicks_since_answer": 0,
        "methods": Counter(),
    }

    def publish_next():
        k = state["k"]
        state["k"] += 1
        msg = clouds[k % len(clouds)]
        msg.header.stamp = sec_to_stamp(1.0 + 1e-3 * k)  # strictly increasing stamps
        ns = stamp_to_ns(msg.header.stamp)
        outstanding.append(ns)
        sent[ns] = time.perf_counter()
        pub.publish(msg)

    def on_pose(msg):
        state["poses"] += state["measuring"]

    def on_certificate(msg):
        now = time.perf_counter()
        state["last_answer"] = now
        t0 = sent.pop(stamp_to_ns(msg.header.stamp), None)
        if t0 is not None and state["measuring"]:
            latencies.append((now - t0) * 1e3)
        state["answered"] += 1
        state["kicks_since_answer"] = 0
        if state["measuring"] and msg.status:
            values = _certificate_fields(msg.status[0], ("certified", "method"))
            state["certified"] += values.get("certified") == "true"
            state["methods"][values.get("method", "")] += 1
        # Answered (or, when older, dropped by the node as overload): publish the next cloud
        # only when nothing is in flight, so exactly one cloud is in the pipeline.
        ns = stamp_to_ns(msg.header.stamp)
        while outstanding and outstanding[0] <= ns:
            outstanding.pop(0)
        if not outstanding:
            publish_next()

    driver.create_subscription(PoseWithCovarianceStamped, "pose", on_pose, output_qos(depth))
    driver.create_subscription(DiagnosticArray, "certificate", on_certificate, output_qos(depth))

    # Discovery: resend until the node answers (best-effort input may drop the first clouds).
    deadline = time.perf_counter() + 10.0
    while state["answered"] == 0:
        if time.perf_counter() > deadline:
            reason = "node never answered a keypoint cloud within 10 s"
            return {"node_throughput_hz": missing(reason), "node_latency_ms": missing(reason)}
        publish_next()
        resend_at = time.perf_counter() + 0.2
        while state["answered"] == 0 and time.perf_counter() < resend_at:
            executor.spin_once(timeout_sec=0.05)
    while state["answered"] < WARMUP_POSES:
        _spin_or_stall(executor, state, publish_next)
    state.update(measuring=True, certified=0, poses=0)
    answered0, started = state["answered"], time.perf_counter()
    hard_stop = started + 3 * cfg.node_seconds + 30.0
    while (
        time.perf_counter() - started < cfg.node_seconds
        or len(latencies) < cfg.node_latency_samples
    ) and time.perf_counter() < hard_stop:
        _spin_or_stall(executor, state, publish_next)
    elapsed = time.perf_counter() - started
    answered = state["answered"] - answered0
    hz = state["certified"] / elapsed
    lat = np.asarray(latencies)
    log(
        f"  {hz:.1f} certified poses/s ({answered} answered in {elapsed:.1f} s), latency p50 "
        f"{np.percentile(lat, 50):.3f} ms p95 {np.percentile(lat, 95):.3f} ms"
    )
    return {
        "node_throughput_hz": hz,
        "node_latency_ms": {
            "p50": float(np.percentile(lat, 50)),
            "p95": float(np.percentile(lat, 95)),
            "p99": float(np.percentile(lat, 99)),
            "n_samples": int(len(lat)),
            "certified_frac": state["certified"] / max(answered, 1),
            "trusted_frac": state["poses"] / max(answered, 1),
            "resent_lost_clouds": state["kicks"],
            "methods": dict(state["methods"]),
            "process_period_s": node.params["process_period_s"],
            "strategy": node.params["strategy"],
            "constraints": node.params["constraints"],
        },
    }


def _certificate_fields(status, keys) -> dict[str, str]:
    """The raw text of ``keys`` in a certificate status (the driver reads only what it counts, so
    that the harness adds little to the measured round trip)."""
    wanted, out = set(keys), {}
    for kv in status.values:
        if kv.key in wanted:
            out[kv.key] = kv.value
            if len(out) == len(wanted):
                break
    return out


def _spin_or_stall(executor, state, publish_next) -> None:
    executor.spin_once(timeout_sec=0.1)
    quiet = time.perf_counter() - state["last_answer"]
    if quiet > STALL_TIMEOUT_S:
        raise RuntimeError(f"stereo node stalled: no certificate for {STALL_TIMEOUT_S} s")
    if quiet > KICK_AFTER_S * (1 + state["kicks_since_answer"]):
        state["kicks"] += 1
        state["kicks_since_answer"] += 1
        publish_next()
