"""The local step of the Wahba ``local_certify`` strategy as one compiled call (paper 001
Problem 18; docs/ARCHITECTURE.md "One route").

:func:`local_certify_wahba` is what ``SolverCore.run_local_certify`` calls for a Wahba pose
(through ``estimators.wahba._WahbaAdapter.local_step``): Q of the centred, scaled data
(``wahba_terms.wahba_cost_matrix``), the initial guess(es) and the shift (``q_initial_guess``,
``closed_form``, ``shifted``), Newton from each start or from the given one
(``wahba_newton.gauss_newton_wahba``), the re-centring, the certificate preamble
(``certificate.preamble``), the rotation-frame candidates (``frame_setup``, ``family_start``,
``family_step``, ``to_original``, ``certificate_matrix``) with their round-off allowances
(``radius.roundoff``) and verdicts, the bound B >= |x*|^2 (``norm_bound_constants``), and for the last
candidate the radius (``radius.radius_of_eigh``), the covariance (``information``) and the
rotation variance (``radius.max_rotation_variance``). Each candidate's H is decomposed once,
with eigenvectors (``dsyevd``), for the test and the radius.

The candidates are judged here by the one rule (``kernels.certificate.judge_trial`` with the
round-off terms of ``problems.base.CostRoundoff.terms``, ``kernels.roundoff.cost_terms``, and
``kernels.certificate.h_scale``: the same compiled functions ``sdp.judge`` calls), stopping at
the first certified or inconsistent one. Code ``OK`` (the last candidate certified, none
inconsistent) is a decision: the caller publishes it (``sdp.judge.Judge.publish``) without
asking the candidate sources again; ``nums`` then also holds the published translation, the cost
at the published pose and the weight span bound. Any other code hands back to the general
route (``sdp.certificate.Certifier.certify``), which judges the returned candidates again and
asks its other sources.

Return ``(code, C, Q, nums, trials, ys, hs, Qn, Qnx, MX, cov)``: ``code`` (``OK``, ...) says how
far it got; ``C`` the conditioned rotation of the local solution (t = 0 after the re-centring)
and ``Q`` the re-centred cost matrix; ``nums`` the scalars of ``NUMS``; the candidates (rows of
``TRIAL``, verdict included) in the order the frame source evaluates them; the certificate
preamble ``Qn, Qnx, MX``; ``cov`` the 6x6 covariance of the last candidate (code ``OK`` only);
``nums[N_SIGMA]`` the sigma of the forward error of building ``Q``
(``kernels.roundoff.wahba_sigma``: no second pass over the data).
"""

from __future__ import annotations

import math

import numpy as np

from autotight_ros.kernels.backend import njit
from autotight_ros.kernels.certificate import (
    certificate_matrix,
    family_start,
    family_step,
    frame_setup,
    h_scale,
    judge_trial,
    preamble,
    to_original,
)
from autotight_ros.kernels.radius import all_finite, max_rotation_variance, radius_of_eigh, roundoff
from autotight_ros.kernels.roundoff import cost_terms, wahba_cost, wahba_sigma, weight_span_bound
from autotight_ros.kernels.wahba_newton import gauss_newton_wahba
from autotight_ros.kernels.wahba_terms import (
    closed_form,
    information,
    norm_bound_constants,
    q_initial_guess,
    shifted,
    wahba_cost_matrix,
)

OK = 0  # frame candidates judged, the last one certified by the judge's rule, none inconsistent
CLOSED_FORM = 1  # closed form rejected the data (``nums[N_CLOSED]``: its status)
NOT_FINITE = 3  # Q or a candidate's H not finite: the certifier computes (and reports) it
INFEASIBLE = 4  # candidate infeasible (the certifier reports it)
NO_FRAME = 5  # rotation frame not applicable (Q_uu not PD): the frame proposes nothing
BOUND = 6  # sum of the weights not PD / B not finite: the certifier's own bound decides
NO_CANDIDATE = 7  # every frame candidate judged, none certified
INCONSISTENT = 8  # the last candidate's bound is above the feasible cost beyond round-off
#: codes after which the returned frame candidates are complete (the certifier uses them as
#: they are); after any other code past the local solve the certifier computes its own
FRAME_COMPLETE = (OK, NO_FRAME, NO_CANDIDATE, INCONSISTENT)

