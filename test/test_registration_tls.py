"""TLS point-point registration lifter (rPPR, paper 000 VI-D) and the constraints learned for it."""

import numpy as np
import pytest

from autotight_ros.constraints.apply import apply_templates
from autotight_ros.learning.autotemplate import VariableGroup, learn_group, primary_templates
from autotight_ros.learning.specs import make_spec
from autotight_ros.problems.registration_tls import (
    RegistrationMeasurements,
    RegistrationTLSLifter,
    tls_registration_solve,
)
from autotight_ros.types import InvalidMeasurement


def _rotation(rng) -> np.ndarray:
    """Random rotation via a normalised quaternion (independent of the package's sampler)."""
    q = rng.normal(size=4)
    a, b, c, d = q / np.linalg.norm(q)
    return np.array(
        [
            [a * a + b * b - c * c - d * d, 2 * (b * c - a * d), 2 * (b * d + a * c)],
            [2 * (b * c + a * d), a * a - b * b + c * c - d * d, 2 * (c * d - a * b)],
            [2 * (b * d - a * c), 2 * (c * d + a * b), a * a - b * b - c * c + d * d],
        ]
    )


def _tls_cost(R, t, w, p, y, beta) -> float:
    """sum over inliers (w = 1) of |R p + t - y|^2 / beta^2, plus 1 per outlier (w = -1)."""
    total = 0.0
    for i in range(len(p)):
        r = R @ p[i] + t - y[i]
        total += float(r @ r) / beta**2 if w[i] > 0 else 1.0
    return total


def _theta(R, t, w) -> np.ndarray:
    return np.concatenate([t, R.T.reshape(-1), w])  # R.T row-major == vec(R) column-major


@pytest.mark.parametrize("n", [4, 6])
def test_lifted_cost_equals_direct_tls_cost(n):
    rng = np.random.default_rng(n)
    lifter = RegistrationTLSLifter(n_points=n, beta=0.3)
    p = rng.uniform(-1, 1, size=(n, 3))
    y = rng.uniform(-1, 1, size=(n, 3))
    Q = lifter.get_Q(RegistrationMeasurements(points=p, targets=y))
    np.testing.assert_allclose(Q, Q.T)
    for _ in range(5):
        R, t, w = _rotation(rng), rng.normal(size=3), rng.choice([-1.0, 1.0], size=n)
        x = lifter.lift(_theta(R, t, w))
        assert x @ Q @ x == pytest.approx(_tls_cost(R, t, w, p, y, 0.3), rel=1e-10, abs=1e-10)


def test_primary_constraints_hold_and_reject_non_feasible_points():
    rng = np.random.default_rng(1)
    lifter = RegistrationTLSLifter(n_points=4)
    A = lifter.get_A_primary()
    assert len(A) == 6 + 3 + 4
    for _ in range(5):
        assert np.abs(lifter.constraint_violation(lifter.sample_x(rng), A)).max() < 1e-12
    R, t = _rotation(rng), rng.normal(size=3)
    reflected = lifter.lift(_theta(-R, t, np.ones(4)))  # det = -1: handedness must fail
    assert np.abs(lifter.constraint_violation(reflected, A)).max() > 0.5
    half = lifter.lift(_theta(R, t, np.array([0.5, 1.0, 1.0, 1.0])))  # w not in {-1, 1}
    assert np.abs(lifter.constraint_violation(half, A)).max() > 0.5


def test_solver_finds_the_outlier_and_the_tls_minimum():
    rng = np.random.default_rng(3)
    lifter = RegistrationTLSLifter(n_points=5)
    theta_gt, meas = lifter.simulate(rng, noise=1e-2, n_outliers=1, outlier_noise=1.0)
    sol = tls_registration_solve(lifter, meas)
    np.testing.assert_array_equal(sol[12:], theta_gt[12:])
    R, t = sol[3:12].reshape(3, 3, order="F"), sol[:3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    # with the pose fixed, the best indicators give sum_i min(r_i^2 / beta^2, 1)
    r2 = np.sum((meas.points @ R.T + t - meas.targets) ** 2, 1)
    assert lifter.cost(meas, sol) == pytest.approx(np.sum(np.minimum(r2 / lifter.beta**2, 1.0)))
    assert lifter.cost(meas, sol) <= lifter.cost(meas, theta_gt) + 1e-12
    with pytest.raises(InvalidMeasurement):
        lifter.get_Q(RegistrationMeasurements(points=meas.points[:3], targets=meas.targets))


def _learn(groups, n_apply):
    """Templates of ``groups`` (no SDP solves), applied to a lifter with ``n_apply`` matches."""
    rng = np.random.default_rng(0)
    lifter = RegistrationTLSLifter(n_points=2)
    known = primary_templates(lifter)
    templates = []
    for gi, g in enumerate(groups):
        layout = set(g)
        now = [t for t in known if set(t.variables) <= layout]
        known = [t for t in known if t not in now]
        templates += now
        templates += learn_group(lifter, VariableGroup(g), templates, rng, gi).templates
    target = RegistrationTLSLifter(n_points=n_apply)
    mats, _ = apply_templates(templates, target.var_dims)
    return target, mats


def test_learned_constraints_hold_on_fresh_samples_and_include_the_substitution():
    th = ("h", "t", "c")
    target, mats = _learn([th, th + ("w_0",), th + ("w_0", "z_0")], n_apply=4)
    rng = np.random.default_rng(7)
    for _ in range(5):
        x = target.sample_x(rng)
        assert np.abs(target.constraint_violation(x, mats)).max() < 1e-8
    # a point that satisfies the primary constraints but breaks z_0 = w_0 theta is cut off
    x = target.sample_x(rng)
    sl = target.var_slices()
    x[sl["z_0"]] *= -1.0
    assert np.abs(target.constraint_violation(x, target.get_A_primary())).max() < 1e-12
    assert np.abs(target.constraint_violation(x, mats)).max() > 1e-3


def test_found_constraints_are_independent_and_bounded_by_the_full_nullspace():
    """The six groups of table II applied to N = 4 give linearly independent constraints, no
    more than the nullspace dimension of vech(x x^T) over feasible samples, computed here by
    plain SVD (pair templates miss relations among three or more matches, so it is smaller;
    docs/learning.md reports both counts)."""
    spec = make_spec("rppr")
    groups = [g.variables for g in spec.groups]
    target, mats = _learn(groups, n_apply=4)
    rng = np.random.default_rng(11)
    n = target.dim
    iu = np.triu_indices(n)
    scale = np.where(iu[0] == iu[1], 1.0, np.sqrt(2.0))
    samples = [target.sample_x(rng) for _ in range(n * (n + 1) // 2 + 200)]
    Y = np.array([scale * np.outer(x, x)[iu] for x in samples])
    s = np.linalg.svd(Y, compute_uv=False)
    null_dim = len(iu[0]) - int(np.sum(s > s[0] * 1e-10))
    M = np.array(
        [scale * np.asarray(A.todense() if hasattr(A, "todense") else A)[iu] for A in mats]
    )
    sm = np.linalg.svd(M, compute_uv=False)
    assert int(np.sum(sm > sm[0] * 1e-10)) == len(mats)  # independent
    assert 0 < len(mats) < null_dim
