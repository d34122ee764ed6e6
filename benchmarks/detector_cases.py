"""Detector latency and accuracy: one rectified 1280x720 stereo pair -> keypoint cloud, as the
``stereo_tag_detector`` node does it per pair (Image -> grey, AprilTag 36h11 detection in both
images, stereo association, cloud). The pairs are rendered by ``autotight_ros.sim.tag_images``.

``mono8`` / ``bgr8``: the node's default search (``autotight_ros.vision.tag_tracker``, tags
tracked from the last pair) on one static pair. ``side_by_side``: the search variants timed
interleaved pair by pair in one process (so the load of a shared machine hits all alike) on a
sequence of pairs with the camera moving sideways 4 mm per pair (about 1 px), each with its
accuracy against the rendered truth: tags found / in view, false ids, corner error [px].
``opencv_plain`` is the detector before the tracker (OpenCV's default parameters, whole images).
Where ``pupil_apriltags`` is importable (not a dependency of this package), its detector joins
the comparison (``pupil_apriltags_dec2``: ``quad_decimate=2``, one thread, whole images).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from autotight_ros.geometry.stereo import project
from autotight_ros.sim.tag_images import Tag, render_stereo, tag_facing
from autotight_ros.types import Pose, StereoCamera
from autotight_ros.vision.apriltags import detect_tags, make_detector, stereo_keypoints
from autotight_ros.vision.tag_tracker import StereoTagTracker, TrackerConfig
from msg_adapters.images import gray_from_image, image_from_array
from msg_adapters.keypoints import cloud_from_keypoints

from .config import SuiteConfig
from .timing import time_solver

WIDTH, HEIGHT = 1280, 720
CAMERA = StereoCamera(fu=700.0, fv=700.0, cu=640.0, cv=360.0, baseline=0.12)
R_WORLD_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
GOAL_MS = 4.0  # node's detection per 1280x720 pair, p50
SEQUENCE_PAIRS = 20
STEP_M = 0.004  # camera motion per pair (sideways)


def _tags(n_tags: int) -> list[Tag]:
    cols = 4
    return [
        tag_facing(k, [3.0, (k % cols - 1.5) * 0.55, (k // cols - 1) * 0.55], [-1, 0, 0], 0.22)
        for k in range(n_tags)
    ]


def _pose(k: int = 0) -> Pose:
    return Pose.from_world(R_WORLD_OPTICAL, np.array([0.4, STEP_M * k, 0.0]))


def _pair(n_tags: int, bgr: bool, k: int = 0):
    tags = _tags(n_tags)
    left, right = render_stereo(CAMERA, _pose(k), tags, WIDTH, HEIGHT)
    if bgr:
        left, right = (np.repeat(im[..., None], 3, axis=2) for im in (left, right))
    return image_from_array(left), image_from_array(right), tags


def _truth(tags: list[Tag], pose: Pose) -> dict[int, np.ndarray]:
    """{corner keypoint id 4*tag+k: [u_l, v_l, u_r, v_r]} (paper 001 eq 38)."""
    out = {}
    for t in tags:
        pix = project(CAMERA, (pose.C @ t.corners.T).T - pose.t)
        out.update({4 * t.id + k: pix[k] for k in range(4)})
    return out


def variants() -> dict[str, Callable]:
    """name -> ``detect_pair(gray_l, gray_r) -> (left tags, right tags)``, fresh state."""
    plain = make_detector("36h11")
    out: dict[str, Callable] = {
        "opencv_plain": lambda gl, gr: (detect_tags(plain, gl), detect_tags(plain, gr))
    }
    for name, cfg in {
        "node_default": TrackerConfig(),
        "whole_image_windows_3_13": TrackerConfig(roi_tracking=False),
        "tracked_window_sweep": TrackerConfig(threshold_window_px=0),
        "tracked_decimate2": TrackerConfig(decimate=2),
    }.items():
        out[name] = StereoTagTracker("36h11", cfg).detect_pair
    try:
        import pupil_apriltags  # optional peer, measured only where installed
    except ImportError:
        return out
    peer = pupil_apriltags.Detector(families="tag36h11", nthreads=1, quad_decimate=2.0)

    def pupil(gray):  # its corner order (checked on the rendered truth) -> OpenCV's
        return {int(d.tag_id): d.corners[[1, 0, 3, 2]].astype(float) for d in peer.detect(gray)}

    out["pupil_apriltags_dec2"] = lambda gl, gr: (pupil(gl), pupil(gr))
    return out


def _node_call(detect_pair: Callable) -> Callable:
    def run(pair):
        found = stereo_keypoints(
            *detect_pair(gray_from_image(pair[0]), gray_from_image(pair[1])), corners=True
        )
        cloud_from_keypoints(found.ids, found.pixels)
        return found

    return run


def side_by_side(cfg: SuiteConfig, log: Callable[[str], None] = print) -> dict:
    """Every variant interleaved pair by pair on the moving sequence: p50/p95 [ms], accuracy."""
    tags = _tags(12)
    frames, truths = [], []
    for k in range(SEQUENCE_PAIRS):
        left, right, _ = _pair(12, False, k)
        frames.append((left, right))
        truths.append(_truth(tags, _pose(k)))
    calls = {name: _node_call(f) for name, f in variants().items()}
    samples: dict[str, list[float]] = {name: [] for name in calls}
    acc = {name: {"found": 0, "expected": 0, "false_ids": 0, "errors": []} for name in calls}
    plan = cfg.detector_plan
    rounds = max(plan.repeats // 4, plan.min_repeats, 1)
    started = time.perf_counter()
    for r in range(rounds + 1):  # round 0: warm-up and accuracy
        k = r % SEQUENCE_PAIRS
        for name, call in calls.items():
            t0 = time.perf_counter()
            found = call(frames[k])
            t1 = time.perf_counter()
            if r:
                samples[name].append((t1 - t0) * 1e3)
            if r <= SEQUENCE_PAIRS:  # accuracy: each pair of the sequence once
                a = acc[name]
                a["expected"] += len(truths[k])
                for kp, px in zip(found.ids.tolist(), found.pixels):
                    if kp in truths[k]:
                        a["found"] += 1
                        a["errors"].append(float(np.abs(px - truths[k][kp]).max()))
                    else:
                        a["false_ids"] += 1
        if r >= max(plan.min_repeats, SEQUENCE_PAIRS) and time.perf_counter() - started > (
            4 * plan.max_seconds
        ):
            break
    out = {}
    for name in calls:
        s, a = np.asarray(samples[name]), acc[name]
        err = np.asarray(a.pop("errors")) if a["errors"] else np.array([np.nan])
        out[name] = {
            "p50": float(np.percentile(s, 50)),
            "p95": float(np.percentile(s, 95)),
            "n": int(len(s)),
            "keypoints_found": a["found"],
            "keypoints_expected": a["expected"],
            "false_ids": a["false_ids"],
            "corner_error_px_median": float(np.median(err)),
            "corner_error_px_max": float(np.max(err)),
        }
        e = out[name]
        log(
            f"detector side by side {name}: p50 {e['p50']:.2f} ms, p95 {e['p95']:.2f} ms, "
            f"{e['keypoints_found']}/{e['keypoints_expected']} corners, {e['false_ids']} false, "
            f"error median {e['corner_error_px_median']:.3f} max {e['corner_error_px_max']:.3f} px"
        )
    return out


def detector_latency(cfg: SuiteConfig, log: Callable[[str], None] = print) -> dict:
    """p50/p95 [ms] per stereo pair for mono8 and bgr8 input with 12 tags in view (the node's
    default search), and the variants side by side (module docstring)."""
    out: dict = {"resolution": f"{WIDTH}x{HEIGHT}", "goal_p50_ms": GOAL_MS}
    for encoding in ("mono8", "bgr8"):
        left, right, tags = _pair(12, encoding == "bgr8")
        run = _node_call(StereoTagTracker("36h11").detect_pair)
        res = time_solver(lambda pair: len(run(pair).ids), [(left, right)], cfg.detector_plan)
        out[encoding] = {
            "p50": res.p50,
            "p95": res.p95,
            "n": int(len(res.samples_ms)),
            "tags": len(tags),
            "keypoints": int(res.outputs[0] or 0),
        }
        log(
            f"detector {encoding} {WIDTH}x{HEIGHT}: p50 {res.p50:.2f} ms, p95 {res.p95:.2f} ms, "
            f"{out[encoding]['keypoints']} keypoints"
        )
    out["side_by_side"] = side_by_side(cfg, log)
    return out


def hard_scenes(n_scenes: int = 24, seed: int = 1) -> dict:
    """Recall and accuracy of each variant on harder rendered pairs: six tags at 1.2 to 8 m
    (about 130 to 19 px), turned up to 50 deg, blur (sigma 0.5 to 1.5 px), a brightness ramp
    across the image, noise (sigma 4), random background. Each pair is given twice (the second
    time the trackers search from the first); the second answer is scored: left corners found /
    in view (in all and per distance [m]: [found, in view]), false ids, largest corner error per
    tag [px] (median, p95, max)."""
    import cv2

    rng = np.random.default_rng(seed)
    pose = Pose.from_world(R_WORLD_OPTICAL, np.zeros(3))
    names = list(variants())
    score = {
        n: {"found": 0, "in_view": 0, "false_ids": 0, "errors": [], "found_at_m": {}} for n in names
    }

    def degrade(image, blur, ramp):
        im = cv2.GaussianBlur(image.astype(np.float32), (0, 0), blur) * ramp
        return np.clip(im + rng.normal(0, 4, im.shape), 0, 255).astype(np.uint8)

    for k in range(n_scenes):
        dist = [1.2, 2.0, 3.0, 4.5, 6.0, 8.0][k % 6]
        tags = []
        for j in range(6):
            yaw = np.deg2rad(rng.uniform(-50, 50))
            centre = [
                dist + rng.uniform(-0.2, 0.2),
                (j % 3 - 1) * dist * 0.35,
                (j // 3 - 0.5) * dist * 0.3,
            ]
            tags.append(tag_facing(10 + j, centre, [-np.cos(yaw), np.sin(yaw), 0.0], 0.22))
        left, right = render_stereo(
            CAMERA, pose, tags, WIDTH, HEIGHT, background=int(rng.integers(40, 200))
        )
        blur = rng.uniform(0.5, 1.5)
        ramp = np.linspace(rng.uniform(0.4, 0.8), rng.uniform(1.0, 1.3), WIDTH)[None, :]
        left, right = degrade(left, blur, ramp), degrade(right, blur, ramp)
        truth = {t.id: project(CAMERA, (pose.C @ t.corners.T).T - pose.t)[:, :2] for t in tags}
        in_view = [
            t
            for t, p in truth.items()
            if (p[:, 0] > 5).all()
            and (p[:, 0] < WIDTH - 5).all()
            and (p[:, 1] > 5).all()
            and (p[:, 1] < HEIGHT - 5).all()
        ]
        for name, detect_pair in variants().items():
            detect_pair(left, right)
            found = detect_pair(left, right)[0]
            sc = score[name]
            sc["in_view"] += len(in_view)
            at = sc["found_at_m"].setdefault(f"{dist:g}", [0, 0])
            at[1] += len(in_view)
            for tag, quad in found.items():
                if tag in truth:
                    sc["found"] += 1
                    at[0] += int(tag in in_view)
                    sc["errors"].append(float(np.abs(quad - truth[tag]).max()))
                else:
                    sc["false_ids"] += 1
    out = {}
    for name, sc in score.items():
        err = np.asarray(sc.pop("errors") or [np.nan])
        out[name] = {
            **sc,
            "error_px_median": float(np.median(err)),
            "error_px_p95": float(np.percentile(err, 95)),
            "error_px_max": float(np.max(err)),
        }
    return out


if __name__ == "__main__":  # python -m benchmarks.detector_cases [--quick | --hard]
    import json
    import sys

    if "--hard" in sys.argv:
        print(json.dumps(hard_scenes(), indent=1))
    else:
        config = SuiteConfig.quick() if "--quick" in sys.argv else SuiteConfig()
        print(json.dumps(detector_latency(config), indent=1))
