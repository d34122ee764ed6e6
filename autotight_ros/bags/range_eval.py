"""Range-only runs in both protocols and three range sources, for ``make eval``.

Per STAR-loc UWB run: ranges = ``range_calib`` (the dataset's calibration, setups s1-s4 only),
``raw``, and ``raw+self-calibrated``: the raw ranges replayed with the node parameter
``calibration_file`` set to the file ``autotight-calibrate --node range`` writes for the recording
itself (per-anchor bias and sigma, ``calibration/range_noise.py``, and the position floor of
``calibration/range_position_floor.py``; ``bags/calibrate_cli.range_calibration``), as a deployed
node runs; each replayed through the range node with 4 random anchors (paper 000 VII-B) and with
every anchor heard, the robust consensus front end on and off. :func:`evaluate_range_run` returns
row dicts. ``precorrected=True`` gives the older route (ranges corrected in the recording, one
sigma, no ``calibration_file``) for comparison.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

SUMMARY_KEYS = (
    "n_poses",
    "percent_certified",
    "percent_consistent",
    "percent_trusted",
    "rmse_position_trusted_m",
    "median_position_trusted_m",
    "max_position_trusted_m",
    "ellipse_coverage_99_trusted",
)


def self_calibrated(rec):
    """(recording with bias-corrected ranges and variance sigma^2, RangeNoise): the ranges
    pre-corrected in the recording (the route before ``calibration_file``; no node does this)."""
    from autotight_ros.calibration.range_noise import calibrate_ranges

    noise = calibrate_ranges(
        rec.anchors, [r.anchor_id for r in rec.ranges], [r.range for r in rec.ranges]
    )
    ranges = [
        replace(r, range=r.range - noise.bias.get(r.anchor_id, 0.0), variance=noise.sigma**2)
        for r in rec.ranges
    ]
    out = replace(
        rec,
        ranges=ranges,
        info=dict(
            rec.info,
            range_column="range - autotight-calibrate bias",
            range_noise={"sigma": noise.sigma, "bias": noise.bias, "converged": noise.converged},
        ),
    )
    return out, noise


def self_calibration_file(rec, path: Path, position_floor: bool = True):
    """Write the calibration file ``autotight-calibrate --node range`` writes for ``rec`` to
    ``path``; returns (path, RangeNoise, RangeCalibration)."""
    from autotight_ros.calibration.range_calibration_file import write_range_calibration

    from .calibrate_cli import range_calibration

    noise, cal, _ = range_calibration(rec, position_floor=position_floor)
    return write_range_calibration(path, cal).resolve(), noise, cal


def evaluate_range_run(
    root: Path,
    run: str,
    out: Path,
    seed: int = 0,
    max_frames=None,
    precorrected: bool = False,
    position_floor: bool = True,
) -> list[dict]:
    from .convert_starloc import convert_starloc
    from .mcap_io import write_recording
    from .replay import ReplayOptions, replay

    raw = convert_starloc(root, run, kinds=["uwb"], calibrated_ranges=False)
    sources = {"raw": raw}
    calib = convert_starloc(root, run, kinds=["uwb"])
    if calib.info.get("range_column") == "range_calib":
        sources["range_calib"] = calib
    name_sc = "raw+self-calibrated"
    cal_file, cal = None, None
    if precorrected:
        sources[name_sc], noise = self_calibrated(raw)
    else:  # the raw ranges; the node corrects them from its calibration_file parameter
        cal_path = out / f"{run}-range-raw_self-calibrated.calibration.yaml"
        cal_file, noise, cal = self_calibration_file(raw, cal_path, position_floor)
        sources[name_sc] = replace(
            raw, info=dict(raw.info, range_column="range (raw; node calibration_file)")
        )
    rows = []
    for name, rec in sources.items():
        bag = out / f"{run}-range-{name.replace('+', '_')}.mcap"
        if bag.exists():
            bag.unlink()
        write_recording(rec, bag)
        extra: dict = {}
        if name == name_sc and cal_file is not None:
            extra = {"calibration_file": str(cal_file), "range_sigma": float(noise.sigma)}
        for proto, n_anchors in (("4 random anchors", 4), ("all anchors", 0)):
            for robust in (True, False):  # the node's consensus front end (range_robust.py)
                tag = f"{n_anchors or 'all'}-{'robust' if robust else 'plain'}"
                s = replay(
                    bag,
                    out / f"{bag.stem}-{tag}",
                    ReplayOptions(
                        node="range",
                        seed=seed,
                        n_anchors=n_anchors,
                        max_frames=max_frames,
                        progress=False,
                        write_plots=False,
                        parameters={"robust": robust, **extra},
                    ),
                )
                row = {
                    "run": run,
                    "ranges": name,
                    "protocol": proto,
                    "robust": "on" if robust else "off",
                }
                row.update({k: s.get(k, math.nan) for k in SUMMARY_KEYS})
                if name == name_sc:
                    row["sigma_m"] = noise.sigma
                    row["median_abs_bias_m"] = float(np.median(np.abs(list(noise.bias.values()))))
                    row["calibration_file"] = str(cal_file) if cal_file is not None else ""
                    row["position_sigma_m"] = (
                        float(cal.position_sigma or 0.0) if cal is not None else 0.0
                    )
                rows.append(row)
    return rows


def markdown(rows: list[dict]) -> str:
    cols = ("run", "ranges", "protocol", "robust") + SUMMARY_KEYS

    def fmt(v):
        return f"{v:.3g}" if isinstance(v, float) else str(v)

    head = "| " + " | ".join(cols) + " |\n|" + "---|" * len(cols) + "\n"
    return head + "".join("| " + " | ".join(fmt(r.get(c, "")) for c in cols) + " |\n" for r in rows)
