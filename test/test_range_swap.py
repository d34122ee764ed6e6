"""Two anchor ids swapped in the map: the swap rule and the subset rule of the consensus front end
(estimators/range_robust.py), on rooms of the trust families (validation/trust_scenes.py)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.optimize import least_squares

from autotight_ros.estimators import EstimatorConfig, RangeLocalizer
from autotight_ros.estimators.consistency import chi2_bound
from autotight_ros.estimators.range_robust import (
    RobustRangeConfig,
    RobustRangeLocalizer,
    swap_alternative,
)
from autotight_ros.types import PointMap
from autotight_ros.validation.trust_scenes import RANGE_SIGMA, is_wrong, swap_two, uwb_room


def _swapped_room(seed: int, index: int):
    """Swapped room ``index`` of ``tools/trust_families.py --skip-stereo --scenes 100 --seed S``
    (100 right-map rooms are drawn first): (anchors of the map, truth, ranges)."""
    rng = np.random.default_rng(seed)
    for _ in range(100):
        uwb_room(rng)
    for _ in range(index + 1):
        A, x, r = uwb_room(rng)
        A, _ = swap_two(rng, A)
    return A, x, r


def _localize(A, r, **rules):
    ids = np.arange(len(r))
    loc = RobustRangeLocalizer(
        RangeLocalizer(PointMap(ids, A), EstimatorConfig()),
        RobustRangeConfig(max_error_m=1.0, **rules),
    )
    return loc.localize(ids, r, sigmas=np.full(len(r), RANGE_SIGMA))


def _wrong(e, x) -> bool:
    return bool(e.trusted and is_wrong(np.asarray(e.position, float) - x, e.covariance)[0])


@pytest.mark.parametrize("seed,index", [(1, 20), (1, 41)])
def test_swap_rule_refuses_a_swapped_map_the_subset_rule_lets_through(seed, index):
    """6 and 7 anchors: without the swap rule (off by default) the fix is trusted and 1.0-1.7 m
    off (14-18 published sigmas), the subset rule on; with it the window's swapped explanation
    is found and the fix refused."""
    A, x, r = _swapped_room(seed, index)
    off = _localize(A, r, swap_check=False)
    assert _wrong(off, x)
    on = _localize(A, r, swap_check=True)
    assert not on.trusted
    assert "ids swapped in the map" in on.reason


def test_subset_rule_on_rejected_ranges_refuses_a_swapped_map():
    """8 anchors, the consensus rejected two ranges and kept a wrong subset (3.15 m, 85 sigmas):
    the subset test of a fix with rejected ranges (on by default; the other subset's eq 36 cost
    is 4.5 above the fix's, within cbar^2) refuses it."""
    A, x, r = _swapped_room(0, 9)
    assert _wrong(_localize(A, r, swap_check=False, subset_check="never"), x)
    e = _localize(A, r)
    assert not e.trusted
    assert "another subset of the ranges is consistent elsewhere" in e.reason


def test_swap_alternative_recovers_the_true_position():
    """With the map's rows i, j swapped, the alternative is that pair and its position the
    right map's fit; its chi-square, recomputed here from the ranges, passes the test."""
    rng = np.random.default_rng(3)
    A = np.array(
        [[-4, -4, 0.5], [4, -4, 2.8], [4, 4, 0.4], [-4, 4, 2.6], [0, -4, 1.5], [0, 4, 2.0]], float
    )
    x = np.array([1.0, -1.5, 1.2])
    s = np.full(len(A), 0.02)
    r = np.linalg.norm(A - x, axis=1) + s * rng.normal(size=len(A))
    bad = A.copy()
    bad[[1, 2]] = bad[[2, 1]]
    ids = np.arange(len(A))
    fit = RangeLocalizer(PointMap(ids, bad), EstimatorConfig()).localize(ids, r, sigmas=s)
    other = swap_alternative(bad, r, s, fit.position, fit.covariance, 0.999, 1.0)
    assert other is not None
    i, j, x2 = other
    assert {i, j} == {1, 2}
    # it is the least-squares fit of the right map (scipy, from the truth)
    ref = least_squares(lambda p: (r - np.linalg.norm(A - p, axis=1)) / s, x).x
    assert np.linalg.norm(x2 - ref) < 1e-4
    assert np.linalg.norm(fit.position - x) > 0.3  # the wrong map's fix is elsewhere
    chi2 = float(np.sum(((r - np.linalg.norm(A - x2, axis=1)) / s) ** 2))
    assert chi2 <= chi2_bound(len(A) - 3, 0.999)


def test_swap_alternative_none_when_no_swap_explains_the_window():
    """Right map, anchors at well separated distances from the tag: no pair's exchange is
    consistent, so the rule is silent (checked pair by pair against a brute-force fit)."""
    rng = np.random.default_rng(5)
    A = np.array(
        [[-4, -4, 0.5], [4, -4, 2.8], [4, 4, 0.4], [-4, 4, 2.6], [0, -4, 1.5], [0, 4, 2.0]], float
    )
    x = np.array([2.5, -3.0, 1.2])
    s = np.full(len(A), 0.02)
    r = np.linalg.norm(A - x, axis=1) + s * rng.normal(size=len(A))
    ids = np.arange(len(A))
    fit = RangeLocalizer(PointMap(ids, A), EstimatorConfig()).localize(ids, r, sigmas=s)
    assert swap_alternative(A, r, s, fit.position, fit.covariance, 0.999, 1.0) is None
    # independent: a coarse grid search of every swapped window finds no consistent fit
    g = np.stack(
        np.meshgrid(np.linspace(-4, 4, 41), np.linspace(-4, 4, 41), np.linspace(0, 3, 16)), -1
    ).reshape(-1, 3)
    d = np.linalg.norm(g[:, None, :] - A[None], axis=2)
    for i, j in itertools.combinations(range(len(A)), 2):
        rs = r.copy()
        rs[[i, j]] = rs[[j, i]]
        best = float(np.min(np.sum(((rs[None] - d) / s) ** 2, axis=1)))
        assert best > chi2_bound(len(A) - 3, 0.999)


def test_geometry_study_mirror_and_information():
    """tools/range_geometry_study.py: with coplanar anchors the mirror twin through their plane
    has delta-chi2 0 (the ranges are identical), one anchor off the plane separates it; the
    Fisher semi-axis shrinks with that anchor."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "tools" / "range_geometry_study.py"
    spec = importlib.util.spec_from_file_location("range_geometry_study", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    A = np.array([[3, -3, 1.6], [-3, 3, 1.6], [3, 3, 1.6], [-3, -3, 1.6]], float)
    x = np.array([0.5, 1.0, 2.3])
    d0, dist = mod.mirror_dchi2(A, x, 0.1)
    assert d0 < 1e-9 and dist == pytest.approx(1.4)
    B = np.vstack([A, [0.0, 0.0, 3.6]])
    assert mod.mirror_dchi2(B, x, 0.1)[0] > 9.0
    assert mod.fisher_semi_axes(B, x, 0.1)[0] < mod.fisher_semi_axes(A, x, 0.1)[0]
