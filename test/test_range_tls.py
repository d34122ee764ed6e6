"""TLS range-only lifter (problems/range_tls.py): the shipped templates give every quadratic
relation of the lifting, and with three inliers the TLS problem has two global minima (mirror
twins), which no redundant constraint can make rank-tight."""

import numpy as np
import pytest

from autotight_ros.constraints.templates import load_templates
from autotight_ros.paths import templates_dir
from autotight_ros.problems.range_tls import DEFAULT_CBAR2, RangeTLSLifter
from autotight_ros.types import RangeMeasurements


def _lift(p: np.ndarray, s: np.ndarray) -> np.ndarray:
    """[1, x, |x|^2, s_k (1, x, |x|^2) ...] written out here (no package code)."""
    b = np.concatenate([[1.0], p, [p @ p]])
    return np.concatenate([b] + [sk * b for sk in s])


@pytest.mark.parametrize("n", [4, 5])
def test_templates_give_every_quadratic_relation_of_the_lifting(n):
    """vech(x x^T) over feasible samples spans 14 (1 + N + N(N-1)/2) dimensions (14 quadratic
    monomials of [1, x, |x|^2], times each indicator monomial of degree <= 2); the shipped
    templates applied to N anchors are independent and exactly fill the rest."""
    lifter = RangeTLSLifter(n_anchors=n)
    mats = load_templates(templates_dir() / "range-tls.json").apply(lifter, subset="all")
    dim = 5 + 5 * n
    iu = np.triu_indices(dim)
    scale = np.where(iu[0] == iu[1], 1.0, np.sqrt(2.0))
    rng = np.random.default_rng(n)
    Y = np.array(
        [
            scale * np.outer(x, x)[iu]
            for x in (
                _lift(rng.uniform(0, 1, 3), rng.choice([-1.0, 1.0], n))
                for _ in range(len(iu[0]) + 50)
            )
        ]
    )
    sy = np.linalg.svd(Y, compute_uv=False)
    rank = int(np.sum(sy > sy[0] * 1e-10))
    assert rank == 14 * (1 + n + n * (n - 1) // 2)
    M = np.array([scale * A.toarray()[iu] for A in mats])
    sm = np.linalg.svd(M, compute_uv=False)
    assert int(np.sum(sm > sm[0] * 1e-10)) == len(mats) == len(iu[0]) - rank
    assert np.abs(M @ Y[:20].T).max() < 1e-8 * np.abs(M).max() * np.abs(Y).max()


def test_three_inliers_give_twin_minima():
    """Four anchors, one NLOS range: the three inlier ranges are met exactly at the position
    and at its mirror image across the inlier anchors' plane, both with TLS cost cbar^2 (the
    minimum: every other indicator choice costs more), so a tight relaxation has two rank-one
    optima and an interior-point X* is not rank one, whatever the redundant constraints."""
    anchors = np.array([[0.1, 0.2, 0.1], [0.9, 0.1, 0.3], [0.4, 0.9, 0.2], [0.8, 0.8, 0.9]])
    p = np.array([0.5, 0.45, 0.6])
    r = np.linalg.norm(anchors - p, axis=1)
    r[3] += 0.7  # NLOS: longer
    sig = np.full(4, 0.01)
    meas = RangeMeasurements(anchors=anchors, ranges=r, sigmas=sig, ids=np.arange(4))
    nrm = np.cross(anchors[1] - anchors[0], anchors[2] - anchors[0])
    nrm /= np.linalg.norm(nrm)
    twin = p - 2.0 * ((p - anchors[0]) @ nrm) * nrm
    s = np.array([1.0, 1.0, 1.0, -1.0])

    def tls(q: np.ndarray) -> float:  # eq 36 with the eq 26 residual, written out here
        e = r**2 - np.sum((anchors - q) ** 2, axis=1)
        w = 1.0 / (4 * sig**2 * (r**2 + sig**2))
        return float(np.sum(np.minimum(w * e * e, DEFAULT_CBAR2)))

    assert tls(p) == pytest.approx(DEFAULT_CBAR2, abs=1e-9)
    assert tls(twin) == pytest.approx(DEFAULT_CBAR2, abs=1e-9)
    assert np.linalg.norm(twin - p) > 0.3
    assert tls(p + np.array([0.01, 0.0, 0.0])) > DEFAULT_CBAR2  # a strict local minimum
    lifter = RangeTLSLifter(n_anchors=4)
    Q = lifter.get_Q(meas)
    for q in (p, twin):
        x = _lift(q, s)
        assert x @ Q @ x == pytest.approx(DEFAULT_CBAR2, abs=1e-9)


@pytest.mark.parametrize("r2,expected", [(1.0, 4.0), (100.0, 0.0)])
def test_sdp_with_a_primary_inequality_gives_the_constrained_minimum(r2, expected):
    """min (y - 3)^2 over x = [h, y, z = y^2] with z <= r2: one quadratic inequality in one
    variable, so the relaxation is exact (S-lemma): 4 at y = 1 when r2 = 1; 0 when inactive."""
    import scipy.sparse as sp

    from autotight_ros.learning.tightness import LEARNING_SDP_SETTINGS, solve_with_inequalities
    from autotight_ros.linalg.sym_sparse import sym_csr

    Q = np.array([[9.0, -3.0, 0.0], [-3.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
    A0 = sp.csr_matrix(np.diag([1.0, 0.0, 0.0]))
    A = sym_csr({(0, 2): 1.0, (1, 1): -1.0}, 3)
    B = sym_csr({(0, 2): 1.0, (0, 0): -r2}, 3)
    res = solve_with_inequalities(Q, A0, [A], [B], LEARNING_SDP_SETTINGS)
    assert res.dual_cost == pytest.approx(expected, abs=1e-6)
    assert res.cost == pytest.approx(expected, abs=1e-6)
    assert np.sum(B.toarray() * res.X) <= 1e-8  # the inequality holds at X*
    y = res.X[0, 1] / res.X[0, 0]
    assert y == pytest.approx(1.0 if r2 == 1.0 else 3.0, abs=1e-4)