#: layout of ``nums``
NUMS = (
    "q_scale",
    "cost_n",
    "bound",
    "radius",
    "max_viol",
    "ev_c0",
    "ev_c5",
    "w0",
    "w5",
    "w_finite",
    "rot_var",
    "p_bar0",
    "p_bar1",
    "p_bar2",
    "closed_status",
    "sigma",
    "t0",
    "t1",
    "t2",
    "cost",
    "span_tr",
    "span_low",
)
N_PBAR = 11
N_CLOSED = 14
N_SIGMA = 15  # ``kernels.roundoff.wahba_sigma`` of the final shift (``CostRoundoff.sigma``)
#: code ``OK``: the published translation t (original units, ``_Conditioned.to_original``), the
#: cost at (C, t) from the raw data (``kernels.roundoff.wahba_cost``) and the weight span bound
#: (``kernels.roundoff.weight_span_bound`` of the symmetrised weights)
N_T, N_COST, N_SPAN = 16, 19, 20
#: columns of ``trials``: 0 least squares / 1 family Newton, lambda_min(H), second eigenvalue,
#: |H x|_inf, rho = y_0 / |A0|, round-off allowance of the inconsistency test; then the judge's
#: verdict (``kernels.certificate.judge_trial``): lower bound, rdg, inconsistent, certified,
#: cost_up_n, allowance_n, and ``scale_h`` (``kernels.certificate.h_scale``)
TRIAL = (
    "family",
    "min_eig",
    "second_eig",
    "eps",
    "rho",
    "roundoff",
    "lower",
    "rdg",
    "inconsistent",
    "certified",
    "cost_up",
    "allowance",
    "scale_h",
)
T_LOWER, T_RDG, T_INCONSISTENT, T_CERTIFIED, T_COST_UP, T_ALLOW, T_SCALE_H = range(6, 13)

# indices into ``params`` (one float vector, so the call stays short)
P_SCALE, P_RANK, P_BOTH, P_H_TARGET, P_NORM0, P_H_INDEX = 0, 1, 2, 3, 4, 5
P_MAX_ITER, P_TOL, P_NEWTON_STOP, P_STEP_FLOOR, P_MAX_BACKTRACK = 6, 7, 8, 9, 10
P_FRAME_STEPS, P_Z_RADIUS, P_RDG_MAX, P_EPS_MAX, P_RDG_FLOOR, P_ROUND, P_FEAS = (
    11,
    12,
    13,
    14,
    15,
    16,
    17,
)
P_HAS_INIT = 18
# the judge's round-off terms (``sdp.judge.judgement``, ``CostRoundoff`` of the estimator):
# gamma_data, gamma_q (per landmark count), the sigma margin (1 + gamma_8), 1 + gamma_4,
# gamma_16 (the scaling back) and the margin of ``h_scale``
P_GAMMA_DATA, P_GAMMA_Q, P_SIGMA_MARGIN, P_ONE_GAMMA_4, P_GAMMA_BACK, P_H_MARGIN = range(19, 25)
N_PARAMS = 25


@njit
def _candidate(Qn, x, y, cost_n, mats_rows, mats_flat, params, family, B, cu0, al0):
    """(finite, H, w, V, trial row) of multipliers y: H = sym(Qn + sum y_k M_k), its
    eigen-decomposition (one ``dsyevd`` with vectors, shared by the verdict and the radius),
    |H x|_inf, the round-off allowance and the judge's verdict (``judge_trial``, the one rule,
    with the forward error ``(cu0, al0)`` of building Q); finite False when H is not finite."""
    H = certificate_matrix(Qn, y, mats_flat)
    row = np.full(len(TRIAL), np.nan)
    if not all_finite(H):
        return False, H, np.zeros(H.shape[0]), H, row
    w, V = np.linalg.eigh(H)
    row[0], row[1], row[2] = family, w[0], w[1]
    row[3] = np.max(np.abs(H @ x))
    row[4] = y[0] / params[P_NORM0]
    rnd_tol = params[P_ROUND]
    row[5] = roundoff(mats_rows, x, params[P_H_TARGET], y, cost_n, rnd_tol)
    scale_h = h_scale(y, params[P_H_MARGIN])
    lower, gap, inconsistent, certified, cost_up, allow = judge_trial(
        cost_n,
        row[1],
        row[4],
        row[3],
        row[5],
        B,
        0.0,  # |H|_F: read only without a finite B (B is finite here)
        scale_h,
        cu0,
        al0,
        rnd_tol,
        params[P_GAMMA_BACK],
        params[P_RDG_MAX],
        params[P_EPS_MAX],
        params[P_RDG_FLOOR],
    )
    row[T_LOWER], row[T_RDG], row[T_COST_UP], row[T_ALLOW] = lower, gap, cost_up, allow
    row[T_INCONSISTENT] = 1.0 if inconsistent else 0.0
    row[T_CERTIFIED] = 1.0 if certified else 0.0
    row[T_SCALE_H] = scale_h
    return True, H, w, V, row


