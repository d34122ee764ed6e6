"""Random instances for the soundness check (validation/soundness.py): Wahba (paper 001 Problem 18)
and range-only (paper 000 eq 26) problems with deliberately bad initial guesses, coplanar and
anisotropic configurations and planted local minima. Deterministic in (seed, index)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from autotight_ros.geometry.so3 import exp_so3, random_rotation
from autotight_ros.geometry.stereo import project, triangulate
from autotight_ros.problems import wahba
from autotight_ros.sim.local_minima import range_local_minimum_instance, wahba_local_minimum_instance
from autotight_ros.types import Pose, RangeMeasurements, WahbaMeasurements


@dataclass
class Case:
    problem: str                   # "wahba" | "range"
    kind: str                      # how the instance and its start were made
    meas: object
    init: object                   # bad initial guess given to the estimators (None: default)
    starts: list = field(default_factory=list)   # extra local starts for the reference optimum
    lifting: str = "z"


# ----------------------------------------------------------------------------- Wahba cases
def _stereo_measurements(rng, pose: Pose, p_cam: np.ndarray, noise: float) -> Optional[WahbaMeasurements]:
    """Pixels of camera points (eq 38) + noise, triangulated (eqs 39-44); None if any is invalid."""
    camera = wahba.PAPER_TABLE_II_CAMERA
    pixels = project(camera, p_cam) + noise * rng.normal(size=(len(p_cam), 4)) * np.array(
        [camera.sigma_u, camera.sigma_v, camera.sigma_u, camera.sigma_v])
    tri = triangulate(camera, pixels)
    if not np.all(tri.valid):
        return None
    landmarks = (p_cam + pose.t) @ pose.C
    return WahbaMeasurements(landmarks=landmarks, points=tri.points,
                             weights=np.linalg.inv(tri.covariances), ids=np.arange(len(p_cam)))


def _random_pose(rng) -> Pose:
    return Pose.from_world(random_rotation(rng), rng.uniform(-2, 2, size=3))


def _turned(pose: Pose, axis: np.ndarray, angle: float = np.pi) -> Pose:
    R = exp_so3(angle * axis / np.linalg.norm(axis))
    return Pose(C=R @ pose.C, t=R @ pose.t)


def wahba_case(rng, index: int) -> Case:
    kinds = ("local_minimum", "random_init", "mirrored_init", "default_init", "coplanar",
             "anisotropic")
    kind = kinds[index % len(kinds)]
    if kind == "local_minimum":
        meas, bad = wahba_local_minimum_instance(int(rng.integers(1 << 30)))
        return Case("wahba", kind, meas, bad)
    gt = _random_pose(rng)
    n = int(rng.integers(4, 21))
    for _ in range(20):
        if kind == "anisotropic":
            _, meas = wahba.simulate_aligned(rng, noise_std=float(rng.uniform(0.01, 0.3)),
                                             anisotropicity=float(rng.uniform(1, 50)),
                                             n_landmarks=n, pose=gt)
            break
        p_cam = np.array([0.0, 0.0, rng.uniform(1.5, 6.0)]) + rng.uniform(-0.5, 0.5, size=(n, 3)) \
            * rng.uniform(0.5, 3.0)
        if kind == "coplanar":   # landmarks on (or within 1 mm of) a tilted plane
            normal = rng.normal(size=3)
            normal /= np.linalg.norm(normal)
            p_cam -= np.outer((p_cam - p_cam.mean(0)) @ normal, normal)
            p_cam += rng.uniform(0, 1e-3) * rng.normal(size=p_cam.shape)
        if np.any(p_cam[:, 2] < 0.5):
            continue
        meas = _stereo_measurements(rng, gt, p_cam, float(rng.uniform(0.1, 5.0)))
        if meas is not None:
            break
    else:
        raise RuntimeError("could not draw a valid stereo instance")
    init = {"random_init": lambda: _random_pose(rng),
            "mirrored_init": lambda: _turned(gt, rng.normal(size=3)),
            "default_init": lambda: None,
            "coplanar": lambda: _turned(gt, rng.normal(size=3), float(rng.uniform(0, np.pi))),
            "anisotropic": lambda: _random_pose(rng)}[kind]()
    return Case("wahba", kind, meas, init, starts=[gt])


# ----------------------------------------------------------------------------- range cases
def range_case(rng, index: int) -> Case:
    kinds = ("local_minimum", "random_init", "mirrored_init", "default_init", "few_anchors")
    kind = kinds[index % len(kinds)]
    lifting = "y" if (index // len(kinds)) % 2 else "z"
    if kind == "local_minimum":
        meas, bad = range_local_minimum_instance(int(rng.integers(1 << 30)))
        return Case("range", kind, meas, bad, lifting=lifting)
    n = 4 if kind == "few_anchors" else int(rng.integers(4, 13))
    box = float(rng.uniform(2, 30))
    anchors = rng.uniform(0, box, size=(n, 3))
    if kind == "mirrored_init":   # near-coplanar anchors, start mirrored through their plane
        anchors[:, 2] = rng.uniform(-0.05, 0.05, size=n) * box
    theta = rng.uniform(0.2 * box, 0.8 * box, size=3)
    noise = float(rng.choice([0.0, 0.01, 0.1, 0.5])) * box / 10
    ranges = np.abs(np.linalg.norm(anchors - theta, axis=1) + noise * rng.normal(size=n))
    meas = RangeMeasurements(anchors=anchors, ranges=ranges, ids=np.arange(n))
    mirror = theta.copy()
    mirror[2] = 2 * anchors[:, 2].mean() - theta[2]
    init = {"random_init": lambda: rng.uniform(-box, 2 * box, size=3),
            "mirrored_init": lambda: mirror,
            "default_init": lambda: None,
            "few_anchors": lambda: rng.uniform(-box, 2 * box, size=3)}[kind]()
    return Case("range", kind, meas, init, starts=[theta, mirror], lifting=lifting)


def make_case(seed: int, index: int) -> tuple[Case, np.random.Generator]:
    """Problem ``index`` of a run seeded ``seed``: even indices Wahba, odd range-only."""
    rng = np.random.default_rng([seed, index])
    case = wahba_case(rng, index // 2) if index % 2 == 0 else range_case(rng, index // 2)
    return case, rng
