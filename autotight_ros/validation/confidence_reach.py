"""An independent first-principles reach of the stereo confidence radius (docs/certificate-radius.md,
"Confidence radius"): the largest distance of a pose whose Wahba cost (paper 001 eq 16, written
here, not taken from the estimator) is within ``f_max``, found by bisection; used by
test/test_confidence_radius.py and tools/confidence_radius_cost.py."""

from __future__ import annotations

import math

import numpy as np

from autotight_ros.geometry.so3 import exp_so3, log_so3
from autotight_ros.geometry.stereo import project
from autotight_ros.types import StereoCamera

CAM = StereoCamera(fu=480.0, fv=480.0, cu=320.0, cv=240.0, baseline=0.24, sigma_u=1.0, sigma_v=1.0)


def wahba_cost(meas, C, p):
    """Wahba cost (paper 001 eq 16) of camera rotation C and position p: q_k = C (m_k - p)."""
    e = (meas.landmarks - p) @ C.T - meas.points
    W = 0.5 * (meas.weights + np.swapaxes(meas.weights, 1, 2))
    return float(np.einsum("ki,kij,kj->", e, W, e))


def chart_move(C, p, xi):
    """The pose moved by the chart step xi = [dp, psi] (world position, right rotation)."""
    return C @ exp_so3(xi[3:]), p + xi[:3]


def reach(meas, C, p, f_max, rng, n_dirs=40):
    """(largest position distance [m], largest rotation angle [deg]) among poses of cost <=
    f_max found by bisection along the principal directions of the local Hessian (chart
    [dp, psi]) and random directions."""
    f = lambda xi: wahba_cost(meas, *chart_move(C, p, xi))
    h, E = 1e-5, np.eye(6)
    H = np.array(
        [
            [
                (
                    f(h * (E[i] + E[j]))
                    - f(h * (E[i] - E[j]))
                    - f(h * (E[j] - E[i]))
                    + f(-h * (E[i] + E[j]))
                )
                / (4 * h * h)
                for j in range(6)
            ]
            for i in range(6)
        ]
    )
    Hi = np.linalg.inv(0.5 * (H + H.T))
    _, Vp = np.linalg.eigh(Hi[:3, :3])
    _, Vr = np.linalg.eigh(Hi[3:, 3:])
    dirs = [Hi[:, :3] @ Vp[:, -1], Hi[:, 3:] @ Vr[:, -1]]
    dirs += [Hi @ rng.normal(size=6) for _ in range(n_dirs)]
    best_p = best_r = 0.0
    for d0 in dirs:
        for d in (d0, -d0):
            lo, hi = 0.0, 1e-6 / max(np.linalg.norm(d), 1e-300)
            while f(hi * d) <= f_max and hi < 1e6:
                hi *= 2.0
            for _ in range(50):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if f(mid * d) <= f_max else (lo, mid)
            C2, p2 = chart_move(C, p, lo * d)
            best_p = max(best_p, float(np.linalg.norm(p2 - p)))
            best_r = max(best_r, math.degrees(float(np.linalg.norm(log_so3(C2 @ C.T)))))
    return best_p, best_r


def random_frame(seed: int, n: int = 12):
    """World landmarks and noisy stereo pixels (1 px) of n points 2-5 m in front of a random
    camera."""
    rng = np.random.default_rng(seed)
    C = exp_so3(rng.normal(size=3) * 0.5)
    t = rng.normal(size=3)
    p_cam = np.column_stack(
        [rng.uniform(-1.5, 1.5, n), rng.uniform(-1, 1, n), rng.uniform(2, 5, n)]
    )
    world = (p_cam + t) @ C
    return world, project(CAM, p_cam) + rng.normal(size=(n, 4))
