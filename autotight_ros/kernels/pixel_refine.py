"""Pixel-space Gauss-Newton of a stereo pose in one compiled call (paper 001 appendix E, eq 38).

``min_{C, p} sum_k r_k^T Sigma_p^-1 r_k`` with ``r_k = y_k - g(C (m_k - p))``, ``g`` the
rectified stereo projection of eq 38 (``[u_l, v_l, u_r, v_r]``), on the chart
``C = C_bar exp(-psi^)``, ``p = p_bar + delta p`` (``estimators.pixel_consistency``). Steps: the
Gauss-Newton step of the normal equations ``(J^T Sigma_p^-1 J) s = J^T Sigma_p^-1 r`` (Cholesky),
rotation part capped at pi / 2, backtracking by halving while the step factor is above 1e-4; stop
when no step lowers the cost, when the step is below ``step_tol`` or the cost decreases by less
than ``cost_rtol * max(f, 1)``. No decision is taken here (the caller tests the statistic).

Status codes: 0 fitted, 1 a landmark at or behind the camera at the start pose, 2 a non-finite
pixel. The numpy transcription of the same iteration is ``test/numpy_oracles.py``
(``pixel_refine``).
"""

from __future__ import annotations

import math

import numpy as np

from autotight_ros.kernels.backend import njit
from autotight_ros.kernels.small import cholesky_lower, cholesky_solve, exp_so3, spd_solve

FITTED, BEHIND_CAMERA, NON_FINITE = 0, 1, 2


@njit
def _rotate(C, a0, a1, a2):
    """``C a`` for a 3-vector ``a`` given by its components."""
    return (
        C[0, 0] * a0 + C[0, 1] * a1 + C[0, 2] * a2,
        C[1, 0] * a0 + C[1, 1] * a1 + C[1, 2] * a2,
        C[2, 0] * a0 + C[2, 1] * a1 + C[2, 2] * a2,
    )


@njit
def _camera_point(lm, k, C, p):
    """``(r, C r)`` with ``r = m_k - p``: landmark k relative to the camera position (world axes)
    and in the camera frame (the world-to-camera transform of eq 38, ``C (m - p)``), each as
    three components; the one place the pixel kernels transform a landmark."""
    r0, r1, r2 = lm[k, 0] - p[0], lm[k, 1] - p[1], lm[k, 2] - p[2]
    x, y, z = _rotate(C, r0, r1, r2)
    return r0, r1, r2, x, y, z


@njit
def _project(lm, C, p, fu, fv, cu, cv, b, pred):
    """Pixels ``pred`` (N,4) of eq 38 at (C, p); False (and the rest unwritten) at the first
    landmark whose camera-frame depth is not positive."""
    n = lm.shape[0]
    for k in range(n):
        _, _, _, x, y, z = _camera_point(lm, k, C, p)
        if not z > 0.0:
            return False
        iz = 1.0 / z
        pred[k, 0] = fu * x * iz + cu
        pred[k, 1] = fv * y * iz + cv
        pred[k, 2] = fu * (x - b) * iz + cu
        pred[k, 3] = pred[k, 1]
    return True


