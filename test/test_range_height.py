"""Declared tag height: the d = 2 certified range fix, its file keys and its front-end route."""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from autotight_ros.calibration.range_calibration_file import (
    CalibrationFileError,
    calibration_from_data,
    load_range_calibration,
    write_range_calibration,
)
from autotight_ros.calibration.range_tag_height import declared_tag_height
from autotight_ros.estimators import EstimatorConfig, RangeLocalizer
from autotight_ros.estimators.range_height import HeightRangeEstimator, TagHeight
from autotight_ros.estimators.range_robust import RobustRangeConfig, RobustRangeLocalizer
from autotight_ros.types import PointMap, RangeMeasurements

# near-coplanar anchors as STAR-loc s5 (heights 1.54-1.66 m), tag ~0.5 m above their plane
ANCHORS = np.array([[0.0, 0.0, 1.54], [6.0, 0.2, 1.60], [5.8, 5.0, 1.66], [0.3, 4.8, 1.58]])
Z0 = 2.1


def _oracle():
    """tools/range_height_soundness.py (the oracle: numpy grid + scipy, no package code)."""
    path = Path(__file__).resolve().parent.parent / "tools" / "range_height_soundness.py"
    spec = importlib.util.spec_from_file_location("range_height_soundness", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_height_fix_certified_and_globally_optimal():
    rng = np.random.default_rng(3)
    est = HeightRangeEstimator(TagHeight(Z0, 0.05))
    oracle = _oracle()
    n_cert = 0
    for _ in range(12):
        p = np.array([rng.uniform(0.5, 5.5), rng.uniform(0.5, 4.5), Z0 + 0.03 * rng.normal()])
        r = np.linalg.norm(ANCHORS - p, axis=1) + 0.05 * rng.normal(size=4)
        s = np.full(4, 0.05)
        e = est.estimate(RangeMeasurements(anchors=ANCHORS, ranges=r, sigmas=s))
        assert e.ok and e.position is not None and e.position[2] == Z0
        assert e.covariance is not None and e.covariance[2, 2] == pytest.approx(0.05**2)
        if not e.certified:
            continue
        n_cert += 1
        f = oracle.oracle_cost(ANCHORS, r, s, Z0, 0.05)
        # the certificate says no position is better than the fix: the oracle must agree
        best, _ = oracle.oracle_min(f, (-3, -3), (9, 8))
        assert f(e.position[:2]) <= best * (1 + 1e-6) + 1e-9
        assert np.linalg.norm(e.position[:2] - p[:2]) < 0.5
    assert n_cert >= 10


def test_near_coplanar_anchors_without_height_are_not_trusted_but_with_height_are():
    rng = np.random.default_rng(7)
    pm = PointMap(ids=np.arange(4), points=ANCHORS)
    plain = RobustRangeLocalizer(RangeLocalizer(pm, EstimatorConfig()), RobustRangeConfig())
    high = RobustRangeLocalizer(
        RangeLocalizer(pm, EstimatorConfig()),
        RobustRangeConfig(tag_height_m=Z0, tag_height_sigma_m=0.05),
    )
    n_plain = n_high = 0
    for _ in range(10):
        p = np.array([rng.uniform(1, 5), rng.uniform(1, 4), Z0])
        r = np.linalg.norm(ANCHORS - p, axis=1) + 0.03 * rng.normal(size=4)
        s = np.full(4, 0.05)
        n_plain += plain.localize(np.arange(4), r, sigmas=s).trusted
        e = high.localize(np.arange(4), r, sigmas=s)
        if e.trusted:
            n_high += 1
            assert np.linalg.norm(e.position - p) < 0.3
            assert e.robust == "consensus" and "tag height declared" in e.reason
    assert n_plain <= 2 and n_high >= 8


def test_height_route_refuses_an_nlos_range():
    """One range 1 m long (NLOS) among five: the chi-square / leave-one-out test refuses it."""
    a = np.vstack([ANCHORS, [[3.0, -0.5, 1.62]]])
    pm = PointMap(ids=np.arange(5), points=a)
    loc = RobustRangeLocalizer(
        RangeLocalizer(pm, EstimatorConfig()),
        RobustRangeConfig(tag_height_m=Z0, tag_height_sigma_m=0.05, max_error_m=1.0),
    )
    p = np.array([2.5, 2.0, Z0])
    r = np.linalg.norm(a - p, axis=1)
    r[2] += 1.0
    e = loc.localize(np.arange(5), r, sigmas=np.full(5, 0.05))
    assert not e.trusted
    assert "inconsistent" in e.reason


def test_wrong_height_is_caught_by_the_chi_square_with_varied_anchor_heights():
    a = np.array([[0, 0, 0.3], [6, 0, 2.8], [6, 5, 0.4], [0, 5, 2.9], [3, -1, 1.5]], float)
    est_loc = RobustRangeLocalizer(
        RangeLocalizer(PointMap(ids=np.arange(5), points=a), EstimatorConfig()),
        RobustRangeConfig(tag_height_m=1.0, tag_height_sigma_m=0.05),
    )
    p = np.array([1.0, 1.2, 2.0])  # 1 m above the declared height, near anchors 0 and 1
    r = np.linalg.norm(a - p, axis=1)
    e = est_loc.localize(np.arange(5), r, sigmas=np.full(5, 0.03))
    assert not e.trusted


def test_tag_height_config_is_validated():
    with pytest.raises(ValueError):
        RobustRangeConfig(tag_height_m=1.0, tag_height_sigma_m=0.0)
    with pytest.raises(ValueError):
        RobustRangeConfig(tag_height_m=float("inf"))
    with pytest.raises(ValueError):
        TagHeight(1.0, -0.1)


def test_calibration_file_tag_height_keys(tmp_path):
    base = {
        "format": "autotight_range_calibration",
        "version": 1,
        "anchors": [{"id": 3, "bias_m": 0.2, "sigma_m": 0.05}],
    }
    cal = calibration_from_data({**base, "tag_height_m": 2.13, "tag_height_sigma_m": 0.05})
    assert cal.tag_height == 2.13 and cal.tag_height_sigma == 0.05
    back = load_range_calibration(write_range_calibration(tmp_path / "c.yaml", cal))
    assert (back.tag_height, back.tag_height_sigma) == (2.13, 0.05)
    assert calibration_from_data(base).tag_height is None
    bad = [
        {**base, "tag_height_m": 2.0},
        {**base, "tag_height_sigma_m": 0.1},
        {**base, "tag_height_m": "high", "tag_height_sigma_m": 0.1},
        {**base, "tag_height_m": 2.0, "tag_height_sigma_m": 0.0},
        {**base, "tag_height_m": float("nan"), "tag_height_sigma_m": 0.1},
        {**base, "tag_height_m": 2e4, "tag_height_sigma_m": 0.1},
    ]
    for b in bad:
        with pytest.raises(CalibrationFileError):
            calibration_from_data(b, "f.yaml")
    no_height = dataclasses.replace(cal, tag_height=None, tag_height_sigma=None)
    assert "tag_height_m" not in no_height.to_data()


def test_declared_tag_height_from_ground_truth():
    z, s = declared_tag_height([2.10, 2.12, 2.11, 2.13, 2.09, 2.10, 2.11, 2.12, 2.10, 2.11])
    assert z == pytest.approx(2.11) and s == 0.05  # std below the floor
    z, s = declared_tag_height(np.r_[np.full(10, 1.0), np.full(10, 2.0), [np.nan]])
    assert s == pytest.approx(0.5)
    with pytest.raises(ValueError):
        declared_tag_height([1.0, 2.0])


def test_node_tag_height_from_parameters_or_calibration_file():
    from types import SimpleNamespace

    from autotight_ros.nodes.range_localizer import RANGE_PARAMS, RangeLocalizerNode

    names = {p.name: p for p in RANGE_PARAMS}
    assert names["tag_height_m"].default == 0.0 and names["tag_height_sigma_m"].default == 0.0
    cal = calibration_from_data(
        {
            "format": "autotight_range_calibration",
            "version": 1,
            "tag_height_m": 2.1,
            "tag_height_sigma_m": 0.07,
            "anchors": [{"id": 1, "bias_m": 0.0}],
        }
    )
    off = {"tag_height_m": 0.0, "tag_height_sigma_m": 0.0}
    fake = SimpleNamespace(params=off, _calibration=None)
    assert RangeLocalizerNode._tag_height(fake) == {}  # type: ignore[arg-type]
    fake = SimpleNamespace(params=off, _calibration=cal)
    got = RangeLocalizerNode._tag_height(fake)  # type: ignore[arg-type]
    assert got == {"tag_height_m": 2.1, "tag_height_sigma_m": 0.07}
    on = {"tag_height_m": 0.4, "tag_height_sigma_m": 0.02}
    fake = SimpleNamespace(params=on, _calibration=cal)  # the parameters win
    got = RangeLocalizerNode._tag_height(fake)  # type: ignore[arg-type]
    assert got == {"tag_height_m": 0.4, "tag_height_sigma_m": 0.02}


def test_one_nlos_range_on_near_collinear_anchors_is_not_trusted():
    """Four anchors near a line, the tag off to one side, one range 1.96 m long (NLOS): the full
    fit lands on the other side (8 m off) and is consistent; without that range the others fit
    the true side, so the fix is refused as ambiguous."""
    a = np.array([[-2.7, 1.86, 1.59], [2.7, -0.26, 1.55], [-1.29, 2.42, 1.56], [0.38, 1.37, 1.57]])
    truth = np.array([-1.502, -2.389, 1.451])
    r = np.linalg.norm(a - truth, axis=1) + np.array([1.96, -0.08, -0.01, -0.05])
    loc = RobustRangeLocalizer(
        RangeLocalizer(PointMap(ids=np.arange(4), points=a), EstimatorConfig()),
        RobustRangeConfig(tag_height_m=1.4427, tag_height_sigma_m=0.02, max_error_m=1.0),
    )
    e = loc.localize(np.arange(4), r, sigmas=np.full(4, 0.1))
    assert e.position is not None
    assert not e.trusted or np.linalg.norm(e.position - truth) < 1.0
    assert not e.trusted and "ambiguity" in e.reason


def test_calibrate_cli_tag_height(tmp_path):
    """``autotight-calibrate --node range --tag-height`` writes the median ground-truth height
    and its std (floored) to the calibration file; without the flag it writes none."""
    import yaml

    from autotight_ros.bags import calibrate_cli
    from autotight_ros.bags.mcap_io import write_recording
    from autotight_ros.bags.recording import RangeSample, Recording

    rng = np.random.default_rng(0)
    a = np.vstack([ANCHORS, [[3.0, -0.5, 2.9], [3.0, 5.5, 0.4]]])
    amap = PointMap(ids=np.arange(10, 16), points=a)
    samples, t, heights = [], 1_000_000_000, []
    for k in range(120):
        x = np.array([3 + 2 * np.cos(k / 10), 2.5 + 2 * np.sin(k / 10), 2.1 + 0.2 * np.sin(k)])
        heights.append(x[2])
        for i, p in zip(amap.ids.tolist(), amap.points):
            t += 10_000_000
            r = float(np.linalg.norm(p - x) + 0.02 * rng.normal())
            samples.append(RangeSample(t, i, r, 0.0, x))
    bag = tmp_path / "r.mcap"
    write_recording(Recording(name="r", source="test", anchors=amap, ranges=samples), bag)
    out = tmp_path / "params.yaml"
    args = [str(bag), "--node", "range", "--out", str(out)]
    assert calibrate_cli.main([*args, "--tag-height"]) == 0
    params = yaml.safe_load(out.read_text())["range_localizer"]["ros__parameters"]
    cal = load_range_calibration(params["calibration_file"])
    assert cal.tag_height is not None and cal.tag_height_sigma is not None
    assert abs(cal.tag_height - 2.1) < 0.05 and 0.1 < cal.tag_height_sigma < 0.2
    assert calibrate_cli.main(args) == 0
    params = yaml.safe_load(out.read_text())["range_localizer"]["ros__parameters"]
    assert load_range_calibration(params["calibration_file"]).tag_height is None
