"""What both localizer nodes share: parameters, the map input, outputs, diagnostics, guards.

A subclass declares its own parameters (``COMMON`` + its own), builds its estimator facade when
the map (and, for stereo, the camera) are known, and calls :meth:`publish_estimate` /
:meth:`reject`. No exception leaves a callback: :meth:`guarded` logs it and publishes an ERROR
certificate, and the next message is handled normally.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2

from autotight_ros.estimators.config import (
    CONSTRAINT_SETS,
    STRATEGIES,
    EstimatorConfig,
    TightnessThresholds,
)
from autotight_ros.types import Estimate, PointMap, Status
from msg_adapters.errors import AdapterError
from msg_adapters.estimates import CertificateMessages, pose_msg_from_estimate
from msg_adapters.maps import load_point_map_yaml, map_file_frame_id, point_map_from_cloud
from msg_adapters.stamps import stamp_to_ns

from .executors import DEFAULT_EXECUTOR, EXECUTORS, with_message_info
from .frame_outputs import FrameOutputs
from .guard import REPORT_PERIOD_S, CallbackGuard, short
from .log_summary import LogSummary
from .params import Param, ParameterError, declare_params, validate_changes
from .qos import latched_map_qos, output_qos

#: largest rdg_max a node accepts (paper 000 judges tightness at 0.1 %; 1 % is the loosest)
MAX_RDG = 1e-2
#: fewest measurements a node may be set to use: 3 landmarks fix a pose (paper 001), 3 ranges a
#: position up to a mirror pair that the certificate and the ambiguity check judge
MIN_MEASUREMENTS = 3
#: smallest nonzero max_solve_ms [ms]: no certified solve fits in less
MIN_SOLVE_BUDGET_MS = 0.5


def _solve_budget(value: float) -> str | None:
    if value == 0.0 or value >= MIN_SOLVE_BUDGET_MS:
        return None
    return f"must be 0 (no limit) or >= {MIN_SOLVE_BUDGET_MS:g} ms"


def _no_limit_as_zero(v: float) -> float:
    """A limit as a node parameter: 0 stands for none (inf), as in ``max_solve_ms``."""
    return 0.0 if v == float("inf") else float(v)


def common_params(map_topic: str, min_measurements: int, qos_depth: int) -> list[Param]:
    """Parameters of both nodes; estimator defaults come from ``EstimatorConfig`` and
    ``TightnessThresholds`` (sdp/settings.py), so they are defined once."""
    est, thr = EstimatorConfig(), TightnessThresholds()
    return [
        Param(
            "map_file", "", "YAML map file (landmarks/anchors: [{id, xyz}]); empty: use map_topic"
        ),
        Param(
            "map_topic", map_topic, "PointCloud2 map topic (fields id, x, y, z; transient local)"
        ),
        Param(
            "map_frame",
            "map",
            "frame of the map and of the published pose",
            check=lambda v: "must not be empty" if not v.strip() else None,
        ),
        Param(
            "strategy",
            str(est.strategy),
            "local solve + certificate, or the SDP relaxation",
            choices=tuple(map(str, STRATEGIES)),
        ),
        Param(
            "constraints",
            est.constraints,
            "redundant constraints of the SDP: learned templates, "
            "analytic (paper 001 eq 25) or primary only",
            choices=CONSTRAINT_SETS,
        ),
        Param("templates_path", "", "directory of learned templates; empty: installed share dir"),
        Param(
            "svr_min",
            thr.svr_min,
            "SVR above which the SDP solution is rank one (paper 001: 1e6)",
            greater_than=1.0,
            at_most=1e15,
            dynamic=True,
        ),
        Param(
            "rdg_max",
            thr.rdg_max,
            "relative duality gap below which a pose is certified (paper 000 "
            "judges tightness at 0.1 %; per pose stricter, see sdp/settings.py)",
            at_least=1e-12,
            at_most=MAX_RDG,
            dynamic=True,
        ),
        Param(
            "eps_max",
            thr.eps_max,
            "certificate residual |H x|_inf bound (paper 000 VII-C)",
            at_least=1e-12,
            at_most=0.1,
            dynamic=True,
        ),
        Param(
            "min_measurements",
            min_measurements,
            "fewest valid measurements for an estimate "
            f"(at least {MIN_MEASUREMENTS}: fewer leave a continuum of poses / positions)",
            at_least=MIN_MEASUREMENTS,
            at_most=100_000,
            dynamic=True,
        ),
        Param(
            "consistency_level",
            0.999,
            "chi2 quantile of the consistency test of the whitened "
            "residual (3N-6 / N-3 dof); OK only for certified and consistent poses",
            at_least=0.5,
            at_most=1.0 - 1e-12,
            check=lambda v: "must lie in (0, 1)" if not 0.0 < v < 1.0 else None,
        ),
        Param(
            "conf_radius_max_pos_m",
            _no_limit_as_zero(est.conf_radius_max_pos_m),
            "trusted "
            "only when every pose whose cost is within chi2(level, 6) of the estimate's "
            "provably lies within this distance [m] (confidence radius, docs/trust.md); "
            "0: no limit",
            at_least=0.0,
        ),
        Param(
            "conf_radius_max_rot_deg",
            _no_limit_as_zero(est.conf_radius_max_rot_deg),
            "... and within this rotation angle [deg] (stereo); 0: no limit",
            at_least=0.0,
        ),
        Param(
            "rectification_max_sigma",
            est.rectification_max_sigma,
            "stereo keypoints with "
            "|v_l - v_r| above this many sigmas of the row difference are refused",
            greater_than=0.0,
        ),
        Param(
            "min_trusted_measurements",
            est.min_trusted_measurements,
            "stereo: poses from fewer landmarks are never trusted (docs/trust.md, small frames)",
            at_least=1,
            at_most=100_000,
        ),
        Param(
            "max_position_error_m",
            _no_limit_as_zero(est.max_position_error_m),
            "stereo: trusted only when error_bound_sigmas published position sigmas (widest "
            "axis) fit within this distance [m] (docs/trust.md); 0: no limit",
            at_least=0.0,
        ),
        Param(
            "error_bound_sigmas",
            est.error_bound_sigmas,
            "stereo: sigmas of the max_position_error_m test",
            greater_than=0.0,
        ),
        Param(
            "calib_sigma_focal_px",
            est.calib_sigma_focal_px,
            "stereo: declared 1-sigma uncertainty of the focal length fu = fv [px]; enters "
            "the covariance and the pixel-space test (docs/trust.md); 0: exact",
            at_least=0.0,
        ),
        Param(
            "calib_sigma_principal_px",
            est.calib_sigma_principal_px,
            "stereo: ... of the principal point cu, cv [px]; 0: exact",
            at_least=0.0,
        ),
        Param(
            "calib_sigma_baseline_m",
            est.calib_sigma_baseline_m,
            "stereo: ... of the baseline [m]; 0: exact",
            at_least=0.0,
        ),
        Param(
            "range_subset_check",
            est.range_subset_check,
            "range: a trusted fix is tested against every other subset explanation of the "
            "window (swapped anchors; docs/trust.md)",
        ),
        Param(
            "max_solve_ms",
            0.0,
            "time budget of one solve [ms]; 0: no limit, else at least "
            f"{MIN_SOLVE_BUDGET_MS:g} ms (a smaller budget fails every solve)",
            at_least=0.0,
            at_most=60_000.0,
            check=_solve_budget,
            dynamic=True,
        ),
        Param(
            "qos_depth",
            qos_depth,
            "depth of the input and output queues (keep last)",
            at_least=1,
            at_most=10_000,
        ),
        Param(
            "stamp_reset_s",
            10.0,
            "an input stamped more than this before the newest one "
            "handled restarts the stamp ordering (clock reset, new bag) instead of being "
            "rejected; smaller backwards steps are rejected",
            at_least=1e-3,
            at_most=1e6,
        ),
        Param(
            "max_stamp_ahead_s",
            60.0,
            "an input stamped more than this after the node clock "
            "is rejected alone and does not enter the stamp ordering (checked only while the "
            "node clock runs, i.e. not under use_sim_time before /clock)",
            at_least=1e-3,
            at_most=1e9,
        ),
        Param(
            "max_stamp_jump_s",
            1.0,
            "an input stamped more than this (plus the wall time "
            "since the previous input) after the newest one is handled but sets the stamp "
            'ordering only once the next input confirms it (docs/nodes.md "Stamp order")',
            at_least=1e-3,
            at_most=1e6,
        ),
        Param(
            "executor",
            DEFAULT_EXECUTOR,
            "rclpy executor that spins the node under ros2 run: "
            "events (rclpy.experimental.EventsExecutor, low dispatch overhead) or "
            "single_threaded (SingleThreadedExecutor) or waitset (single-threaded with a "
            "cached wait set, bounded backlog, lower per-message cost); read at start",
            choices=EXECUTORS,
        ),
    ]


def steady_clock():
    """Clock for the nodes' internal timers: they must run under use_sim_time without /clock."""
    from rclpy.clock import Clock, ClockType

    return Clock(clock_type=ClockType.STEADY_TIME)