@njit
def _jacobian(lm, C, p, fu, fv, b, J):
    """Jacobian ``J`` (N,4,6) of the eq 38 pixels at (C, p) over ``[delta p, psi]`` (every
    depth positive: :func:`_project` returned True at (C, p))."""
    n = lm.shape[0]
    for k in range(n):
        r0, r1, r2, x, y, z = _camera_point(lm, k, C, p)
        iz = 1.0 / z
        # d pixels / d camera point (rows u_l, v_l, u_r; v_r = v_l)
        a00, a02 = fu * iz, -fu * x * iz * iz
        a11, a12 = fv * iz, -fv * y * iz * iz
        a22 = -fu * (x - b) * iz * iz
        for j in range(3):
            # d camera point / d delta p = -C; d / d psi = C rel^ (column j of C hat(rel))
            e0, e1, e2 = -C[0, j], -C[1, j], -C[2, j]
            if j == 0:
                h0, h1, h2 = 0.0, r2, -r1
            elif j == 1:
                h0, h1, h2 = -r2, 0.0, r0
            else:
                h0, h1, h2 = r1, -r0, 0.0
            f0, f1, f2 = _rotate(C, h0, h1, h2)
            J[k, 0, j] = a00 * e0 + a02 * e2
            J[k, 1, j] = a11 * e1 + a12 * e2
            J[k, 2, j] = a00 * e0 + a22 * e2
            J[k, 3, j] = J[k, 1, j]
            J[k, 0, 3 + j] = a00 * f0 + a02 * f2
            J[k, 1, 3 + j] = a11 * f1 + a12 * f2
            J[k, 2, 3 + j] = a00 * f0 + a22 * f2
            J[k, 3, 3 + j] = J[k, 1, 3 + j]


@njit
def _cost(px, pred, info_p):
    n = px.shape[0]
    f = 0.0
    for k in range(n):
        for a in range(4):
            ra = px[k, a] - pred[k, a]
            for c in range(4):
                f += ra * info_p[a, c] * (px[k, c] - pred[k, c])
    return f


@njit
def _all_finite(J):
    n = J.shape[0]
    for k in range(n):
        for a in range(4):
            for j in range(6):
                if not math.isfinite(J[k, a, j]):
                    return False
    return True


@njit
def _normal_equations(px, pred, J, info_p, A, g):
    """A = sum J^T Sigma_p^-1 J (6x6), g = sum J^T Sigma_p^-1 r.

    ``Sigma_p^-1 J`` sums only the nonzero entries of ``Sigma_p^-1`` (4 or 6 of 16), in the
    order of the full sum: a zero entry adds a signed zero to a partial sum that starts at +0
    and so is never -0, which leaves it unchanged, as long as J is finite (else 0 * inf is
    NaN: then every entry is summed)."""
    A[:, :] = 0.0
    g[:] = 0.0
    n = px.shape[0]
    WJ = np.empty((4, 6))
    cols = np.empty((4, 4), dtype=np.int64)
    count = np.zeros(4, dtype=np.int64)
    finite = _all_finite(J)
    for a in range(4):
        for c in range(4):
            if not (finite and info_p[a, c] == 0.0):
                cols[a, count[a]] = c
                count[a] += 1
    for k in range(n):
        for a in range(4):
            for j in range(6):
                s = 0.0
                for q in range(count[a]):
                    c = cols[a, q]
                    s += info_p[a, c] * J[k, c, j]
                WJ[a, j] = s
        for i in range(6):
            for a in range(4):
                g[i] += WJ[a, i] * (px[k, a] - pred[k, a])
            for j in range(i, 6):
                s = 0.0
                for a in range(4):
                    s += J[k, a, i] * WJ[a, j]
                A[i, j] += s
    for i in range(6):
        for j in range(i):
            A[i, j] = A[j, i]


