"""The per-pose numbers of the lower bound's round-off allowance and of the published cost in one
compiled call each (docs/certificate-radius.md, "Round-off of building Q", "Published cost",
"Dynamic range"): ``sigma = |P|_F`` of ``problems.range_only.range_cost_roundoff`` /
``problems.wahba.wahba_cost_roundoff`` (their numpy forms are the reference, test/test_kernels.py),
the direct weighted range cost (eq 26) with the weight span, and the trace / determinant bound of
the Wahba weight span (``estimators.wahba.weight_span``)."""

from __future__ import annotations

import math

import numpy as np

from autotight_ros.kernels.backend import njit
from autotight_ros.kernels.wahba_terms import wahba_cost_matrix


@njit
def range_sigma(a, r, sig, weighted, abar, s):
    """|P|_F, P = |R|^T diag(w) |R| with rows ``[d_k^2 + |m_k|^2, 2 |m_k|, 1]`` of the data
    centred on ``abar`` and scaled by 1/s (the z-lifted Q of ``certified_fix``), w_k = 1 /
    (4 v (d_k^2 + v)), v = (sigma_k / s)^2 when ``weighted``, else 1."""
    P = np.zeros((5, 5))
    row = np.empty(5)
    for k in range(r.shape[0]):
        c0 = (a[k, 0] - abar[0]) / s
        c1 = (a[k, 1] - abar[1]) / s
        c2 = (a[k, 2] - abar[2]) / s
        rc = r[k] / s
        w = 1.0
        if weighted:
            v = (sig[k] / s) ** 2
            w = 1.0 / (4.0 * v * (rc * rc + v))
        row[0] = rc * rc + (c0 * c0 + c1 * c1 + c2 * c2)
        row[1], row[2], row[3], row[4] = 2.0 * abs(c0), 2.0 * abs(c1), 2.0 * abs(c2), 1.0
        for i in range(5):
            wi = w * row[i]
            for j in range(5):
                P[i, j] += wi * row[j]
    total = 0.0
    for i in range(5):
        for j in range(5):
            total += P[i, j] * P[i, j]
    return math.sqrt(total)


@njit
def range_published(a, r, sig, weighted, pos):
    """(cost, weight span) at ``pos`` from the raw data: ``sum_k w_k (d_k^2 - |m_k - pos|^2)^2``
    (weighted eq 26, w_k = 1 / (4 sigma_k^2 (d_k^2 + sigma_k^2)); 1 unweighted) and max w / min w
    (1 unweighted); (NaN, NaN) when a sigma is not finite and > 0."""
    cost, w_max, w_min = 0.0, 0.0, math.inf
    for k in range(r.shape[0]):
        w = 1.0
        if weighted:
            sk = sig[k]
            if not (math.isfinite(sk) and sk > 0.0):
                return math.nan, math.nan
            v = sk * sk
            w = 1.0 / (4.0 * v * (r[k] * r[k] + v))
        d0, d1, d2 = a[k, 0] - pos[0], a[k, 1] - pos[1], a[k, 2] - pos[2]
        e = r[k] * r[k] - (d0 * d0 + d1 * d1 + d2 * d2)
        cost += w * e * e
        w_max, w_min = max(w_max, w), min(w_min, w)
    span = w_max / w_min if w_min > 0.0 else math.inf
    return cost, span


@njit
def wahba_sigma(mc, p, W, s, p_bar):
    """|P|_F, P = sum_k Abar_k^T |W_k| Abar_k with ``Abar_k = [|m_k| kron I, I, |p_k| + |p_bar|]``
    of the centred data scaled by 1/s (``problems.wahba.wahba_cost_roundoff``)."""
    n = mc.shape[0]
    m = np.empty((n, 3))
    q = np.empty((n, 3))
    Wa = np.empty((n, 3, 3))
    for k in range(n):
        for i in range(3):
            m[k, i] = -abs(mc[k, i] / s)
            q[k, i] = abs(p[k, i] / s) + abs(p_bar[i])
            for j in range(3):
                Wa[k, i, j] = abs(W[k, i, j])
    P = wahba_cost_matrix(m, q, Wa)
    total = 0.0
    for i in range(13):
        for j in range(13):
            total += P[i, j] * P[i, j]
    return math.sqrt(total)


@njit
def cost_terms(sigma, gamma_data, gamma_q, one_gamma_4, q_scale, cost_n, B):
    """``problems.base.CostRoundoff.terms``: (cost_up_n, allowance_n) in conditioned units
    (Q / q_scale) of the forward error of building Q (docs/certificate-radius.md, "Round-off of
    building Q"): ``s = sigma / q_scale (1 + gamma_4)`` (``one_gamma_4``: the rounding of sigma
    and of the division), ``a = gamma_data sqrt(s B)``, ``b = gamma_q s B``, ``f(x_hat) <=
    (sqrt(cost_n + b) + a)^2`` and the allowance ``2 a sqrt(cost_up) + a^2 + b``; (inf, inf)
    without a finite B >= 0 or a finite sigma."""
    if not (math.isfinite(B) and B >= 0.0 and math.isfinite(sigma)):
        return math.inf, math.inf
    s = sigma / q_scale * one_gamma_4
    a = gamma_data * math.sqrt(s * B)
    b = gamma_q * s * B
    r = math.sqrt(max(cost_n, 0.0) + b) + a
    cost_up = r * r
    return cost_up, 2.0 * a * math.sqrt(cost_up) + a * a + b


@njit
def weight_span_bound(W):
    """(max_k tr W_k, min_k det W_k / (tr W_k / 2)^2): lambda_max <= tr and lambda_min >= det /
    (tr / 2)^2 of each symmetric definite W_k (the other two eigenvalues have a product <=
    (tr / 2)^2), so their ratio bounds the span of the weights when the second is > 0."""
    tr_max, low = -math.inf, math.inf
    for k in range(W.shape[0]):
        w = W[k]
        tr = w[0, 0] + w[1, 1] + w[2, 2]
        det = (
            w[0, 0] * (w[1, 1] * w[2, 2] - w[1, 2] * w[2, 1])
            - w[0, 1] * (w[1, 0] * w[2, 2] - w[1, 2] * w[2, 0])
            + w[0, 2] * (w[1, 0] * w[2, 1] - w[1, 1] * w[2, 0])
        )
        tr_max = max(tr_max, tr)
        low = min(low, det / (0.25 * tr * tr))
    return tr_max, low


@njit
def wahba_cost(m, p, W, C, t):
    """``sum_k e_k^T W_k e_k``, e_k = p_k - C m_k + t, at the pose (C, t) from the raw data
    (paper 001 eq 18; ``problems.wahba.cost`` is its numpy form)."""
    total = 0.0
    e = np.empty(3)
    for k in range(m.shape[0]):
        for i in range(3):
            e[i] = p[k, i] - (C[i, 0] * m[k, 0] + C[i, 1] * m[k, 1] + C[i, 2] * m[k, 2]) + t[i]
        for i in range(3):
            total += e[i] * (W[k, i, 0] * e[0] + W[k, i, 1] * e[1] + W[k, i, 2] * e[2])
    return total
