"""TLS point-point registration lifter (rPPR, paper 000 VI-D) and the constraints learned for it."""

import numpy as np
import pytest

from autotight_ros.constraints.apply import apply_templates
from autotight_ros.learning.autotemplate import VariableGroup, learn_group, primary_templates
from autotight_ros.learning.specs import ROBUST_PAIR_GROUP, make_spec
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


def _tls_cost_point_line(R, t, w, p, v, beta) -> float:
    """eq 41: the part of R p + t orthogonal to the measured direction v, truncated."""
    total = 0.0
    for i in range(len(p)):
        q = R @ p[i] + t
        u = v[i] / np.linalg.norm(v[i])
        r = q - (q @ u) * u
        total += float(r @ r) / beta**2 if w[i] > 0 else 1.0
    return total


@pytest.mark.parametrize("n,residual", [(4, "point"), (6, "point"), (6, "point-line")])
def test_lifted_cost_equals_direct_tls_cost(n, residual):
    rng = np.random.default_rng(n)
    lifter = RegistrationTLSLifter(n_points=n, beta=0.3, residual=residual)
    p = rng.uniform(-1, 1, size=(n, 3))
    y = rng.uniform(-1, 1, size=(n, 3))
    meas = RegistrationMeasurements(points=p, targets=y)
    Q = lifter.get_Q(meas)
    np.testing.assert_allclose(Q, Q.T)
    direct = _tls_cost if residual == "point" else _tls_cost_point_line
    for _ in range(5):
        R, t, w = _rotation(rng), rng.normal(size=3), rng.choice([-1.0, 1.0], size=n)
        theta = _theta(R, t, w)
        x = lifter.lift(theta)
        assert x @ Q @ x == pytest.approx(direct(R, t, w, p, y, 0.3), rel=1e-10, abs=1e-10)
        assert lifter.cost(meas, theta) == pytest.approx(direct(R, t, w, p, y, 0.3), rel=1e-10)


def test_point_line_local_solver_is_consistent_with_its_indicators():
    """Indicators of the rPLR solution are w_i = sign(beta^2 - |e_i|^2) at its pose, the pose is
    a rotation and the cost is no higher than at ground truth (on the learning example, seed 0, the simulated outlier lies within beta of the
    best pose: all six are inliers there)."""
    spec = make_spec("rplr")
    beta = spec.lifter.beta
    for seed in range(3):
        theta_gt, meas = spec.simulate(np.random.default_rng(seed))
        sol = spec.local_solve(meas, theta_gt)
        R, t = sol[3:12].reshape(3, 3, order="F"), sol[:3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-10)
        v = meas.targets / np.linalg.norm(meas.targets, axis=1, keepdims=True)
        q = meas.points @ R.T + t
        r2 = np.sum((q - np.sum(q * v, 1, keepdims=True) * v) ** 2, 1)
        np.testing.assert_array_equal(sol[12:], np.where(r2 <= beta**2, 1.0, -1.0))
        assert spec.lifter.cost(meas, sol) <= spec.lifter.cost(meas, theta_gt) + 1e-9
        if seed == 0:
            np.testing.assert_array_equal(sol[12:], np.ones(6))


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
    return templates


def _apply(templates, n_apply):
    target = RegistrationTLSLifter(n_points=n_apply)
    mats, _ = apply_templates(templates, target.var_dims)
    return target, mats


@pytest.fixture(scope="module")
def seven_group_templates():
    """The six groups of table II/III, then the pair group {h, theta, w_0, w_1, z_0, z_1}."""
    groups = [g.variables for g in make_spec("rppr").groups] + [ROBUST_PAIR_GROUP]
    return _learn(groups, n_apply=3)


def test_learned_constraints_hold_on_fresh_samples_and_include_the_substitution():
    th = ("h", "t", "c")
    target, mats = _apply(_learn([th, th + ("w_0",), th + ("w_0", "z_0")], 4), 4)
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


def _quadratic_rank_se3(rng) -> int:
    """Dimension of the quadratic functions of [1, t, vec(C)] on SE(3), by SVD over poses drawn
    with the quaternion sampler of this file (no package code)."""
    rows = []
    for _ in range(200):
        v = np.concatenate([[1.0], rng.normal(size=3), _rotation(rng).T.reshape(-1)])
        rows.append(np.outer(v, v)[np.triu_indices(13)])
    s = np.linalg.svd(np.array(rows), compute_uv=False)
    return int(np.sum(s > s[0] * 1e-10))


def test_seven_groups_give_every_constraint_and_six_groups_miss_the_cross_pairs(
    seven_group_templates,
):
    """Count check independent of the learner: the lifted monomials are (quadratic functions of
    theta on SE(3), r of them) times (the N-choose-<=2 products of the indicators), so the
    quadratic relations number vech(13 + 13 N) - r (1 + N + N(N-1)/2). The seven groups, applied
    to N = 3, give exactly that many independent constraints; the six of table III fewer (they
    have no group holding w_j and z_i, i != j)."""
    n = 3
    r = _quadratic_rank_se3(np.random.default_rng(5))
    dim = 13 + 13 * n
    expected = dim * (dim + 1) // 2 - r * (1 + n + n * (n - 1) // 2)
    target, mats = _apply(seven_group_templates, n)
    iu = np.triu_indices(target.dim)
    scale = np.where(iu[0] == iu[1], 1.0, np.sqrt(2.0))
    M = np.array([scale * A.toarray()[iu] for A in mats])
    sm = np.linalg.svd(M, compute_uv=False)
    assert int(np.sum(sm > sm[0] * 1e-10)) == len(mats)  # independent
    assert len(mats) == expected
    rng = np.random.default_rng(11)
    for _ in range(3):
        assert np.abs(target.constraint_violation(target.sample_x(rng), mats)).max() < 1e-8
    six = [t for t in seven_group_templates if t.group < 6]
    _, mats6 = _apply(six, n)
    assert 0 < len(mats6) < expected