@njit
def _log_so3(R):
    """Rotation vector of R (inverse Rodrigues; near pi from the symmetric part)."""
    c = max(-1.0, min(1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
    th = math.acos(c)
    w0, w1, w2 = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    out = np.empty(3)
    if th < 1e-8:
        out[0], out[1], out[2] = 0.5 * w0, 0.5 * w1, 0.5 * w2
    elif th < 3.0:
        s = 0.5 * th / math.sin(th)
        out[0], out[1], out[2] = s * w0, s * w1, s * w2
    else:  # R = c I + (1 - c) a a^T + sin(th) a^: the axis from the diagonal, signs from R + R^T
        d = 1.0 - c
        a0 = math.sqrt(max(0.0, (R[0, 0] - c) / d))
        a1 = math.sqrt(max(0.0, (R[1, 1] - c) / d))
        a2 = math.sqrt(max(0.0, (R[2, 2] - c) / d))
        if a0 >= a1 and a0 >= a2:
            a1 = math.copysign(a1, R[0, 1] + R[1, 0])
            a2 = math.copysign(a2, R[0, 2] + R[2, 0])
        elif a1 >= a2:
            a0 = math.copysign(a0, R[0, 1] + R[1, 0])
            a2 = math.copysign(a2, R[1, 2] + R[2, 1])
        else:
            a0 = math.copysign(a0, R[0, 2] + R[2, 0])
            a1 = math.copysign(a1, R[1, 2] + R[2, 1])
        nrm = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        if a0 * w0 + a1 * w1 + a2 * w2 < 0.0:
            nrm = -nrm
        out[0], out[1], out[2] = th * a0 / nrm, th * a1 / nrm, th * a2 / nrm
    return out


@njit
def chart_distance2(C0, p0, C, p, info):
    """``e^T info e`` with ``e = [p - p0, psi]``, ``C = C0 exp(-psi^)`` (the fit's chart)."""
    psi = -_log_so3(C0.T @ C)
    e = np.empty(6)
    for i in range(3):
        e[i] = p[i] - p0[i]
        e[3 + i] = psi[i]
    d2 = 0.0
    for i in range(6):
        for j in range(6):
            d2 += e[i] * info[i, j] * e[j]
    return d2


@njit
def refine(lm, px, C0, p0, fu, fv, cu, cv, b, info_p, max_iterations, step_tol, cost_rtol):
    """``(C, p, cost, cost at the start, information at the start (6x6), information at the
    fit (6x6), status, iterations, d2)`` of the pixel-space fit from ``(C0, p0)`` (module
    docstring; ``info_p = Sigma_p^-1``, 4x4; ``d2``: :func:`chart_distance2` of the start from
    the fit under the information at the start)."""
    n = lm.shape[0]
    pred = np.zeros((n, 4))
    J = np.zeros((n, 4, 6))
    A = np.zeros((6, 6))
    g = np.zeros(6)
    info0 = np.full((6, 6), np.nan)
    C, p = C0.copy(), p0.copy()
    if not _project(lm, C, p, fu, fv, cu, cv, b, pred):
        return C, p, math.inf, math.inf, info0, info0.copy(), BEHIND_CAMERA, 0, math.inf
    for k in range(n):
        for a in range(4):
            if not math.isfinite(px[k, a]):
                return C, p, math.inf, math.inf, info0, info0.copy(), NON_FINITE, 0, math.inf
    _jacobian(lm, C, p, fu, fv, b, J)
    f = _cost(px, pred, info_p)
    f0 = f
    _normal_equations(px, pred, J, info_p, A, g)
    info0 = A.copy()
    predc = np.zeros((n, 4))
    prev = math.inf
    it = 0
    # invariant: (A, g) are the normal equations at (C, p) (a trial step's Jacobian is formed
    # only once the step is taken)
    for it in range(1, max_iterations + 1):
        step, ok = spd_solve(A, g)
        if not ok:
            break
        rot = math.sqrt(step[3] * step[3] + step[4] * step[4] + step[5] * step[5])
        tra = math.sqrt(step[0] * step[0] + step[1] * step[1] + step[2] * step[2])
        if not (math.isfinite(rot) and math.isfinite(tra)):
            break  # absurd pixels (finite but huge) give steps whose norm overflows
        if rot > 0.5 * math.pi:  # trust region on the rotation (exp near-linear below pi / 2)
            for i in range(6):
                step[i] *= 0.5 * math.pi / rot
        alpha, moved = 1.0, False
        while alpha > 1e-4:
            E = exp_so3(-alpha * step[3], -alpha * step[4], -alpha * step[5])
            Cc = C @ E
            pc = p + alpha * step[:3]
            if _project(lm, Cc, pc, fu, fv, cu, cv, b, predc):
                fc = _cost(px, predc, info_p)
                if fc <= f:
                    C, p, f, moved = Cc, pc, fc, True
                    pred, predc = predc, pred
                    break
            alpha *= 0.5
        if moved:
            _jacobian(lm, C, p, fu, fv, b, J)
            _normal_equations(px, pred, J, info_p, A, g)
        big = 0.0
        for i in range(6):
            big = max(big, abs(alpha * step[i]))
        if not moved or big < step_tol or prev - f <= cost_rtol * max(f, 1.0):
            break
        prev = f
    return C, p, f, f0, info0, A.copy(), FITTED, it, chart_distance2(C0, p0, C, p, info0)


@njit
def cost_at(lm, px, C, p, fu, fv, cu, cv, b, info_p):
    """Pixel cost at (C, p); inf when a landmark is at or behind the camera."""
    n = lm.shape[0]
    f = 0.0
    for k in range(n):
        _, _, _, x, y, z = _camera_point(lm, k, C, p)
        if not z > 0.0:
            return math.inf
        e0 = px[k, 0] - (fu * x / z + cu)
        e1 = px[k, 1] - (fv * y / z + cv)
        e2 = px[k, 2] - (fu * (x - b) / z + cu)
        e3 = px[k, 3] - (fv * y / z + cv)
        f += (
            info_p[0, 0] * e0 * e0
            + 2.0 * info_p[0, 2] * e0 * e2
            + info_p[2, 2] * e2 * e2
            + info_p[1, 1] * e1 * e1
            + info_p[3, 3] * e3 * e3
        )
    return f


@njit
def secant_ratios(lm, px, C, p, fu, fv, cu, cv, b, info_p, V, sig, k):
    """Per column v_i of V (6x6) with std ``sig[i]``: the mean cost rise at
    ``exp(-/+ k sig_i v_i)`` from (C, p) (the mean cancels the cubic term), over k^2 (1 for a
    quadratic cost; below 1 the cost is flatter than the information says), and the lowest cost
    met (below the cost at (C, p): a better basin)."""
    f0 = cost_at(lm, px, C, p, fu, fv, cu, cv, b, info_p)
    out = np.empty(6)
    lowest = f0
    for i in range(6):
        rise = 0.0
        for sgn in (-1.0, 1.0):
            s = sgn * k * sig[i]
            E = exp_so3(-s * V[3, i], -s * V[4, i], -s * V[5, i])
            pc = p.copy()
            for j in range(3):
                pc[j] += s * V[j, i]
            fc = cost_at(lm, px, C @ E, pc, fu, fv, cu, cv, b, info_p)
            lowest = min(lowest, fc)
            rise += 0.5 * (fc - f0)
        out[i] = rise / (k * k)
    return out, lowest


@njit
def twin_pose(lm, C, p):
    """``(C2, p2, ok)``: the planar twin of (C, p) (``estimators.pixel_consistency.twin_start``):
    the landmarks' best-fit plane turned about its centroid so that its camera-frame normal is
    mirrored about the line of sight to the centroid; ok False for fewer than 3 landmarks, a
    centroid not in front of the camera or a plane that faces the camera (no twin)."""
    n = lm.shape[0]
    C2, p2 = C.copy(), p.copy()
    if n < 3:
        return C2, p2, False
    c = np.zeros(3)
    for k in range(n):
        for j in range(3):
            c[j] += lm[k, j] / n
    S = np.zeros((3, 3))
    for k in range(n):
        for a in range(3):
            for b in range(3):
                S[a, b] += (lm[k, a] - c[a]) * (lm[k, b] - c[b])
    w, V = np.linalg.eigh(S)
    normal = V[:, 0]
    c_cam = C @ (c - p)
    dist = math.sqrt(c_cam[0] ** 2 + c_cam[1] ** 2 + c_cam[2] ** 2)
    if not (c_cam[2] > 0.0 and dist > 0.0):
        return C2, p2, False
    sight = c_cam / dist
    nc = C @ normal
    ns = nc[0] * sight[0] + nc[1] * sight[1] + nc[2] * sight[2]
    if ns < 0.0:
        nc = -nc
        ns = -ns
    mir = 2.0 * ns * sight - nc
    ax0 = nc[1] * mir[2] - nc[2] * mir[1]
    ax1 = nc[2] * mir[0] - nc[0] * mir[2]
    ax2 = nc[0] * mir[1] - nc[1] * mir[0]
    sin_a = math.sqrt(ax0 * ax0 + ax1 * ax1 + ax2 * ax2)
    cos_a = nc[0] * mir[0] + nc[1] * mir[1] + nc[2] * mir[2]
    if sin_a < 1e-9:
        return C2, p2, False
    ang = math.atan2(sin_a, cos_a) / sin_a
    Rf = exp_so3(ax0 * ang, ax1 * ang, ax2 * ang)
    C2 = Rf @ C
    p2 = p + C.T @ c_cam - C2.T @ c_cam
    return C2, p2, True


@njit
def segment_widen(lm, px, C, p, e, f, fu, fv, cu, cv, b, info_p, cov, delta, probes):
    """``cov`` after the rank-one updates of ``estimators.pixel_consistency.segment_covariance``
    at the probes ``s e`` (s in ``probes``) of the chart segment from (C, p) along ``e``."""
    out = cov.copy()
    d = np.empty(6)
    for s in probes:
        for i in range(6):
            d[i] = s * e[i]
        Cs = C @ exp_so3(-d[3], -d[4], -d[5])
        c = cost_at(lm, px, Cs, p + d[:3], fu, fv, cu, cv, b, info_p) - f
        if not c <= delta:
            continue
        c = max(c, 1.0)
        L, ok = cholesky_lower(out)
        if not ok:
            return out
        y = cholesky_solve(L, d)
        maha = 0.0
        for i in range(6):
            maha += d[i] * y[i]
        if maha > c:
            a = (maha / c - 1.0) / maha
            for i in range(6):
                for j in range(6):
                    out[i, j] += a * d[i] * d[j]
    return out


#: codes of :func:`consistency_fit`: the fused path ran, or the caller must take the step-wise
#: path (``estimators.pixel_consistency``: a restart from the disparity-free start, a landmark
#: behind the camera, a non-finite pixel), or only the segment widening is left to it
#: (``FUSED_SEGMENT``: the rotation from the fit to its planar twin is near pi, where the chart
#: difference takes ``so3.log_so3``; every other output is final)
FUSED_DONE, FUSED_STEPWISE, FUSED_SEGMENT = 0, 1, 2


@njit
def _position(C, p):
    """``Pose(C, t=C @ p).position`` (``C^T (C p)``, both products as numpy forms them: BLAS)."""
    t = C @ p
    return C.T @ t


@njit
def _covariance(info):
    """``(info^-1, ok)`` through the eigen-decomposition (``pixel_consistency.covariance``):
    ok False when ``info`` is not finite or not positive definite."""
    cov = np.zeros((6, 6))
    for i in range(6):
        for j in range(6):
            if not math.isfinite(info[i, j]):
                return cov, False
    w, V = np.linalg.eigh(0.5 * (info + info.T))
    if not w[0] > 1e-12 * max(w[5], 0.0) or not w[5] > 0.0:
        return cov, False
    Vw = V / w
    cov = Vw @ V.T
    return 0.5 * (cov + cov.T), True


@njit
def _secant_widen(lm, px, C, p, fu, fv, cu, cv, b, info_p, cov, k):
    """``pixel_consistency.secant_covariance``: ``cov`` widened along its principal directions
    where the cost rise at ``k`` sigmas is below ``k^2`` (never narrowed)."""
    w, V = np.linalg.eigh(0.5 * (cov + cov.T))
    for i in range(6):
        w[i] = max(w[i], 0.0)
    rho, _ = secant_ratios(lm, px, C, p, fu, fv, cu, cv, b, info_p, V, np.sqrt(w), k)
    ws = np.empty(6)
    for i in range(6):
        r = rho[i]
        if r < 1e-6:
            r = 1e-6
        elif r > 1.0:
            r = 1.0
        ws[i] = w[i] * (1.0 / r)
    out = (V * ws) @ V.T
    return 0.5 * (out + out.T)


@njit
def consistency_fit(
    lm, px, C0, p0, fu, fv, cu, cv, b, info_p, max_iterations, step_tol, cost_rtol,
    restart_above, delta, probes,
):  # fmt: skip
    """The whole pixel-space check of ``estimators.pixel_consistency.refine`` in one call when no
    restart is needed (paper 001 eq 38): the fit from ``(C0, p0)``, the fit from its planar twin
    (:func:`twin_pose`) kept when distinct and lower, the covariance at the fit, its secant and
    segment widening (``delta > 0``). Returns ``(code, C, p, f, f0, d2, info0, info_fit,
    restarted, second, cov_fit, has_cov, C_twin, p_twin)``; with ``code == FUSED_STEPWISE`` the
    rest is not to be used (the caller runs the step-wise path, which handles those cases); with
    ``FUSED_SEGMENT`` ``cov_fit`` is the secant-widened covariance still to be widened along the
    segment to the twin ``(C_twin, p_twin)`` (:func:`twin_pose`'s output) by the caller."""
    C, p, f, f0, info0, info_fit, status, _, d2 = refine(
        lm, px, C0, p0, fu, fv, cu, cv, b, info_p, max_iterations, step_tol, cost_rtol
    )
    cov = np.zeros((6, 6))
    if status != FITTED or not f <= restart_above:
        return (
            FUSED_STEPWISE, C, p, f, f0, d2, info0, info_fit, False, math.inf, cov, False, C, p,
        )  # fmt: skip
    restarted = False
    second = math.inf
    have_twin = False
    Ctw, ptw, ptw_raw = C, p, p
    if delta > 0.0:
        C2, p2, have_twin = twin_pose(lm, C, p)
        if have_twin:
            Ctw, ptw, ptw_raw = C2, _position(C2, p2), p2
            Ct, pt, ft, _, _, info_t, status_t, _, _ = refine(
                lm, px, Ctw, ptw, fu, fv, cu, cv, b, info_p, max_iterations, step_tol, cost_rtol
            )
            if status_t == FITTED and chart_distance2(C, p, Ct, pt, info_fit) > delta:
                if ft < f:
                    C, p, f, info_fit, ft = Ct, pt, ft, info_t, f
                    restarted = True
                second = ft
    cov, has_cov = _covariance(info_fit)
    if delta > 0.0 and has_cov:
        cov = _secant_widen(lm, px, C, p, fu, fv, cu, cv, b, info_p, cov, math.sqrt(delta))
        if have_twin:
            # chart difference fit -> twin start (pixel_consistency.chart_difference)
            pf = _position(C, p)
            R = C.T @ Ctw
            c = max(-1.0, min(1.0, 0.5 * ((R[0, 0] + R[1, 1] + R[2, 2]) - 1.0)))
            th = math.acos(c)
            if th > 3.0:  # near pi: the caller's log (so3.log_so3) and segment widening
                if restarted:
                    d2 = chart_distance2(C0, p0, C, p, info0)
                return (
                    FUSED_SEGMENT, C, p, f, f0, d2, info0, info_fit, restarted, second, cov,
                    has_cov, Ctw, ptw_raw,
                )  # fmt: skip
            s = 1.0 if th < 1e-8 else th / math.sin(th)
            w = (R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1])
            e = np.empty(6)
            for i in range(3):
                e[i] = ptw[i] - pf[i]
                e[3 + i] = -(0.5 * w[i] * s)
            cov = segment_widen(lm, px, C, pf, e, f, fu, fv, cu, cv, b, info_p, cov, delta, probes)
            cov = 0.5 * (cov + cov.T)
    if restarted:
        d2 = chart_distance2(C0, p0, C, p, info0)
    return FUSED_DONE, C, p, f, f0, d2, info0, info_fit, restarted, second, cov, has_cov, C, p