@njit
def _local_certify(
    mc,
    p,
    Ws,
    mbar,
    params,
    C_init,
    t_init,
    Ur,
    P0,
    Mc,
    fmats_flat,
    span_pinv,
    Sk_rows,
    N0,
    mats_rows,
    mats_flat,
    m_raw,
    W_raw,
):
    """See the module docstring. ``mc``: centred landmarks, ``p`` points, ``Ws`` symmetrised
    weights (``_Checked``); ``params`` the scalars named by ``P_*``; ``C_init``, ``t_init``: the
    start when ``params[P_HAS_INIT]`` (t in centred, scaled units, before the shift); the frame
    arrays as ``RotationFrame.kernel_arrays``; ``mats_rows`` / ``mats_flat`` the certifier's
    stacks. Returns ``(code, C, Q, nums, trials, ys, hs, Qn, Qnx, MX, cov)`` (unpacked)."""
    s = params[P_SCALE]
    rank = int(params[P_RANK])
    both = params[P_BOTH] > 0.0
    has_init = params[P_HAS_INIT] > 0.0
    n_steps = int(params[P_FRAME_STEPS])  # -1: no frame
    nc = mats_flat.shape[0]
    nums = np.full(len(NUMS), np.nan)
    n_rows = max(1 + n_steps, 0)
    trials = np.full((n_rows, len(TRIAL)), np.nan)
    ys = np.zeros((n_rows, nc))
    hs = np.zeros((n_rows, 13, 13))
    cov = np.zeros((6, 6))
    Qn, Qnx, MX = np.zeros((13, 13)), np.zeros(13), np.zeros((nc, 13))
    # --- _Conditioned(shift="initial")
    m_c = mc / s
    p_c = p / s
    Q1 = wahba_cost_matrix(m_c, p_c, Ws) * (s * s)
    have_closed = rank < 3 or both
    Cc, tc = np.eye(3), np.zeros(3)
    if have_closed:
        st, Cc, tc = closed_form(m_c, p_c, Ws)
        if st != 0:
            nums[N_CLOSED] = st
            return CLOSED_FORM, Cc, Q1, nums, trials[:0], ys[:0], hs[:0], Qn, Qnx, MX, cov
    from_q = False
    C0, t0 = Cc, tc
    if rank == 3:
        ok, Cq, tq = q_initial_guess(Q1)
        if ok:
            C0, t0, from_q = Cq, tq, True
    if not from_q and not have_closed:
        st, Cc, tc = closed_form(m_c, p_c, Ws)
        if st != 0:
            nums[N_CLOSED] = st
            return CLOSED_FORM, Cc, Q1, nums, trials[:0], ys[:0], hs[:0], Qn, Qnx, MX, cov
        C0, t0 = Cc, tc
    p_bar = -t0
    Q = shifted(Q1, p_bar)
    # --- _WahbaAdapter.local_solve: Newton from each start, the lowest cost kept
    max_iter, tol = int(params[P_MAX_ITER]), params[P_TOL]
    nstop, floor_step, nback = (
        params[P_NEWTON_STOP],
        params[P_STEP_FLOOR],
        int(params[P_MAX_BACKTRACK]),
    )
    if has_init:
        C0, t0 = C_init, t_init
    C, t, f, _, _ = gauss_newton_wahba(Q, C0, t0 + p_bar, max_iter, tol, nstop, floor_step, nback)
    if both and from_q and not has_init:
        C2, t2, f2, _, _ = gauss_newton_wahba(
            Q, Cc, tc + p_bar, max_iter, tol, nstop, floor_step, nback
        )
        if f2 < f:
            C, t, f = C2, t2, f2
    p_bar = p_bar - t
    Q = shifted(Q1, p_bar)
    for i in range(3):
        nums[N_PBAR + i] = p_bar[i]
    nums[N_SIGMA] = wahba_sigma(mc, p, Ws, s, p_bar)  # the round-off of building this Q
    # --- Certifier.certify at x = lift(C, 0)
    x = np.zeros(13)
    for j in range(3):
        for i in range(3):
            x[3 * j + i] = C[i, j]
    x[12] = 1.0
    h_target = params[P_H_TARGET]
    q_scale, Qn, Qnx, cost_n, MX, max_viol = preamble(Q, x, mats_rows, h_target)
    nums[0], nums[1], nums[4] = q_scale, cost_n, max_viol
    if not math.isfinite(q_scale):
        return NOT_FINITE, C, Q, nums, trials[:0], ys[:0], hs[:0], Qn, Qnx, MX, cov
    if not (max_viol <= params[P_FEAS] and math.isfinite(cost_n)):
        return INFEASIBLE, C, Q, nums, trials[:0], ys[:0], hs[:0], Qn, Qnx, MX, cov
    ok, wsum_min, t_c = norm_bound_constants(Q)
    if not ok:
        return BOUND, C, Q, nums, trials[:0], ys[:0], hs[:0], Qn, Qnx, MX, cov
    cost_upper = x @ Q @ x
    t_max = math.sqrt(max(cost_upper, 0.0) / wsum_min) + t_c
    B = 4.0 + t_max * t_max
    nums[2] = B
    if not math.isfinite(B):
        return BOUND, C, Q, nums, trials[:0], ys[:0], hs[:0], Qn, Qnx, MX, cov
    norm0, rnd_tol = params[P_NORM0], params[P_ROUND]
    # the forward error of building Q (``CostRoundoff.terms`` of ``_Conditioned.cost_roundoff``)
    sigma_c = nums[N_SIGMA] * (s * s) * params[P_SIGMA_MARGIN]
    cu0, al0 = cost_terms(
        sigma_c, params[P_GAMMA_DATA], params[P_GAMMA_Q], params[P_ONE_GAMMA_4], q_scale, cost_n, B
    )
    if n_steps < 0:  # no certificate frame for this constraint set
        return NO_FRAME, C, Q, nums, trials[:0], ys[:0], hs[:0], Qn, Qnx, MX, cov
    ok, S0, y0c, R, e, V = frame_setup(Qn, x, Ur, P0, Mc)
    if not ok:
        return NO_FRAME, C, Q, nums, trials[:0], ys[:0], hs[:0], Qn, Qnx, MX, cov
    count = 0
    done = False
    y, H, w, Vh = np.zeros(nc), np.zeros((13, 13)), np.zeros(13), np.zeros((13, 13))
    if e[0] > 0:  # canonical min-norm multipliers (frame_first)
        y = to_original(y0c, R, fmats_flat, span_pinv)
        ok, H, w, Vh, row = _candidate(
            Qn, x, y, cost_n, mats_rows, mats_flat, params, 0.0, B, cu0, al0
        )
        if not ok:
            return NOT_FINITE, C, Q, nums, trials[:0], ys[:0], hs[:0], Qn, Qnx, MX, cov
        trials[0], ys[0], hs[0] = row, y, H
        count = 1
        done = row[T_CERTIFIED] > 0.0
        if row[T_INCONSISTENT] > 0.0:
            return INCONSISTENT, C, Q, nums, trials[:1], ys[:1], hs[:1], Qn, Qnx, MX, cov
    k = N0.shape[1]
    if not done and k > 0:
        tt, kappa, e = family_start(S0, e)
        z = np.zeros(k)
        for step in range(n_steps):
            go, z, tt, kappa = family_step(
                S0, Sk_rows, z, tt, kappa, e, V, step, params[P_Z_RADIUS]
            )
            if not go:
                break
            y = to_original(y0c + N0 @ z, R, fmats_flat, span_pinv)
            ok, H, w, Vh, row = _candidate(
                Qn, x, y, cost_n, mats_rows, mats_flat, params, 1.0, B, cu0, al0
            )
            if not ok:
                return NOT_FINITE, C, Q, nums, trials[:0], ys[:0], hs[:0], Qn, Qnx, MX, cov
            trials[count], ys[count], hs[count] = row, y, H
            count += 1
            if row[T_INCONSISTENT] > 0.0:
                tr, yk, hk = trials[:count], ys[:count], hs[:count]
                return INCONSISTENT, C, Q, nums, tr, yk, hk, Qn, Qnx, MX, cov
            done = row[T_CERTIFIED] > 0.0
            if done:
                break
    tr, yk, hk = trials[:count], ys[:count], hs[:count]
    if not done:
        return NO_CANDIDATE, C, Q, nums, tr, yk, hk, Qn, Qnx, MX, cov
    # --- radius of the last candidate (Judge.lifted_radius, the scale_h of its verdict)
    scale_h = trials[count - 1, T_SCALE_H]
    nums[3] = radius_of_eigh(
        w, Vh, x, cost_n, y[0] / norm0, int(params[P_H_INDEX]), B, scale_h, rnd_tol
    )
    # --- _Conditioned.to_original and WahbaEstimator._information (H in the caller's units)
    t_out = s * (-p_bar) + C @ mbar
    ev_c, w, cov = information(H * q_scale, C, t_out, mbar, s)
    nums[5], nums[6], nums[7], nums[8] = ev_c[0], ev_c[5], w[0], w[5]
    finite = True
    for i in range(6):
        if not math.isfinite(w[i]):
            finite = False
    nums[9] = 1.0 if finite else 0.0
    nums[10] = max_rotation_variance(cov)
    # --- the published pose's cost from the raw data and the weight span bound
    # (WahbaEstimator.estimate: ``kernels.roundoff.wahba_cost``, ``weight_span``)
    for i in range(3):
        nums[N_T + i] = t_out[i]
    nums[N_COST] = wahba_cost(m_raw, p, W_raw, C, t_out)
    nums[N_SPAN], nums[N_SPAN + 1] = weight_span_bound(Ws)
    return OK, C, Q, nums, tr, yk, hk, Qn, Qnx, MX, cov


