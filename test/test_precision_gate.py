"""The default precision gate (``max_position_error_m`` 0.5 m at ``error_bound_sigmas`` 5), the
ground-truth-free half-split noise fit and the validated stereo noise file."""

import math
from dataclasses import replace

import numpy as np
import pytest

from autotight_ros.calibration.stereo_noise import (
    fit_half_split_noise,
    read_noise_params,
    split_statistics,
)
from autotight_ros.estimators import EstimatorConfig, StereoLocalizer
from autotight_ros.estimators.trust import PRECISION_NOTE
from autotight_ros.geometry.so3 import exp_so3
from autotight_ros.geometry.stereo import project
from autotight_ros.types import PointMap, StereoCamera
from autotight_ros.validation.trust_scenes import CAM, tag_wall


def test_default_gate_is_half_a_metre_at_five_sigma():
    cfg = EstimatorConfig()
    assert cfg.max_position_error_m == 0.5 and cfg.error_bound_sigmas == 5.0


def test_gate_refuses_a_planted_imprecise_pose():
    """Narrow tag walls 6-9 m away: every pose trusted without the gate whose 5 published
    sigmas exceed 0.5 m is refused with the precision reason; a wide wall 2 m away with 4
    corners per tag stays trusted (the gate refuses imprecision, not everything)."""
    rng = np.random.default_rng(3)
    refused = 0
    for _ in range(12):
        _, pts, px = tag_wall(rng, 6.0, 9.0, (0.6, 1.0))
        ids = np.arange(len(pts))
        lm = PointMap(ids, pts)
        free = StereoLocalizer(CAM, lm, EstimatorConfig(max_position_error_m=math.inf))
        e0 = free.localize(ids, px)
        if not e0.trusted or e0.covariance is None:
            continue
        sigma = math.sqrt(np.linalg.eigvalsh(e0.covariance[:3, :3])[-1])
        gated = StereoLocalizer(CAM, lm, EstimatorConfig()).localize(ids, px)
        if 5.0 * sigma > 0.5:
            assert not gated.trusted and PRECISION_NOTE in gated.reason
            refused += 1
    assert refused >= 2
    _, pts, px = tag_wall(np.random.default_rng(0), 2.0, 2.2, (2.5, 3.0), CAM, 0.15)
    ids = np.arange(len(pts))
    est = StereoLocalizer(CAM, PointMap(ids, pts), EstimatorConfig()).localize(ids, px)
    assert est.trusted, est.reason


def _frames(rng, cam: StereoCamera, sigma: float, n_frames: int):
    pts = np.column_stack([rng.uniform(-2, 2, 40), rng.uniform(-1, 1, 40), rng.uniform(3, 7, 40)])
    frames = []
    for _ in range(n_frames):
        C = exp_so3(rng.normal(size=3) * 0.05)
        p = rng.normal(size=3) * 0.2
        sel = rng.choice(40, 12, replace=False)
        px = project(cam, (pts[sel] - p) @ C.T) + sigma * rng.normal(size=(12, 4))
        frames.append((sel, px))
    return PointMap(np.arange(40), pts), frames


def test_half_split_fit_recovers_a_planted_sigma():
    """Pixels with sigma 0.7 px, start model 5 px (7x pessimistic, the STAR-loc situation):
    without margin the fit lands near 0.7 px, and on unseen frames of the same simulation the
    split statistic d2 then has the chi2(6) mean (6) within 25 %."""
    rng = np.random.default_rng(1)
    cam = replace(CAM, sigma_u=0.7, sigma_v=0.7)
    lm, frames = _frames(rng, cam, 0.7, 160)
    start = replace(CAM, sigma_u=5.0, sigma_v=5.0)
    fit = fit_half_split_noise(start, lm, frames[:80], margin=1.0)
    assert fit.converged
    assert 0.7 * 0.85 < fit.sigma_u < 0.7 * 1.35 and fit.sigma_v == pytest.approx(fit.sigma_u)
    d2 = split_statistics(replace(start, sigma_u=fit.sigma_u, sigma_v=fit.sigma_v), lm, frames[80:])
    assert len(d2) >= 60 and 0.6 < d2.mean() / 6.0 < 1.25
    d2_start = split_statistics(start, lm, frames[80:])
    assert d2_start.mean() / 6.0 < 0.1  # the 5 px model is the pessimistic one the fit corrects
    with_margin = fit_half_split_noise(start, lm, frames[:80])
    assert with_margin.sigma_u == pytest.approx(fit.sigma_u * math.sqrt(2.0), rel=0.05)


def test_half_split_fit_refuses_too_few_frames():
    rng = np.random.default_rng(2)
    lm, frames = _frames(rng, CAM, 1.0, 3)
    with pytest.raises(ValueError, match="half-split noise fit"):
        fit_half_split_noise(CAM, lm, frames)


def test_noise_file_round_trip_and_corrupt_files(tmp_path):
    good = tmp_path / "good.yaml"
    good.write_text(
        "stereo_localizer:\n  ros__parameters:\n"
        "    pixel_sigma_u: 2.5\n    pixel_sigma_v: 1.5\n    pixel_correlation: 0.2\n"
    )
    assert read_noise_params(good) == {
        "pixel_sigma_u": 2.5,
        "pixel_sigma_v": 1.5,
        "pixel_correlation": 0.2,
    }
    bad = {
        "negative": "pixel_sigma_u: -1.0\n    pixel_sigma_v: 1.0",
        "nan": "pixel_sigma_u: .nan\n    pixel_sigma_v: 1.0",
        "text": "pixel_sigma_u: two\n    pixel_sigma_v: 1.0",
        "rho": "pixel_sigma_u: 1.0\n    pixel_sigma_v: 1.0\n    pixel_correlation: 1.0",
        "missing": "pixel_sigma_v: 1.0",
    }
    for name, body in bad.items():
        p = tmp_path / f"{name}.yaml"
        p.write_text(f"stereo_localizer:\n  ros__parameters:\n    {body}\n")
        with pytest.raises(ValueError):
            read_noise_params(p)
    for name, text in {"not_yaml": "a: [1, 2\n", "list": "- 1\n- 2\n", "binary": None}.items():
        p = tmp_path / f"{name}.yaml"
        if text is None:
            p.write_bytes(b"\xff\xfe\x00\x01")
        else:
            p.write_text(text)
        with pytest.raises(ValueError):
            read_noise_params(p)
    with pytest.raises(ValueError, match="cannot read"):
        read_noise_params(tmp_path / "absent.yaml")


def test_calibrate_cli_half_split_writes_a_valid_noise_file(tmp_path):
    """``autotight-calibrate --method half-split`` on a simulated bag (0.7 px) from a 3 px start:
    the written file passes the validated reader and holds ~0.7 px x sqrt(margin 2)."""
    from autotight_ros.bags.calibrate_cli import main
    from autotight_ros.bags.mcap_io import write_recording
    from autotight_ros.bags.simulate import SimulationConfig, simulate

    rec = simulate(
        SimulationConfig(
            seed=2,
            n_frames=40,
            max_per_frame=25,
            min_per_frame=20,
            pixel_sigma_u=0.7,
            pixel_sigma_v=0.7,
        )
    )
    bag = write_recording(rec, tmp_path / "sim.mcap")
    out = tmp_path / "s.yaml"
    args = [str(bag), "--node", "stereo", "--method", "half-split", "--out", str(out)]
    assert main([*args, "--start-sigma", "3.0"]) == 0
    p = read_noise_params(out)
    assert p["pixel_sigma_u"] == pytest.approx(0.7 * math.sqrt(2.0), rel=0.3)
