"""Certified radius: how far any global optimum can lie from a certified candidate.

Derivation and proof: docs/certificate-radius.md (builds on paper 000 eq 9 and the sound lower
bound of ``result.certified_lower_bound``). In short, with ``H = Q + rho A0 + sum lam_i A_i``
(eigenpairs ``l_1 <= l_2 <= ...``, ``v_1``), every feasible x with cost <= f(x_hat) satisfies
``x^T H x = f(x) + rho <= g := f(x_hat) + rho``, hence its part orthogonal to ``v_1`` has norm
``<= r = sqrt((g + max(0, -l_1) B) / l_2)`` (``B >= |x|^2``), and with the homogenising entry
``h = 1`` of both ``x*`` and ``x_hat``: ``|x* - x_hat| <= (r + |P x_hat|) / |v_1[h]|``.

Floating point (docs/certificate-radius.md, "Round-off"): H as computed differs from the exact
``Q + sum y_k M_k`` by at most ``DELTA_FACTOR * eps * (|Q| + sum |y_k| |M_k|)`` in 2-norm, and so
do the computed eigenvalues; the numerator is enlarged and ``l_2`` reduced by that amount, and the
gap by the round-off of ``f`` and ``rho``. Plain functions on arrays (no problem knowledge), so a
compiled hot path can call them with its own eigen-decomposition.
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

#: multiple of machine epsilon per unit of |Q| + sum |y_k| |M_k| allowed for the round-off of H
#: and of its eigen-decomposition (LAPACK's backward error is a small multiple of n eps |H|)
DELTA_FACTOR = 256.0
EPS = float(np.finfo(float).eps)


def lifted_radius(w: np.ndarray, V: np.ndarray, x_hat: np.ndarray, cost: float, rho: float,
                  h_index: int, x_norm_sq_bound: Optional[float], scale_h: float) -> float:
    """Bound on ``|x* - x_hat|`` for every feasible x* with ``f(x*) <= cost`` (lifted units).

    ``w, V``: eigen-decomposition of H (ascending); ``cost = x_hat^T Q x_hat``; ``rho`` such that
    ``x^T H x = f(x) + rho`` on the feasible set; ``scale_h`` bounds the round-off size of H
    (``|Q| + sum |y_k| |M_k|``); ``x_norm_sq_bound``: B >= |x*|^2 (None / inf: unknown).
    Returns inf when nothing can be proved (l_2 not positive, B needed but unknown, v_1[h] ~ 0).
    """
    if len(w) < 2 or not (np.all(np.isfinite(w)) and math.isfinite(cost) and math.isfinite(rho)):
        return float("inf")
    delta = DELTA_FACTOR * EPS * max(float(scale_h), 1.0)
    B = float("inf") if x_norm_sq_bound is None else float(x_norm_sq_bound)
    if not B > 0 or math.isnan(B):
        return float("inf")
    gap = float(cost) + float(rho)
    gap = max(gap, 0.0) + DELTA_FACTOR * EPS * (abs(float(cost)) + abs(float(rho)))
    l1, l2 = float(w[0]), float(w[1]) - delta
    if not l2 > 0:
        return float("inf")
    negative = max(0.0, -l1) + delta        # includes the round-off of H itself (times |x*|^2)
    if not math.isfinite(B):
        return float("inf")
    r = math.sqrt((gap + negative * B) / l2)
    v1 = V[:, 0]
    x = np.asarray(x_hat, dtype=float).reshape(-1)
    w_hat = x - float(v1 @ x) * v1          # part of x_hat orthogonal to v_1 (exact, known)
    vh = abs(float(v1[h_index]))
    if not vh > 1e-12:
        return float("inf")
    return float((r + math.sqrt(float(w_hat @ w_hat))) / vh)


def rotation_radius_deg(frob_radius: float) -> float:
    """Largest rotation angle between C and C' with ``|C - C'|_F <= frob_radius``:
    ``|C - C'|_F = 2 sqrt(2) sin(theta / 2)`` (docs/certificate-radius.md)."""
    if not math.isfinite(frob_radius):
        return float("inf")
    s = frob_radius / (2.0 * math.sqrt(2.0))
    return 180.0 if s >= 1.0 else math.degrees(2.0 * math.asin(s))