@njit
def local_certify_wahba(
    mc,
    p,
    Ws,
    mbar,
    params,
    C_init,
    t_init,
    Ur,
    P0,
    Mc,
    fmats_flat,
    span_pinv,
    Sk_rows,
    N0,
    mats_rows,
    mats_flat,
    m_raw,
    W_raw,
):
    """The step (module docstring) with its results packed into one vector: ``(code, count,
    buf)``, ``count`` candidate rows, ``buf`` laid out as :func:`layout` says (one array to box
    instead of ten: each returned array costs a few microseconds of boxing)."""
    code, C, Q, nums, tr, yk, hk, Qn, Qnx, MX, cov = _local_certify(
        mc,
        p,
        Ws,
        mbar,
        params,
        C_init,
        t_init,
        Ur,
        P0,
        Mc,
        fmats_flat,
        span_pinv,
        Sk_rows,
        N0,
        mats_rows,
        mats_flat,
        m_raw,
        W_raw,
    )
    nc, count = mats_flat.shape[0], tr.shape[0]
    size = 9 + len(NUMS) + 36 + 3 * 169 + 13 + (13 + count) * nc + count * (len(TRIAL) + 169)
    buf = np.empty(size)
    at = _put(buf, 0, C.ravel())
    at = _put(buf, at, nums)
    at = _put(buf, at, cov.ravel())
    at = _put(buf, at, Q.ravel())
    at = _put(buf, at, Qn.ravel())
    at = _put(buf, at, Qnx.ravel())
    at = _put(buf, at, MX.ravel())
    at = _put(buf, at, tr.ravel())
    at = _put(buf, at, yk.ravel())
    _put(buf, at, hk.ravel())
    return code, count, buf