class LocalizerNode(Node):
    """Base of StereoLocalizerNode and RangeLocalizerNode (not a node of its own)."""

    SENSOR_FRAME_PARAM = "camera_frame"  # subclass: the frame parameter of its sensor

    def __init__(self, node_name: str, params: Sequence[Param], **node_kwargs: Any) -> None:
        super().__init__(node_name, **node_kwargs)
        self.counters: Counter = Counter()
        self.point_map: PointMap | None = None
        self.last_input_ids: Sequence[int] = ()  # map ids of the last input (map markers)
        self._last_stamp_ns: int | None = None
        self._jump_ns: int | None = None  # forward jump waiting for confirmation
        self._jump_check_ns: int | None = None  # stamp being handled that would be a jump
        self._last_accept_wall_ns = time.monotonic_ns()
        self._last_sequence: dict[str, int] = {}
        self._param_list = list(params)
        self._last_report: dict[str, float] = {}
        self._guard = CallbackGuard(self.get_logger(), self.counters, self._report_crash)
        try:
            self.params = declare_params(self, params)
            self._setup_common()
            self.setup()
        except Exception:
            self.destroy_node()
            raise
        self.add_on_set_parameters_callback(self._validate_parameter_changes)
        self.add_post_set_parameters_callback(
            self._guard.wrap("parameter change", self._apply_parameter_changes)
        )

    # -- run-time parameter changes ---------------------------------------------------------------
    def _validate_parameter_changes(self, changes):
        """On-set callback: a refused set names the reason and changes nothing; a failure of the
        validation itself refuses the set (fail closed)."""
        try:
            return validate_changes(self._param_list, self.params, changes, self.check_params)
        except Exception as err:  # noqa: BLE001 - never let a parameter call reach the executor
            self._guard.failed("parameter validation", None, err)
            return SetParametersResult(
                successful=False,
                reason=short(
                    f"parameter change refused: validation failed: {type(err).__name__}: {err}"
                ),
            )

    def check_params(self, values: dict) -> str | None:
        """Subclass hook: reason text when the merged parameter ``values`` cannot be used."""
        from .estimator_factory import EstimatorSetupError, estimator_config

        try:
            estimator_config(values)
        except EstimatorSetupError as err:
            return str(err)
        return None

    def _apply_parameter_changes(self, changes) -> None:
        names = [c.name for c in changes if c.name in self.params]
        if not names:
            return
        for c in changes:
            if c.name in self.params:
                self.params[c.name] = (
                    list(c.value) if isinstance(self.params[c.name], list) else c.value
                )
        self.get_logger().info(
            "parameters changed: " + ", ".join(f"{n}={self.params[n]}" for n in names)
        )
        self.on_params_changed(names)

    def on_params_changed(self, names: Sequence[str]) -> None:
        """Subclass hook: dynamic parameters ``names`` changed (rebuild what uses them)."""

    # -- set-up ---------------------------------------------------------------------------------
    def setup(self) -> None:
        """Subclass hook: create inputs and the estimator (raise ParameterError when invalid)."""

    def _setup_common(self) -> None:
        depth = self.params["qos_depth"]
        self.certificate_pub = self.create_publisher(
            DiagnosticArray, "certificate", output_qos(depth)
        )
        self._certificates = CertificateMessages()  # certificates written as CDR bytes
        self.pose_pub = self.create_publisher(PoseWithCovarianceStamped, "pose", output_qos(depth))
        self.frames = FrameOutputs(self, self.params, self.SENSOR_FRAME_PARAM, depth)
        map_file = self.params["map_file"]
        if map_file:
            try:
                self.point_map = load_point_map_yaml(Path(map_file).expanduser())
                file_frame = map_file_frame_id(Path(map_file).expanduser())
            except AdapterError as err:
                raise ParameterError(f"parameter 'map_file': {err}") from err
            if len(self.point_map) == 0:
                raise ParameterError(f"parameter 'map_file': {map_file} has no points")
            if file_frame is not None and file_frame != self.params["map_frame"]:
                raise ParameterError(
                    f"parameter 'map_file': {map_file} is in frame '{file_frame}' but parameter "
                    f"'map_frame' is '{self.params['map_frame']}' (set map_frame to match)"
                )
            self.get_logger().info(f"map: {len(self.point_map)} points from {map_file}")
        else:
            self.create_subscription(
                PointCloud2,
                self.params["map_topic"],
                self.guarded("map", self._on_map_cloud),
                latched_map_qos(),
            )

    # -- map input ------------------------------------------------------------------------------
    def _on_map_cloud(self, msg: PointCloud2) -> None:
        """A new map replaces the current one only when it is valid: readable, in map_frame and
        with at least ``min_measurements`` points; otherwise the last good map stays in use
        (``rejected_map`` counted, WARN certificate naming what is kept)."""
        problem = None
        try:
            point_map = point_map_from_cloud(msg)
        except AdapterError as err:
            problem = f"map cloud rejected: {err}"
        else:
            if len(point_map) < self.params["min_measurements"]:
                problem = (
                    f"map cloud rejected: it has {len(point_map)} points, fewer than "
                    f"min_measurements {self.params['min_measurements']}"
                )
            elif msg.header.frame_id and msg.header.frame_id != self.params["map_frame"]:
                problem = (
                    f"map cloud rejected: frame '{msg.header.frame_id}' is not map_frame "
                    f"'{self.params['map_frame']}'"
                )
        if problem is not None:
            kept = (
                f"keeping the previous map ({len(self.point_map)} points)"
                if self.point_map is not None
                else "no map yet"
            )
            self.report_side_input("map", f"{problem}; {kept}", msg.header.stamp, "rejected_maps")
            return
        self.point_map = point_map
        self.get_logger().info(
            f"map: {len(point_map)} points from topic '{self.params['map_topic']}'"
        )
        self.on_map_changed()

    def on_map_changed(self) -> None:
        """Subclass hook: the map was replaced (rebuild the estimator)."""

    # -- input accounting -----------------------------------------------------------------------
    def count_queue_drops(self, topic: str, info) -> None:
        """Count messages lost before the callback (DDS queue overflow or transport loss) from
        gaps in the publication sequence numbers; assumes one publisher per topic."""
        sequence = info.get("publication_sequence_number") if isinstance(info, dict) else None
        if not sequence:
            return
        last = self._last_sequence.get(topic)
        if last is not None and sequence > last + 1:
            self.counters["dropped_queue"] += sequence - last - 1
        self._last_sequence[topic] = sequence

    # -- stamps ---------------------------------------------------------------------------------
    def stamp_went_backwards(self, stamp: Time) -> str | None:
        """Reason text when ``stamp`` must be rejected, else None. Rules (docs/nodes.md "Stamp
        order"): a stamp more than ``max_stamp_ahead_s`` after the running node clock is rejected
        alone; one older than the newest accepted stamp by more than ``stamp_reset_s`` restarts
        the ordering (counted as ``stamp_resets``) and is accepted; a smaller backwards step is
        rejected. A forward jump of more than ``max_stamp_jump_s`` (plus the wall time since the
        previous input) is handled but becomes the newest stamp only when the next input
        confirms it (is not older); an input between the confirmed stream and an unconfirmed
        jump drops the jump (``stamp_jumps_unconfirmed``), so one input stamped in the future
        cannot make the following correctly stamped inputs look old."""
        ns = stamp_to_ns(stamp)
        now_ns = self.get_clock().now().nanoseconds
        ahead_ns = int(self.params["max_stamp_ahead_s"] * 1e9)
        if now_ns > 0 and ns - now_ns > ahead_ns:
            self.counters["stamps_ahead"] += 1
            return (
                f"stamp {ns * 1e-9:.3f} s is {(ns - now_ns) * 1e-9:.3g} s ahead of the node "
                f"clock (max_stamp_ahead_s {self.params['max_stamp_ahead_s']:g})"
            )
        self._jump_check_ns = None
        if self._jump_ns is not None:
            if ns >= self._jump_ns:  # confirmed: the stream goes on from the jump
                self.counters["stamp_jumps"] += 1
                self._last_stamp_ns = self._jump_ns
            else:
                self.counters["stamp_jumps_unconfirmed"] += 1
                self.get_logger().warning(
                    f"an input stamped {(self._jump_ns - ns) * 1e-9:.3f} s after this one was not "
                    "confirmed by the next input: its stamp is ignored for the ordering",
                    throttle_duration_sec=1.0,
                )
            self._jump_ns = None
        last = self._last_stamp_ns
        if last is not None and ns < last:
            if last - ns > int(self.params["stamp_reset_s"] * 1e9):
                self.counters["stamp_resets"] += 1
                self.get_logger().warning(
                    f"stamp jumped back by {(last - ns) * 1e-9:.3f} s "
                    f"(> stamp_reset_s): stamp ordering restarted"
                )
                self._last_stamp_ns = None
                self.on_stamp_reset()
                return None
            self.counters["stamps_backwards"] += 1
            return (
                f"stamp went backwards by {(last - ns) * 1e-9:.6f} s "
                f"(older than the newest input handled)"
            )
        if last is not None:
            elapsed_ns = max(time.monotonic_ns() - self._last_accept_wall_ns, 0)
            if ns - last > int(self.params["max_stamp_jump_s"] * 1e9) + elapsed_ns:
                self._jump_check_ns = ns  # accept_stamp keeps it unconfirmed
        return None

    def on_stamp_reset(self) -> None:
        """Subclass hook: the stamp ordering restarted (drop state that spans stamps)."""

    def accept_stamp(self, stamp: Time) -> None:
        ns = stamp_to_ns(stamp)
        self._last_accept_wall_ns = time.monotonic_ns()
        if self._jump_check_ns is not None and ns == self._jump_check_ns:
            self._jump_ns, self._jump_check_ns = ns, None
            return
        self._last_stamp_ns = ns if self._last_stamp_ns is None else max(ns, self._last_stamp_ns)

    # -- outputs --------------------------------------------------------------------------------
    def publish_estimate(self, estimate: Estimate, stamp: Time) -> Estimate:
        """Publish the certificate (always: every estimate, its radius in the published frame),
        the pose of the base on ``estimate`` (``publish_estimate``), and on ``pose``,
        ``odometry``, tf and path only when it is trusted (frame_outputs.py
        ``FrameOutputs.pose_output``: untrusted ones with an inflated covariance on pose and
        odometry when ``publish_untrusted``), then the map markers."""
        estimate = self.frames.to_base(estimate)
        pose = pose_msg_from_estimate(estimate, stamp, self.params["map_frame"])
        output, robot_pose = self.frames.pose_output(estimate, pose)
        extra: dict[str, Any] = {"radius_frame": self.frames.base_frame, "pose_output": output}
        extra.update(sorted(self.counters.items()))
        diagnostic = self._certificates.serialized(  # CDR bytes (or, rarely, the message)
            estimate,
            stamp,
            name=self.get_fully_qualified_name(),
            hardware_id=self.params["map_frame"],
            extra=extra,
        )
        self.certificate_pub.publish(diagnostic)
        self.frames.publish_estimate_topic(pose)
        if robot_pose is not None:
            self.pose_pub.publish(robot_pose)
        self.frames.publish(estimate, robot_pose, stamp, self.point_map, self.last_input_ids)
        self._log(estimate)
        return estimate

    def reject(
        self,
        reason: str,
        stamp: Time,
        n_measurements: int = 0,
        status: Status = Status.INVALID_INPUT,
    ) -> Estimate:
        """Publish a WARN (bad input) or ERROR (``status='solver_error'``) certificate, no pose."""
        self.counters["rejected_inputs" if status == Status.INVALID_INPUT else "errors"] += 1
        return self.publish_estimate(  # reasons quote inputs: cut (guard.MAX_REASON_CHARS)
            Estimate(status=status, reason=short(reason), n_measurements=n_measurements), stamp
        )

    def _log(self, estimate: Estimate) -> None:
        log = self.get_logger()
        if estimate.status == Status.CERTIFIED:
            log.debug(f"certified ({estimate.method}, svr {estimate.svr:.3g})")
        else:  # repeats summarised with a count and the first example (log_summary.py)
            if not hasattr(self, "_log_summary"):
                self._log_summary = LogSummary()
            kind = "errors" if estimate.status == Status.SOLVER_ERROR else str(estimate.status)
            text = (
                f"no estimate: {estimate.reason}"
                if estimate.status == Status.SOLVER_ERROR
                else f"{estimate.status}: {estimate.reason}"
            )
            line = self._log_summary.emit(kind, text)
            # one call site per severity: rclpy refuses a call site that changes severity
            if line is not None and kind == "errors":
                log.error(line)
            elif line is not None:
                log.warning(line)

    # -- callback guard -------------------------------------------------------------------------
    #: callbacks whose every failure gets its own ERROR certificate (one certificate per input);
    #: failures of the others (map, camera info, odometry, timers, parameters) are reported on
    #: the certificate topic at most once per guard.REPORT_PERIOD_S each (all are counted)
    PER_INPUT_REPORTS = ("keypoints", "ranges")

    def guarded(self, what: str, callback: Callable[..., Any]) -> Callable[..., Any]:
        """``callback`` wrapped so that no exception escapes (guard.py): counted, logged
        (throttled) and reported as an ERROR certificate; the node goes on."""
        return self._guard.wrap(what, callback)

    def guarded_with_info(
        self, what: str, callback: Callable[[Any, Any], None]
    ) -> Callable[..., None]:
        """As :meth:`guarded` for callbacks that take ``(msg, message_info)``; works under both
        executors (executors.with_message_info)."""
        guarded = self._guard.wrap(what, callback)
        return with_message_info(lambda msg, info: guarded(msg, info))

    def guarded_timer(self, what: str, callback: Callable[[], None]) -> Callable[[], None]:
        return self._guard.wrap(what, callback)

    def _report_due(self, what: str) -> bool:
        now = time.monotonic()
        if now - self._last_report.get(what, -REPORT_PERIOD_S) < REPORT_PERIOD_S:
            return False
        self._last_report[what] = now
        return True

    def report_side_input(
        self, what: str, reason: str, stamp: Time | None = None, counter: str = ""
    ) -> None:
        """A rejected map / camera info / odometry message: counted (``counter``, default
        ``rejected_<what>``) and published as a WARN certificate (and logged) at most once per
        REPORT_PERIOD_S."""
        self.counters[counter or "rejected_" + what.replace(" ", "_")] += 1
        if not self._report_due("rejected " + what):
            return
        self.reject(short(reason), stamp if stamp is not None else self.get_clock().now().to_msg())

    def _report_crash(self, what: str, msg: Any, err: BaseException) -> Estimate | None:
        if what not in self.PER_INPUT_REPORTS and not self._report_due(what):
            return None
        header = getattr(msg, "header", None)
        stamp = getattr(header, "stamp", None)
        if not isinstance(stamp, Time):
            stamp = self.get_clock().now().to_msg()
        return self.reject(
            short(f"internal error handling {what}: {type(err).__name__}: {err}"),
            stamp,
            status=Status.SOLVER_ERROR,
        )
