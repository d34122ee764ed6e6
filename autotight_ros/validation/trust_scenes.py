"""Scenes of the trust families (docs/trust.md, "Tag walls and swapped ids"): stereo tag walls
and UWB rooms, each with the right map or with two ids swapped, and the "trusted and wrong"
judgement. Used by ``tools/trust_families.py`` and test/test_trust_families.py; the scene is
drawn from the model of the estimators (paper 001 eq 38 pixels, paper 000 eq 26 ranges) but no
estimator code is used to draw or judge it."""

from __future__ import annotations

import math

import numpy as np

from autotight_ros.geometry.so3 import exp_so3
from autotight_ros.geometry.stereo import project
from autotight_ros.types import Pose, StereoCamera

#: test camera of the families (f 480 px, b 0.24 m, 1 px)
CAM = StereoCamera(fu=480.0, fv=480.0, cu=320.0, cv=240.0, baseline=0.24, sigma_u=1.0, sigma_v=1.0)
#: a trusted pose is wrong beyond this distance or this many published position sigmas
WRONG_M, WRONG_SIGMAS = 0.5, 5.0
RANGE_SIGMA = 0.05
#: (conf_radius_max_pos_m, conf_radius_max_rot_deg) gates tabulated by the trust tools
CONF_LIMITS = ((0.25, 3.0), (0.5, 5.0), (1.0, 10.0), (2.0, 20.0), (3.0, 45.0), (5.0, 45.0))


def tag_wall(
    rng: np.random.Generator,
    z0: float,
    z1: float,
    width_m: tuple[float, float] = (0.6, 1.5),
    camera: StereoCamera = CAM,
    tag_size_m: float = 0.0,
) -> tuple[Pose, np.ndarray, np.ndarray]:
    """(camera pose, tag centres (N,3) world, pixels (N,4)): 5-9 tag centres on a wall patch
    ``width_m`` wide (out of plane +- 1 cm) ``z0``-``z1`` m in front of the camera, the camera
    turned +-10 deg about each axis, looking at the patch centre, 1 px pixel noise. With
    ``tag_size_m`` > 0 the map and the pixels hold the 4 corners of each tag (a square of that
    side in the wall plane about the centre: (4N, 3) points, corner k of tag i at row 4 i + k)."""
    n = int(rng.integers(5, 10))
    width = rng.uniform(*width_m)
    dist = rng.uniform(z0, z1)
    while True:
        pts = np.column_stack(
            [
                rng.uniform(-width / 2, width / 2, n),
                rng.uniform(-width / 3, width / 3, n),
                dist + rng.uniform(-0.01, 0.01, n),
            ]
        )
        if np.linalg.matrix_rank(pts[:, :2] - pts[:, :2].mean(0), tol=0.05) == 2:
            break
    if tag_size_m > 0:
        h = tag_size_m / 2
        corners = np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])
        pts = (pts[:, None, :] + corners[None, :, :]).reshape(-1, 3)
        n = len(pts)
    tilt = np.deg2rad(rng.uniform(-10, 10, 3))
    C = exp_so3(tilt)  # camera turned off the wall normal
    centre = np.array([0.0, 0.0, dist])
    p = centre - C.T @ np.array([0.0, 0.0, dist])  # looks at the patch centre
    pose = Pose(C=C, t=C @ p)
    p_cam = (pts - p) @ C.T
    px = project(camera, p_cam) + rng.normal(size=(n, 4))
    return pose, pts, px


def uwb_room(
    rng: np.random.Generator, sigma: float = RANGE_SIGMA
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(anchors (N,3), tag position (3,), ranges (N,)): 6-8 anchors in an 8 x 8 x 3 m room, the
    tag inside, Gaussian range noise ``sigma``."""
    na = int(rng.integers(6, 9))
    A = np.column_stack([rng.uniform(-4, 4, na), rng.uniform(-4, 4, na), rng.uniform(0.3, 3.0, na)])
    x = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(0.5, 2.0)])
    r = np.linalg.norm(A - x, axis=1) + sigma * rng.normal(size=na)
    return A, x, r


def swap_two(rng: np.random.Generator, points: np.ndarray) -> tuple[np.ndarray, list[int]]:
    """``points`` with two random rows exchanged (a map with two ids swapped) and their rows."""
    i, j = (int(v) for v in rng.choice(len(points), 2, replace=False))
    out = points.copy()
    out[[i, j]] = out[[j, i]]
    return out, [i, j]


def is_wrong(err: np.ndarray, cov: np.ndarray | None) -> tuple[bool, float]:
    """(wrong, sigmas): the position error ``err`` is more than ``WRONG_M`` or more than
    ``WRONG_SIGMAS`` published sigmas (``sqrt(e^T cov^-1 e)``; inf without a covariance)."""
    m2 = math.inf
    if cov is not None:
        try:
            m2 = float(err @ np.linalg.solve(cov, err))
        except np.linalg.LinAlgError:
            pass
    return bool(np.linalg.norm(err) > WRONG_M or m2 > WRONG_SIGMAS**2), math.sqrt(m2)
