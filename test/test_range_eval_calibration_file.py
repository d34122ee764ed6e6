"""The eval's self-calibrated range variant replays the node with ``calibration_file`` (the raw
ranges, corrected by the node), as a deployed node runs; not ranges corrected in the recording."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from autotight_ros.bags import convert_starloc as convert_module
from autotight_ros.bags.mcap_io import read_recording
from autotight_ros.bags.range_eval import evaluate_range_run
from autotight_ros.bags.simulate import SimulationConfig, simulate
from autotight_ros.calibration.range_calibration_file import load_range_calibration


@pytest.fixture
def biased_recording():
    """Simulated UWB recording, one bias per anchor (0.1-0.4 m: antenna delays, every range
    long); the stereo part is dropped."""
    rec = simulate(SimulationConfig(seed=3, n_frames=120, range_sigma=0.03))
    bias = {int(a): 0.1 + 0.3 * k / 7 for k, a in enumerate(rec.anchors.ids)}
    ranges = [replace(r, range=r.range + bias[r.anchor_id]) for r in rec.ranges]
    return replace(rec, ranges=ranges, frames=[], info=dict(rec.info, tag_is_camera=False)), bias


def test_self_calibrated_variant_replays_the_node_with_calibration_file(
    biased_recording, tmp_path, monkeypatch
):
    rec, bias = biased_recording
    monkeypatch.setattr(convert_module, "convert_starloc", lambda *a, **k: rec)
    rows = evaluate_range_run(tmp_path, "sim", tmp_path, max_frames=60, position_floor=False)
    cal_rows = [r for r in rows if r["ranges"] == "raw+self-calibrated"]
    assert len(cal_rows) == 4 and {r["ranges"] for r in rows} == {"raw", "raw+self-calibrated"}
    path = cal_rows[0]["calibration_file"]
    assert path and all(r["calibration_file"] == path for r in cal_rows)
    cal = load_range_calibration(path)
    assert max(abs(cal.bias[a] - b) for a, b in bias.items()) < 0.05
    # the replayed bag holds the raw (biased) ranges: the node applied the file
    replayed, _ = read_recording(tmp_path / "sim-range-raw_self-calibrated.mcap")
    raw_r = np.array([r.range for r in rec.ranges])
    assert np.allclose([r.range for r in replayed.ranges], raw_r)

    def row(ranges, proto="all anchors", robust="on"):
        (r,) = [
            r
            for r in rows
            if r["ranges"] == ranges and r["protocol"] == proto and r["robust"] == robust
        ]
        return r

    raw, fixed = row("raw"), row("raw+self-calibrated")
    # raw: uncalibrated node, a common offset unknown; with the file the fixes are right
    print({k: (raw[k], fixed[k]) for k in ("percent_trusted", "rmse_position_trusted_m")})
    assert fixed["percent_trusted"] >= 80.0  # the rest: mirror-ambiguous windows
    assert fixed["rmse_position_trusted_m"] < 0.1
    assert (
        raw["percent_trusted"] < fixed["percent_trusted"] - 10.0
        or not raw["rmse_position_trusted_m"] < 2.0 * fixed["rmse_position_trusted_m"]
    )
