"""``range_localizer``: certified UWB tag position per window of ranges (range-only, paper 000 eq 26).

Subscribes ``ranges`` (``sensor_msgs/Range``; anchor named by ``header.frame_id``: the map entry's
``frame_id``, ``anchor_id_pattern``, or the trailing integer; others are counted
``unknown_anchor_frames`` and dropped with a WARN certificate; a range to an anchor that is not in
the map is counted ``dropped_unknown_anchor`` and reported, throttled, as a WARN certificate) and the
anchor map (``map_file`` or the ``map_topic`` cloud); groups ranges into windows (see
``range_window.py``: by ``window_s`` of stamp time, a repeated anchor, or once every anchor
reported) and publishes one ``pose`` (position, identity orientation, unknown rotation variance) and
one ``certificate`` per window, stamped with the newest range of the window.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from sensor_msgs.msg import Range

from autotight_ros.calibration.range_calibration_file import (
    CalibrationFileError,
    load_range_calibration,
)
from autotight_ros.estimators.range_robust import RobustRangeConfig, RobustRangeLocalizer
from autotight_ros.estimators.range_robust import warm_up as warm_up_robust
from autotight_ros.estimators.warmup import warm_up_range
from autotight_ros.kernels import BACKEND
from autotight_ros.types import Estimate, Status
from msg_adapters.errors import AdapterError
from msg_adapters.maps import anchor_frames, load_yaml_file
from msg_adapters.ranges import AnchorResolver, range_reading_from_msg, variance_problem
from msg_adapters.stamps import ns_to_stamp

from .entry import run_node
from .estimator_factory import EstimatorSetupError, make_range_localizer
from .frame_outputs import frame_params
from .localizer_base import LocalizerNode, common_params, steady_clock
from .params import Param, ParameterError, positive
from .qos import sensor_input_qos
from .range_window import RangeBatch, RangeWindow

NODE_NAME = "range_localizer"
#: accepted range noise std [m] (range_sigma and sqrt(Range.variance)): the weights 1/sigma^2
#: stay within the range the SDP is conditioned for
RANGE_SIGMA_RANGE = (1e-4, 1e2)
SWAP_CHECK_DEFAULT = RobustRangeConfig.swap_check
RANGE_PARAMS = (
    common_params(map_topic="anchors", min_measurements=4, qos_depth=50)
    + [
        positive(
            "range_sigma",
            0.1,
            "range noise std [m], used when Range.variance is 0",
            at_least=RANGE_SIGMA_RANGE[0],
            at_most=RANGE_SIGMA_RANGE[1],
            dynamic=True,
        ),
        positive(
            "window_s",
            0.1,
            "longest stamp span of one window of ranges [s]",
            at_least=1e-3,
            at_most=3600.0,
        ),
        Param("close_on_all_anchors", True, "close a window as soon as every map anchor reported"),
        Param(
            "max_window_ranges",
            64,
            "a window closes when it holds this many ranges (at least min_measurements)",
            at_least=3,
            at_most=100_000,
        ),
        Param(
            "anchor_id_pattern",
            "",
            "regex on Range.header.frame_id whose first group is the "
            "anchor id (after the map's per-anchor frame_id names); empty: trailing integer",
        ),
        Param(
            "calibration_file",
            "",
            "per-anchor range bias and sigma (YAML written by "
            "'autotight-calibrate --node range'; docs/range-robust.md); empty: none",
        ),
        Param(
            "robust",
            True,
            "NLOS-robust consensus over anchors (estimators/range_robust.py); "
            "the certificate diagnostic says robust: consensus | none",
        ),
        Param(
            "max_outlier_fraction",
            0.4,
            "robust: largest fraction of a window's ranges rejected",
            at_least=0.0,
            at_most=0.49,
        ),
        Param(
            "max_error_m",
            1.0,
            "a fix is trusted only when its 99 % ellipse lies within this many m (without "
            "calibration_file: the ellipse with a common range offset unknown); 0: no such gate",
            at_least=0.0,
            at_most=1e3,
        ),
        Param(
            "influence_gate",
            "auto",
            "max_error_m also bounds 99 % semi-axis + the largest leave-one-out shift of an "
            "NLOS-like range, fewer than 5 inliers untrusted (docs/range-robust.md); auto: "
            "always with a calibration_file, else never",
            choices=("auto", "always", "never"),
        ),
        Param(
            "subset_check",
            "rejected",
            "robust: test a trusted fix against every other subset of its ranges consistent "
            "elsewhere (a swapped or moved anchor): rejected = fixes that rejected ranges, "
            "always, never (docs/range-robust.md)",
            choices=("rejected", "always", "never"),
        ),
        Param(
            "swap_check",
            SWAP_CHECK_DEFAULT,
            "robust: test a trusted fix against the window with two anchors' ranges exchanged "
            "(two ids swapped in the map); refuses fixes on symmetric anchor layouts "
            "(docs/range-robust.md)",
        ),
        Param(
            "tag_height_m",
            0.0,
            "declared tag height [m, map frame] (used when tag_height_sigma_m > 0): the "
            "height-constrained d = 2 certified fix (docs/range-robust.md)",
            at_least=-1e4,
            at_most=1e4,
        ),
        Param(
            "tag_height_sigma_m",
            0.0,
            "std of the declared tag height [m]; 0: no height declared by parameter (the "
            "calibration_file's tag_height_m / tag_height_sigma_m then apply, if any)",
            at_least=0.0,
            at_most=10.0,
        ),
    ]
    + frame_params("tag_frame", "uwb_tag", extrinsic=False)
)


class RangeLocalizerNode(LocalizerNode):
    """UWB ranges + anchor map -> certified position (never raises from a callback).
    The published position is that of ``tag_frame`` (and of ``base_frame``, which must then be
    the frame of the tag antenna: range-only gives no orientation to carry a lever arm)."""

    SENSOR_FRAME_PARAM = "tag_frame"

    def __init__(self, node_name: str = NODE_NAME, **node_kwargs: Any) -> None:
        self._localizer = None
        self._estimator = None
        self._setup_error = ""
        self._window: RangeWindow | None = None
        self._anchor_ids: set = set()
        self._calibration = None
        self._last_arrival = time.monotonic()
        super().__init__(node_name, RANGE_PARAMS, **node_kwargs)

    def check_params(self, values: dict) -> str | None:
        """A window must be able to hold ``min_measurements`` ranges."""
        if values["max_window_ranges"] < values["min_measurements"]:
            return (
                f"min_measurements {values['min_measurements']} > max_window_ranges "
                f"{values['max_window_ranges']}: no window could be solved"
            )
        return super().check_params(values)

    def setup(self) -> None:
        p = self.params
        problem = self.check_params(p)
        if problem:
            raise ParameterError(f"parameter 'min_measurements': {problem}")
        self._window = RangeWindow(
            p["window_s"],
            close_on_all_anchors=p["close_on_all_anchors"],
            max_ranges=p["max_window_ranges"],
        )
        frames = {}
        if p["map_file"]:
            try:
                frames = anchor_frames(
                    load_yaml_file(Path(p["map_file"]).expanduser()), p["map_file"]
                )
            except AdapterError as err:
                raise ParameterError(f"parameter 'map_file': {err}") from err
        if p["calibration_file"]:
            try:
                self._calibration = load_range_calibration(p["calibration_file"])
            except CalibrationFileError as err:
                raise ParameterError(f"parameter 'calibration_file': {err}") from err
        try:
            self._resolver = AnchorResolver(frames, p["anchor_id_pattern"])
        except AdapterError as err:
            raise ParameterError(f"parameter 'anchor_id_pattern': {err}") from err
        try:  # builds the estimator now: a bad constraint set / templates file refuses the start
            self._estimator = make_range_localizer(self.params).estimator
        except EstimatorSetupError as err:
            raise ParameterError(str(err)) from err
        if self._estimator.provider.note:
            self.get_logger().warning(self._estimator.provider.note)
        warm_s = warm_up_range(self._estimator)  # compile / load the kernels before the first fix
        if p["robust"]:
            warm_s += warm_up_robust()
        if self.point_map is not None:
            self.on_map_changed()
        self.create_subscription(
            Range,
            "ranges",
            self.guarded_with_info("ranges", self._on_range),
            sensor_input_qos(p["qos_depth"]),
        )
        self.create_timer(
            p["window_s"],
            self.guarded_timer("range window", self._flush_stale),
            clock=steady_clock(),
        )  # runs under use_sim_time without /clock
        self.get_logger().info(
            f"ready: strategy {p['strategy']}, window {p['window_s']} s, "
            f"kernels {BACKEND} (warm-up {warm_s:.2f} s)"
        )

    def on_params_changed(self, names) -> None:
        """New thresholds: rebuild the estimator (range_sigma is read per batch)."""
        try:
            self._estimator = make_range_localizer(self.params).estimator
        except EstimatorSetupError as err:
            self._setup_error = str(err)
            return
        if self.point_map is not None:
            self.on_map_changed()

    def on_map_changed(self) -> None:
        self._localizer, self._setup_error = None, ""
        self._window.set_anchors(self.point_map.ids)
        self._anchor_ids = {int(a) for a in self.point_map.ids}
        try:
            self._localizer = RobustRangeLocalizer(
                make_range_localizer(self.params, self.point_map, self._estimator),
                RobustRangeConfig(
                    enabled=bool(self.params["robust"]),
                    max_outlier_fraction=float(self.params["max_outlier_fraction"]),
                    position_sigma_m=float(
                        getattr(self._calibration, "position_sigma", None) or 0.0
                    ),
                    max_error_m=float(self.params["max_error_m"]),
                    subset_check=str(self.params["subset_check"]),
                    swap_check=bool(self.params["swap_check"]),
                    uncalibrated=self._calibration is None,
                    influence_gate=self.params["influence_gate"] == "always"
                    or (self.params["influence_gate"] == "auto" and self._calibration is not None),
                    **self._tag_height(),
                ),
            )
        except (EstimatorSetupError, ValueError) as err:
            self._setup_error = str(err)
            self.get_logger().error(f"estimator not ready: {err}")

    def _tag_height(self) -> dict:
        """``RobustRangeConfig`` fields of the declared tag height: the parameters when
        ``tag_height_sigma_m`` > 0, else the calibration file's keys, else none."""
        p, cal = self.params, self._calibration
        if float(p["tag_height_sigma_m"]) > 0.0:
            z, s = float(p["tag_height_m"]), float(p["tag_height_sigma_m"])
        elif cal is not None and cal.tag_height is not None and cal.tag_height_sigma:
            z, s = float(cal.tag_height), float(cal.tag_height_sigma)
        else:
            return {}
        return {"tag_height_m": z, "tag_height_sigma_m": s}

    # -- ranges ---------------------------------------------------------------------------------
    def _on_range(self, msg: Range, info: Any = None) -> None:
        self._last_arrival = time.monotonic()
        self.count_queue_drops("ranges", info)
        stamp = msg.header.stamp
        backwards = self.stamp_went_backwards(stamp)
        if backwards:
            self.reject(backwards, stamp)
            return
        try:
            reading = range_reading_from_msg(msg, self._resolver)
        except AdapterError as err:
            self.counters["unknown_anchor_frames"] += 1
            self.reject(f"range rejected: {err}", stamp)
            return
        problem = variance_problem(reading.variance, RANGE_SIGMA_RANGE)
        if problem:  # refused, not replaced: a broken driver must not look like a good one
            self.counters["rejected_range_variance"] += 1
            self.reject(f"range rejected: {problem}", stamp)
            return
        if self.point_map is not None and reading.anchor_id not in self._anchor_ids:
            # dropped before windowing (it would close windows early / grow them): counted and
            # reported as a WARN certificate at most once per guard.REPORT_PERIOD_S
            self.report_side_input(
                "unknown anchor",
                f"range rejected: anchor {reading.anchor_id} is not in the anchor map",
                stamp,
                counter="dropped_unknown_anchor",
            )
            return
        self.accept_stamp(stamp)
        for batch in self._window.add(reading):
            self.process_batch(batch)

    def on_stamp_reset(self) -> None:
        """Clock reset: the open window spans the old time base; solve it now."""
        batch = self._window.flush()
        if batch is not None:
            self.process_batch(batch)

    def _flush_stale(self) -> None:
        """Close the open window when no range arrived for ``window_s`` of wall time."""
        if len(self._window) and time.monotonic() - self._last_arrival >= self.params["window_s"]:
            batch = self._window.flush()
            if batch is not None:
                self.process_batch(batch)

    def flush(self) -> Estimate | None:
        """Solve the open window now (end of a replay); None when it is empty."""
        batch = self._window.flush()
        return None if batch is None else self.process_batch(batch)

    def process_batch(self, batch: RangeBatch) -> Estimate:
        """Solve one window of ranges and publish its certificate (and position)."""
        stamp = ns_to_stamp(batch.stamp_ns)
        if self._setup_error:
            return self.reject(
                f"estimator not ready: {self._setup_error}",
                stamp,
                len(batch),
                status=Status.SOLVER_ERROR,
            )
        if self._localizer is None:
            return self.reject(
                f"no anchor map yet (waiting on '{self.params['map_topic']}')", stamp, len(batch)
            )
        sigma = self.params["range_sigma"]
        variances = np.where(batch.variances > 0, batch.variances, sigma**2)
        ranges, sigmas = batch.ranges, np.sqrt(variances)
        if self._calibration is not None:  # r - bias, per-anchor sigma (calibration file)
            ranges, sigmas = self._calibration.apply(batch.anchor_ids, ranges, sigmas)
        self.last_input_ids = batch.anchor_ids
        estimate = self._localizer.localize(
            batch.anchor_ids, ranges, stamp=batch.stamp_ns * 1e-9, sigmas=sigmas
        )
        return self.publish_estimate(estimate, stamp)


def main(args: list[str] | None = None) -> int:
    """Console entry point ``range_localizer`` (``ros2 run autotight_ros range_localizer``)."""
    return run_node(
        RangeLocalizerNode,
        NODE_NAME,
        args,
        RANGE_PARAMS,
        "Certified UWB tag position per window of ranges (range-only, paper 000).",
    )


if __name__ == "__main__":
    sys.exit(main())
