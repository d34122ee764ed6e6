"""Local solvers that need only the lifted cost matrix Q (the per-pose hot path).

Both problems have residuals that are *linear* in the lifted vector x, so the cost is ``x^T Q x``
and the Gauss-Newton normal equations are ``J^T J = L^T Q L`` and ``J^T e = L^T Q x``, with L the
Jacobian of x with respect to the local perturbation (paper 001 appendix B eq 35). After Q is
built (one O(N) product), every iteration is O(1) algebra on 13x13 (Wahba) or 5x5 (range-only z)
matrices, independent of the number of measurements.

- :func:`gauss_newton_wahba_q`: x = [vec(C), t, 1], left perturbation ``C = exp(phi^) C_bar``,
  ``t = t_bar + dt`` (as ``wahba_gn.gauss_newton_se3``), so ``d c_j / d phi = -c_j^``; Newton
  with the exact Hessian where it is positive definite, GN otherwise.
- :func:`levenberg_marquardt_range_q`: x = [1, theta, |theta|^2] (paper 000 eq 27), ``L = [0; I;
  2 theta^T]``; Newton where positive definite, else the damped GN step of
  ``range_gn.gauss_newton_range`` (same damping rule).

The iterations are compiled (``kernels.wahba_newton``, ``kernels.range_newton``, the one
implementation; test/q_solver_oracles.py holds numpy transcriptions as test oracles). Both
reach the minimisers of the residual-based solvers (tests compare them); they do not validate
their inputs (the estimators validate once per pose).

The cost is evaluated as ``x^T Q x``; near the optimum its round-off (~1e-16 ||Q|| |x|^2) can
exceed the decrease of a step, so a step is also accepted when it is below ``STEP_FLOOR``.
"""

from __future__ import annotations

import numpy as np

from autotight_ros.kernels.range_newton import levenberg_marquardt_range as _lm_kernel
from autotight_ros.kernels.wahba_newton import gauss_newton_wahba as _newton_kernel

MAX_ITER = 50
TOL = 1e-10  # stop when |step| or the relative cost decrease is below this
STEP_FLOOR = 1e-9  # a step this small is round-off: accept it (no backtracking) and stop
MAX_BACKTRACK = 30
LM_INITIAL_DAMPING = 1e-3
NEWTON_STOP = 1e-4  # a full Newton step this small ends the iteration (next step ~ its square)
#: iteration limit and tolerance of the range-only solver
RANGE_MAX_ITER = 100
RANGE_TOL = 1e-12
_ONE = np.ones(1)


def gauss_newton_wahba_q(
    Q: np.ndarray, C: np.ndarray, t: np.ndarray, max_iter: int = MAX_ITER, tol: float = TOL
) -> tuple[np.ndarray, np.ndarray, float, int, bool]:
    """Newton / Gauss-Newton for ``min x(C, t)^T Q x(C, t)`` on SE(3) (paper 001 Problem 18 in
    lifted form, chart of eq 35), ``kernels.wahba_newton.gauss_newton_wahba``. Returns
    ``(C, t, cost, iterations, converged)``; the caller validates inputs.

    The GN matrix ``L^T Q L`` is completed to the exact Hessian by the curvature of the chart
    (``sym(M) - tr(M) I``); the Newton step is used where that Hessian is positive definite,
    else the GN step, else the least-squares step; a backtracking line search keeps every
    accepted step non-increasing; a Newton step below ``NEWTON_STOP`` is the last one."""
    C, t, f, it, converged = _newton_kernel(
        np.ascontiguousarray(Q, dtype=float),
        np.ascontiguousarray(C, dtype=float),
        np.ascontiguousarray(t, dtype=float).reshape(3),
        max_iter,
        tol,
        NEWTON_STOP,
        STEP_FLOOR,
        MAX_BACKTRACK,
    )
    return C, t, float(f), int(it), bool(converged)


def range_x(theta: np.ndarray) -> np.ndarray:
    """x = [1, theta, |theta|^2] (paper 000 eq 27, blocks h, x_0, z_0)."""
    return np.concatenate((_ONE, theta, (float(theta @ theta),)))


def levenberg_marquardt_range_q(
    Q: np.ndarray, theta, max_iter: int = RANGE_MAX_ITER, tol: float = RANGE_TOL
) -> tuple[np.ndarray, float, int, bool]:
    """Newton / Levenberg-Marquardt for ``min x(theta)^T Q x(theta)``, x = [1, theta,
    |theta|^2] (the z-lifted eq 26; theta (3,), or (2,) at a declared tag height),
    ``kernels.range_newton.levenberg_marquardt_range``.
    Returns ``(theta, cost, iterations, converged)``.

    Exact Hessian (half): ``L^T Q L + 2 (Q x)_z I``; the Newton step with backtracking where it
    is positive definite, else the damped GN step of ``range_gn`` (same damping rule)."""
    theta, f, it, converged = _lm_kernel(
        np.ascontiguousarray(Q, dtype=float),
        np.array(theta, dtype=float).reshape(-1),
        max_iter,
        tol,
        LM_INITIAL_DAMPING,
        NEWTON_STOP,
        STEP_FLOOR,
        MAX_BACKTRACK,
    )
    return theta, float(f), int(it), bool(converged)
