"""Per-anchor range calibration file and the NLOS-robust consensus front end."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
import yaml

from autotight_ros.calibration.range_calibration_file import (
    CalibrationFileError,
    RangeCalibration,
    calibration_from_data,
    load_range_calibration,
    write_range_calibration,
)
from autotight_ros.estimators import EstimatorConfig, RangeLocalizer
from autotight_ros.estimators.range_robust import (
    RobustRangeConfig,
    RobustRangeLocalizer,
)
from autotight_ros.types import PointMap

# loop-2d-fast_s1 at 4.11 s: ranges less the whole run's per-anchor bias (sigma 0.096 m), the anchors
# heard (anchor 10 was not); at the mocap tag position the ranges to 7 and 4 are 0.45 / 0.37 m long
NLOS_WINDOW_IDS = np.array([5, 6, 7, 9, 11, 12, 4])
NLOS_WINDOW_RANGES = np.array([1.8291, 3.5818, 5.9078, 3.3802, 5.3600, 3.3703, 5.6654])
NLOS_WINDOW_ANCHORS = np.array(
    [
        [0.1978, -0.8908, 2.8442],
        [3.0047, 2.9590, 0.9364],
        [-2.9704, 3.0834, 0.8213],
        [2.9894, -3.0017, 2.0689],
        [-3.0335, 3.0422, 2.0744],
        [2.9867, 2.9770, 2.1950],
        [-3.0641, -3.0515, 2.0136],
    ]
)
NLOS_WINDOW_TRUTH = np.array([1.3500, -0.1546, 1.6324])

GOOD = {
    "format": "autotight_range_calibration",
    "version": 1,
    "default_sigma_m": 0.1,
    "anchors": [{"id": 3, "bias_m": 0.2, "sigma_m": 0.05}, {"id": 7, "bias_m": -0.1}],
}


def test_calibration_file_round_trip_and_apply(tmp_path):
    cal = calibration_from_data(GOOD)
    p = write_range_calibration(tmp_path / "c.yaml", cal)
    back = load_range_calibration(p)
    assert back.bias == cal.bias
    r, s = back.apply([3, 7, 9], [5.0, 4.0, 3.0], [0.3, 0.3, 0.3])
    np.testing.assert_allclose(r, [4.8, 4.1, 3.0])
    np.testing.assert_allclose(s, [0.05, 0.1, 0.1])  # 7 and 9: default sigma


@pytest.mark.parametrize(
    "bad, word",
    [
        ({"anchors": [{"id": 3, "bias_m": 0.1}]}, "format"),
        ({**GOOD, "anchors": [{"id": -1, "bias_m": 0.1}]}, "id"),
        ({**GOOD, "anchors": [{"id": True, "bias_m": 0.1}]}, "id"),
        ({**GOOD, "anchors": [{"id": 1, "bias_m": float("nan")}]}, "finite"),
        ({**GOOD, "anchors": [{"id": 1, "bias_m": 9.0}]}, "bias"),
        ({**GOOD, "anchors": [{"id": 1, "sigma_m": 0.0}]}, "sigma"),
        ({**GOOD, "anchors": [{"id": 1}, {"id": 1}]}, "twice"),
        ({**GOOD, "anchors": [{"id": 1, "extra": 2}]}, "expected"),
        ({**GOOD, "anchors": []}, "non-empty"),
        ({**GOOD, "version": 2}, "version"),
        ([1, 2], "mapping"),
    ],
)
def test_calibration_file_rejects_bad_entries(bad, word):
    with pytest.raises(CalibrationFileError, match=word):
        calibration_from_data(bad, "f.yaml")


def test_calibration_file_size_cap_and_yaml_errors(tmp_path):
    big = tmp_path / "big.yaml"
    big.write_text("#" * (2 << 20))
    with pytest.raises(CalibrationFileError, match="bytes"):
        load_range_calibration(big)
    bad = tmp_path / "bad.yaml"
    bad.write_text("anchors: [unclosed")
    with pytest.raises(CalibrationFileError, match="cannot read"):
        load_range_calibration(bad)
    obj = tmp_path / "obj.yaml"
    obj.write_text("!!python/object:os.system {}\n")
    with pytest.raises(CalibrationFileError):
        load_range_calibration(obj)
    with pytest.raises(CalibrationFileError, match="cannot read"):
        load_range_calibration(tmp_path / "missing.yaml")


def _scene(rng, n=8):
    anchors = np.column_stack(
        [rng.uniform(-4, 4, n), rng.uniform(-4, 4, n), rng.uniform(0.3, 3, n)]
    )
    x = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(0.5, 2.0)])
    return PointMap(ids=np.arange(10, 10 + n), points=anchors), x


def _oracle_inliers(anchors, r, s, level=0.999, grid=None):
    """Brute force: for every subset of >= 6 ranges (largest first), a grid search over position
    (no shared code with the estimator) of the weighted range cost; the largest subset whose grid
    minimum passes the chi-square gate. Returns the set of inlier indices (or None)."""
    from scipy.stats import chi2

    n = len(r)
    g = np.linspace(-5, 5, 81) if grid is None else grid
    X, Y, Z = np.meshgrid(g, g, np.linspace(-1, 4, 41), indexing="ij")
    P = np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1)
    D = np.sqrt(((P[:, None, :] - anchors[None]) ** 2).sum(-1))
    E = ((r[None] - D) / s[None]) ** 2
    for m in range(n, 5, -1):
        best = None
        for sub in itertools.combinations(range(n), m):
            c = E[:, list(sub)].sum(1)
            k = int(np.argmin(c))
            # the grid step bounds how far the grid minimum is above the true one: refine locally
            from scipy.optimize import minimize

            f = lambda p, sub=sub: float(
                (
                    ((r[list(sub)] - np.linalg.norm(anchors[list(sub)] - p, axis=1)) / s[list(sub)])
                    ** 2
                ).sum()
            )
            v = minimize(f, P[k], method="Nelder-Mead", options={"xatol": 1e-6, "fatol": 1e-9}).fun
            if v <= chi2.ppf(level, m - 3) and (best is None or v < best[1]):
                best = (set(sub), v)
        if best is not None:
            return best[0]
    return None


@pytest.mark.parametrize("seed", range(6))
def test_consensus_rejects_nlos_and_agrees_with_brute_force(seed):
    rng = np.random.default_rng(seed)
    amap, x = _scene(rng, 8)
    sig = np.full(8, 0.05)
    r = np.linalg.norm(amap.points - x, axis=1) + sig * rng.normal(size=8)
    n_out = int(rng.integers(0, 3))  # 0..2 of 8 (0-25 %)
    bad = rng.choice(8, n_out, replace=False)
    r[bad] += rng.uniform(0.8, 2.5, n_out)  # NLOS: longer than the geometry
    loc = RobustRangeLocalizer(RangeLocalizer(amap, EstimatorConfig()))
    e = loc.localize(amap.ids, r, sigmas=sig)
    truth = _oracle_inliers(amap.points, r, sig)
    if e.trusted:
        assert e.robust == "consensus"
        kept = set(range(8)) - {int(i) - 10 for i in e.outlier_ids}
        assert truth is not None and len(kept) == len(truth)
        assert np.linalg.norm(e.position - x) < 0.5
        assert set(e.outlier_ids) == set((amap.ids[bad]).tolist())
    else:  # never a silent fallback: untrusted, and the reason says why
        assert e.robust in ("none", "consensus") and e.reason


def test_robust_off_and_no_subset_is_said():
    rng = np.random.default_rng(3)
    amap, x = _scene(rng, 6)
    sig = np.full(6, 0.02)
    r = np.linalg.norm(amap.points - x, axis=1)
    r[:3] += [1.0, 1.5, 2.0]  # half the ranges wrong: beyond 40 %
    off = RobustRangeLocalizer(
        RangeLocalizer(amap, EstimatorConfig()), RobustRangeConfig(enabled=False)
    ).localize(amap.ids, r, sigmas=sig)
    assert off.robust == "none" and not off.trusted
    on = RobustRangeLocalizer(RangeLocalizer(amap, EstimatorConfig())).localize(
        amap.ids, r, sigmas=sig
    )
    assert on.robust == "none" and not on.trusted and "robust: no subset" in on.reason


def test_config_is_validated():
    with pytest.raises(ValueError):
        RobustRangeConfig(max_outlier_fraction=0.6)
    with pytest.raises(ValueError):
        RobustRangeConfig(min_inliers=3)


def test_calibrate_cli_writes_a_loadable_calibration_file(tmp_path):
    from autotight_ros.bags import calibrate_cli
    from autotight_ros.bags.mcap_io import write_recording
    from autotight_ros.bags.recording import RangeSample, Recording

    rng = np.random.default_rng(0)
    amap, _ = _scene(rng, 6)
    bias = dict(zip(amap.ids.tolist(), rng.uniform(-0.2, 0.2, 6)))
    samples, t = [], 1_000_000_000
    for k in range(120):
        x = np.array([2 * np.cos(k / 10), 2 * np.sin(k / 10), 1.0 + 0.3 * np.sin(k / 7)])
        for a, p in zip(amap.ids.tolist(), amap.points):
            t += 10_000_000
            samples.append(
                RangeSample(
                    t, a, float(np.linalg.norm(p - x) + bias[a] + 0.02 * rng.normal()), 0.0, x
                )
            )
    bag = tmp_path / "r.mcap"
    write_recording(Recording(name="r", source="test", anchors=amap, ranges=samples), bag)
    out = tmp_path / "params.yaml"
    assert calibrate_cli.main([str(bag), "--node", "range", "--out", str(out)]) == 0
    params = yaml.safe_load(out.read_text())["range_localizer"]["ros__parameters"]
    cal = load_range_calibration(params["calibration_file"])
    assert isinstance(cal, RangeCalibration) and set(cal.bias) == set(bias)
    # biases are recovered up to a common offset (indistinguishable from the geometry)
    est = np.array([cal.bias[a] for a in bias]) - np.array(list(bias.values()))
    assert np.ptp(est) < 0.05
    assert all(0 < v < 0.1 for v in cal.sigma.values())
    # the bag carries the true tag position: the floor was fitted, and it is small here (no
    # position-level error was simulated)
    assert cal.position_sigma is None or cal.position_sigma < 0.03
    # a mocap that is 8 cm off the antenna: the floor grows to cover it
    moved = [dataclasses.replace(s, gt_position=s.gt_position + [0.08, 0.0, 0.0]) for s in samples]
    bag = tmp_path / "moved.mcap"
    write_recording(Recording(name="r", source="test", anchors=amap, ranges=moved), bag)
    assert calibrate_cli.main([str(bag), "--node", "range", "--out", str(out)]) == 0
    params = yaml.safe_load(out.read_text())["range_localizer"]["ros__parameters"]
    assert load_range_calibration(params["calibration_file"]).position_sigma > 0.03


def test_variance_factor_widens_never_shrinks():
    from autotight_ros.estimators.range_robust import variance_factor
    from autotight_ros.types import Estimate

    e = Estimate(status="certified", certified=True, covariance=np.eye(3), chi2=12.0, chi2_dof=4)
    assert variance_factor(e) == pytest.approx(3.0)
    np.testing.assert_allclose(e.covariance, 3.0 * np.eye(3))
    e = Estimate(status="certified", certified=True, covariance=np.eye(3), chi2=1.0, chi2_dof=4)
    assert variance_factor(e) == 1.0 and np.allclose(e.covariance, np.eye(3))


def test_short_ranges_are_not_rejected_as_nlos():
    rng = np.random.default_rng(11)
    amap, x = _scene(rng, 8)
    sig = np.full(8, 0.03)
    r = np.linalg.norm(amap.points - x, axis=1) + sig * rng.normal(size=8)
    r[3] -= 1.5  # too short: no NLOS explains it
    e = RobustRangeLocalizer(RangeLocalizer(amap, EstimatorConfig())).localize(
        amap.ids, r, sigmas=sig
    )
    assert not e.trusted and e.robust == "none"
    e2 = RobustRangeLocalizer(
        RangeLocalizer(amap, EstimatorConfig()), RobustRangeConfig(nlos_only=False)
    ).localize(amap.ids, r, sigmas=sig)
    assert e2.trusted and e2.outlier_ids == [int(amap.ids[3])]


def test_tls_lifter_cost_and_shipped_templates_hold_at_other_sizes():
    from autotight_ros.constraints.templates import load_templates
    from autotight_ros.paths import templates_dir
    from autotight_ros.problems.range_tls import RangeTLSLifter

    rng = np.random.default_rng(0)
    lifter = RangeTLSLifter(n_anchors=6)
    theta, meas = lifter.simulate(rng, noise=0.01, outlier_fraction=0.33)
    x = lifter.lift(theta)
    assert x @ lifter.get_Q(meas) @ x == pytest.approx(lifter.cost(meas, theta), rel=1e-9)
    assert np.allclose(lifter.constraint_violation(x, lifter.get_A_primary()), 0.0, atol=1e-12)
    tset = load_templates(templates_dir() / "range-tls.json")
    mats = tset.apply(lifter, subset="all")
    assert len(mats) > len(lifter.get_A_primary())  # redundant ones were learned
    for _ in range(3):
        xs = lifter.sample_x(rng)
        assert np.max(np.abs(lifter.constraint_violation(xs, mats))) < 1e-8
    bad = xs.copy()
    bad[lifter.var_slices()["u_0"].start] = 0.5  # theta_0 not in {-1, 1}
    assert np.max(np.abs(lifter.constraint_violation(bad, mats))) > 1e-3


def test_mirror_ambiguity_says_which_twin_the_robust_cost_prefers():
    A = np.array([[-3, -3, 1.6], [3, -3, 1.55], [-3, 3, 1.65], [3, 3, 1.6], [0, 3.2, 1.6]], float)
    x = np.array([0.2, 1.5, 2.0])  # 0.4 m above near-coplanar anchors
    amap = PointMap(ids=np.arange(5), points=A)
    r = np.linalg.norm(A - x, axis=1)
    e = RobustRangeLocalizer(RangeLocalizer(amap, EstimatorConfig())).localize(
        amap.ids, r, sigmas=np.full(5, 0.1)
    )
    assert not e.trusted and "mirror ambiguity" in e.reason
    assert "robust cost (TLS" in e.reason and "prefers" in e.reason
    twin = np.array(eval_list(e.reason.split("twin ")[-1].split(" at ")[1].rstrip(")")))
    assert abs(twin[2] - e.position[2]) > 0.3  # the other side of the anchors' plane


def eval_list(text: str) -> list:
    return [float(v) for v in text.strip("[] ").split(",")]


def test_compiled_subset_fits_match_the_numpy_oracle():
    """kernels.range_consensus (the one implementation) against its numpy transcription."""
    import numpy_oracles as oracle

    from autotight_ros.estimators.range_robust import fit_subsets

    rng = np.random.default_rng(3)
    A = rng.uniform(-5, 5, size=(8, 3))
    tag = np.array([0.5, -1.0, 1.2])
    r = np.linalg.norm(A - tag, axis=1) + rng.normal(scale=0.05, size=8)
    r[2] += 1.5  # an NLOS-like long range
    s = np.full(8, 0.05)
    masks = rng.uniform(size=(40, 8)) < 0.8
    masks[:, :4] = True  # at least four anchors per subset
    for start in (None, tag + 0.3):
        x_k, c_k, e_k = fit_subsets(A, r, s, masks, start)
        x_o, c_o, e_o = oracle.fit_subsets(A, r, s, masks, start)
        assert np.allclose(x_k, x_o, atol=1e-7) and np.allclose(c_k, c_o, rtol=1e-7, atol=1e-9)
        assert np.allclose(e_k, e_o, atol=1e-6)


def test_position_floor_fit_recovers_a_known_floor_and_is_zero_without_one():
    from autotight_ros.calibration.range_position_floor import fit_position_floor

    rng = np.random.default_rng(5)
    n = 4000
    L = rng.uniform(0.02, 0.1, size=(n, 3))
    covs = np.einsum("ni,ij->nij", L * L, np.eye(3))
    clean = rng.normal(size=(n, 3)) * L
    zero = fit_position_floor(clean, covs)
    assert zero.sigma_m < 0.01 and zero.coverage99_after > 0.98
    p0 = 0.06
    shifted = clean + p0 * rng.normal(size=(n, 3))  # a position error the covariance misses
    f = fit_position_floor(shifted, covs)
    assert f.sigma_m == pytest.approx(p0, rel=0.15)
    assert f.coverage99_before < 0.9 < 0.98 < f.coverage99_after
    with pytest.raises(ValueError):
        fit_position_floor(clean[:5], covs[:5])


def test_position_floor_in_file_and_covariance(tmp_path):
    cal = calibration_from_data({**GOOD, "position_sigma_m": 0.05})
    back = load_range_calibration(write_range_calibration(tmp_path / "c.yaml", cal))
    assert back.position_sigma == pytest.approx(0.05)
    assert calibration_from_data(GOOD).position_sigma is None
    for bad in (0.0, -0.1, float("nan"), "x", 11.0):
        with pytest.raises(CalibrationFileError, match="position_sigma_m"):
            calibration_from_data({**GOOD, "position_sigma_m": bad})
    with pytest.raises(ValueError):
        RobustRangeConfig(position_sigma_m=-1.0)
    rng = np.random.default_rng(2)
    amap, x = _scene(rng, 8)
    sig = np.full(8, 0.05)
    r = np.linalg.norm(amap.points - x, axis=1) + sig * rng.normal(size=8)
    base = RobustRangeLocalizer(RangeLocalizer(amap, EstimatorConfig()))
    floor = RobustRangeLocalizer(
        RangeLocalizer(amap, EstimatorConfig()), RobustRangeConfig(position_sigma_m=0.1)
    )
    e0, e1 = base.localize(amap.ids, r, sigmas=sig), floor.localize(amap.ids, r, sigmas=sig)
    assert e0.trusted == e1.trusted and np.allclose(e0.position, e1.position)
    np.testing.assert_allclose(e1.covariance - e0.covariance, 0.01 * np.eye(3), atol=1e-12)


def test_uncalibrated_gate_refuses_fixes_an_unknown_common_offset_leaves_open():
    from autotight_ros.estimators.range_robust import offset_free_semi_axis

    rng = np.random.default_rng(4)
    spread = np.column_stack(
        [rng.uniform(-4, 4, 8), rng.uniform(-4, 4, 8), [0.2, 3.0, 0.4, 2.8, 0.3, 2.9, 1.5, 0.1]]
    )
    high = spread.copy()
    high[:, 2] = [2.0, 3.0, 2.2, 2.8, 2.4, 2.9, 2.5, 2.1]  # all above the tag: z trades with b
    x = np.array([0.3, -0.4, 0.3])
    sig = np.full(8, 0.2)
    s1 = offset_free_semi_axis(spread, sig, x)
    assert np.isfinite(s1) and offset_free_semi_axis(spread, 2 * sig, x) == pytest.approx(2 * s1)
    assert offset_free_semi_axis(spread[:4], sig[:4], x) == np.inf  # x and b need 5 ranges
    for pts, trusted in ((spread, True), (high, False)):
        amap = PointMap(ids=np.arange(8), points=pts)
        r = np.linalg.norm(pts - x, axis=1) + 0.01 * rng.normal(size=8)
        gated = RobustRangeLocalizer(
            RangeLocalizer(amap, EstimatorConfig()),
            RobustRangeConfig(max_error_m=1.0, uncalibrated=True),
        ).localize(amap.ids, r, sigmas=sig)
        plain = RobustRangeLocalizer(RangeLocalizer(amap, EstimatorConfig())).localize(
            amap.ids, r, sigmas=sig
        )
        assert plain.trusted
        assert gated.trusted == trusted
        if not trusted:
            assert gated.certified and gated.confident is False
            assert "common range offset unknown" in gated.reason


def test_error_gate_refuses_a_fix_whose_own_ellipse_exceeds_the_limit():
    from autotight_ros.estimators.range_robust import ellipse_semi_axis

    assert ellipse_semi_axis(np.diag([0.01, 0.04, 0.09])) == pytest.approx(
        np.sqrt(11.344866730144373 * 0.09)
    )
    assert ellipse_semi_axis(None) == np.inf
    rng = np.random.default_rng(2)
    amap, x = _scene(rng, 8)
    sig = np.full(8, 0.05)
    r = np.linalg.norm(amap.points - x, axis=1) + sig * rng.normal(size=8)
    for floor, trusted in ((0.1, True), (0.5, False)):  # semi-axis ~0.35 m / ~1.7 m
        e = RobustRangeLocalizer(
            RangeLocalizer(amap, EstimatorConfig()),
            RobustRangeConfig(position_sigma_m=floor, max_error_m=1.0),
        ).localize(amap.ids, r, sigmas=sig)
        assert e.trusted == trusted and e.certified
        assert trusted or "99 % ellipse of the covariance" in e.reason


def test_influence_gate_refuses_a_fix_two_in_gate_nlos_ranges_pulled_along_its_weak_axis():
    """A STAR-loc window (loop-2d-fast_s1 at 4.11 s, ranges less the whole run's per-anchor
    bias, one sigma 0.096 m): at the mocap tag position [1.35, -0.15, 1.63] the ranges to anchors
    7 and 4 are 0.45 and 0.37 m long (NLOS); every range still passes its gate, the chi-square
    passes, and the fix sits 1 m higher, inside the 1 m gate of its (offset-free) ellipse."""
    from autotight_ros.estimators.range_robust import leave_one_out_shift

    ids, r, pts = NLOS_WINDOW_IDS, NLOS_WINDOW_RANGES, NLOS_WINDOW_ANCHORS
    truth = NLOS_WINDOW_TRUTH
    amap = PointMap(ids=ids, points=pts)
    sig = np.full(7, 0.0959)
    out = {}
    for gate in (False, True):
        out[gate] = RobustRangeLocalizer(
            RangeLocalizer(amap, EstimatorConfig()),
            RobustRangeConfig(max_error_m=1.0, uncalibrated=True, influence_gate=gate),
        ).localize(ids, r, sigmas=sig)
    before, after = out[False], out[True]
    assert before.trusted and np.linalg.norm(before.position - truth) > 1.0
    assert after.certified and not after.trusted and after.confident is False
    assert "error bound" in after.reason and "leave-one-out shift" in after.reason
    # the shift is that of a real fit without one range: dropping anchor 7 moves z down
    shift, k = leave_one_out_shift(pts, r, sig, np.asarray(before.position))
    assert ids[k] == 7 and 0.2 < shift < 1.0
    assert leave_one_out_shift(pts[:4], r[:4], sig[:4], truth) == (0.0, -1)
    # four ranges: nothing to leave out, the bound is untestable: not trusted (with the gate)
    four = np.linalg.norm(pts[:4] - truth, axis=1)
    for gate in (False, True):
        e4 = RobustRangeLocalizer(
            RangeLocalizer(PointMap(ids=ids[:4], points=pts[:4]), EstimatorConfig()),
            RobustRangeConfig(max_error_m=1.0, position_sigma_m=0.05, influence_gate=gate),
        ).localize(ids[:4], four, sigmas=sig[:4])
        assert e4.certified and e4.trusted is (not gate), e4.reason
        assert ("leave none out" in e4.reason) is gate
    # a clean window of the same geometry keeps its trust
    clean = np.linalg.norm(pts - truth, axis=1)
    assert (
        RobustRangeLocalizer(
            RangeLocalizer(amap, EstimatorConfig()),
            RobustRangeConfig(max_error_m=1.0, position_sigma_m=0.05, influence_gate=True),
        )
        .localize(ids, clean, sigmas=sig)
        .trusted
    )
