"""One leave-one-out test and one Newton kernel for the range fix in d = 3 and d = 2 (declared
tag height), each checked against an oracle that shares no code with it (numpy / scipy)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import least_squares, minimize
from scipy.stats import chi2

from autotight_ros.estimators.consistency import leave_one_out
from autotight_ros.estimators.range_height import fit_horizontal, newton_2d
from autotight_ros.kernels.range_consensus import levenberg_marquardt
from autotight_ros.local.q_solvers import levenberg_marquardt_range_q


def _ranges(x, A):
    return np.sqrt(((A - x[None, :]) ** 2).sum(axis=1))


def _oracle_loo(A, r, s, x, dim, level):
    """Deleted residuals by refitting the linearised model without each row (finite-difference
    Jacobian, lstsq), the worst one's t^2 and the Bonferroni bound; 'untestable' when a refit
    is rank deficient."""
    n = len(r)
    h = 1e-6
    J = np.empty((n, dim))
    for j in range(dim):
        dx = np.zeros(3)
        dx[j] = h
        J[:, j] = (_ranges(x + dx, A) - _ranges(x - dx, A)) / (2 * h) / s
    e = (r - _ranges(x, A)) / s
    t2 = np.empty(n)
    for k in range(n):
        keep = np.arange(n) != k
        Jk = J[keep]
        if np.linalg.matrix_rank(Jk, tol=1e-6) < dim:
            return k, math.inf, None
        beta = np.linalg.lstsq(Jk, e[keep], rcond=None)[0]
        cov = np.linalg.inv(Jk.T @ Jk)
        t2[k] = (e[k] - J[k] @ beta) ** 2 / (1.0 + J[k] @ cov @ J[k])
    bound = chi2.ppf(1.0 - (1.0 - level) / n, 1)
    k = int(np.argmax(t2))
    return k, float(t2[k]), bound


def _fit(A, r, s, x0, dim):
    z = x0[2]

    def res(p):
        q = np.concatenate([p, [z]]) if dim == 2 else p
        return (r - _ranges(q, A)) / s

    p = least_squares(res, x0[:dim], xtol=1e-14, ftol=1e-14, gtol=1e-14).x
    return np.concatenate([p, [z]]) if dim == 2 else p


@pytest.mark.parametrize("dim", [2, 3])
def test_leave_one_out_matches_refit_oracle(dim):
    rng = np.random.default_rng(7 + dim)
    level = 0.999
    agree = fails = 0
    for trial in range(60):
        n = int(rng.integers(dim + 2, 9))
        A = np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-5, 5, n), rng.uniform(0, 3, n)])
        x = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), 1.0])
        s = rng.uniform(0.03, 0.1, n)
        r = _ranges(x, A) + s * rng.normal(size=n)
        r[int(rng.integers(n))] += rng.uniform(0, 8) * s[0]  # some fail, some pass
        xf = _fit(A, r, s, x, dim)
        got = leave_one_out(A, r, s, xf, level, dim)
        k, t2, bound = _oracle_loo(A, r, s, xf, dim, level)
        assert bound is not None
        if t2 > bound * (1 + 1e-4):
            fails += 1
            assert got is not None and got.anchor == k
            assert got.t2 == pytest.approx(t2, rel=1e-4)
            assert got.bound == pytest.approx(bound, rel=1e-9)
            agree += 1
        elif t2 < bound * (1 - 1e-4):
            assert got is None
            agree += 1
    assert agree >= 55 and 5 <= fails <= 55


@pytest.mark.parametrize("dim", [2, 3])
def test_leave_one_out_untestable_is_a_failure(dim):
    """An anchor whose direction no other anchor shares (leverage 1): its range cannot be
    checked by the others, so the fix is refused (t^2 = inf), as the oracle finds the refit
    rank deficient."""
    x = np.array([0.0, 0.0, 1.0])
    if dim == 2:  # the others on the x axis through the tag, at the tag height
        A = np.array([[3.0, 0, 1.0], [-2.0, 0, 1.0], [5.0, 0, 1.0], [-4.0, 0, 1], [0, 3.0, 1.0]])
    else:  # the others in the plane z = 1 through the tag
        A = np.array(
            [[3.0, 0, 1], [-2.0, 1, 1], [0.5, 4, 1], [-1, -3, 1], [2, 2, 1], [0.2, 0.1, 4.0]]
        )
    s = np.full(len(A), 0.05)
    r = _ranges(x, A) + 0.01
    k, t2, _ = _oracle_loo(A, r, s, x, dim, 0.999)
    got = leave_one_out(A, r, s, x, 0.999, dim)
    assert math.isinf(t2) and got is not None and math.isinf(got.t2)
    assert got.anchor == len(A) - 1
    # with too few ranges the test does not apply (the chi-square test is the test)
    assert leave_one_out(A[: dim + 1], r[: dim + 1], s[: dim + 1], x, 0.999, dim) is None


def _lifted_q(A, r, w, dim):
    """Q of sum_k w_k (r_k^2 - |a_k - p|^2)^2 with x = [1, p, |p|^2] (eq 26, written anew)."""
    a = A[:, :dim]
    R = np.column_stack([r * r - (a * a).sum(axis=1), 2 * a, -np.ones(len(r))])
    return R.T @ (w[:, None] * R)


@pytest.mark.parametrize("dim", [2, 3])
def test_generic_newton_reaches_the_scipy_minimum(dim):
    rng = np.random.default_rng(3 * dim)
    for _ in range(40):
        n = int(rng.integers(dim + 1, 9))
        A = rng.uniform(-1.5, 1.5, size=(n, 3))
        p = rng.uniform(-1, 1, size=3)
        r = np.sqrt(((A[:, :dim] - p[:dim]) ** 2).sum(axis=1)) + 0.02 * rng.normal(size=n)
        w = rng.uniform(0.5, 2.0, n)
        Q = _lifted_q(A, r, w, dim)

        def f(t):
            xx = np.concatenate([[1.0], t, [t @ t]])
            return xx @ Q @ xx

        start = p[:dim] + 0.3 * rng.normal(size=dim)
        ref = minimize(f, start, method="BFGS", options={"gtol": 1e-12}).x
        if dim == 2:
            got = newton_2d(Q, start)
        else:
            got = levenberg_marquardt_range_q(Q, start)[0]
        assert f(got) <= f(ref) + 1e-9 * max(1.0, f(ref))
        assert np.linalg.norm(got - ref) < 1e-4


def test_horizontal_fit_is_the_consensus_fit_at_fixed_height():
    rng = np.random.default_rng(5)
    for _ in range(30):
        n = int(rng.integers(4, 9))
        A = np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-5, 5, n), rng.uniform(0, 3, n)])
        x = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), 0.8])
        s = np.full(n, 0.05)
        r = _ranges(x, A) + s * rng.normal(size=n)
        start = x + np.array([0.3, -0.2, 0.0])
        got, c = fit_horizontal(A, r, s, 0.8, start[:2])
        ref = _fit(A, r, s, start, 2)
        assert got[2] == 0.8 and np.linalg.norm(got - ref) < 1e-6
        assert c == pytest.approx(float((((r - _ranges(ref, A)) / s) ** 2).sum()), rel=1e-6)
        # d = 3: the same kernel moves every coordinate
        x3, _ = levenberg_marquardt(A, r, 1.0 / s**2, start, 40, 3)
        assert np.linalg.norm(x3 - _fit(A, r, s, start, 3)) < 1e-6