@njit
def _put(buf, at, part):
    """Copy the 1-D ``part`` into ``buf`` from ``at``; the index after it."""
    for i in range(part.shape[0]):
        buf[at + i] = part[i]
    return at + part.shape[0]


def layout(nc: int, count: int) -> dict[str, tuple[int, int, tuple[int, ...]]]:
    """(start, stop, shape) in the packed ``buf`` of :func:`local_certify_wahba` of each result
    of the step, for ``nc`` multipliers and ``count`` candidate rows (the order of the buffer)."""
    shapes = (
        ("C", (3, 3)),
        ("nums", (len(NUMS),)),
        ("cov", (6, 6)),
        ("Q", (13, 13)),
        ("Qn", (13, 13)),
        ("Qnx", (13,)),
        ("MX", (nc, 13)),
        ("rows", (count, len(TRIAL))),
        ("ys", (count, nc)),
        ("hs", (count, 13, 13)),
    )
    out, at = {}, 0
    for name, shape in shapes:
        size = int(np.prod(shape))
        out[name] = (at, at + size, shape)
        at += size
    return out


def unpack(buf: np.ndarray, nc: int, count: int) -> dict[str, np.ndarray]:
    """The step's results as views of ``buf`` (:func:`layout`)."""
    return {k: buf[a:b].reshape(shape) for k, (a, b, shape) in layout(nc, count).items()}
