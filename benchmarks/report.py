"""Markdown summary of ``latest.json`` (tables per case and the speed goals)."""

from __future__ import annotations

from .cases import is_missing
from .config import RANGE_HEADLINE_ANCHORS, WAHBA_LANDMARKS
from .overload import GOAL_P99_MS as OVERLOAD_P99_MS
from .overload import OVERLOAD_FACTOR

CERTIFIED = ("ours_local_certify", "ours_sdp")
NODE_GOAL_HZ = 1000.0  # certified poses/s of one stereo node

SCALING_MAX_RATIO = 2.0
ROBUST_GOAL_MS = 1.0  # robust certified range fix p50 at 8 anchors


def _p50(entry) -> float | None:
    return None if entry is None or is_missing(entry) else entry.get("p50")


def _fmt(x, digits: int = 3) -> str:
    return "—" if x is None else f"{x:.{digits}f}"


def _ratio(a, b):
    return a / b if a and b else None


def evaluate_goals(results: dict) -> list[dict]:
    """One row per speed goal (ratios against the peers, scaling, node): measured ratio,
    threshold, met. ``cvxpy_rebuild`` is the faster of its two measured forms."""
    rows = []
    wl = results.get("wahba_latency_ms", {})
    scaling = results.get("wahba_scaling_ms", {})
    ro = results.get("ro_latency_ms", {})

    def row(goal, ratio, threshold, met_if_le, note=""):
        if ratio is None:
            rows.append(
                {
                    "goal": goal,
                    "ratio": None,
                    "threshold": threshold,
                    "met": None,
                    "note": note or "not measured (component missing)",
                }
            )
        else:
            met = ratio <= threshold if met_if_le else ratio >= threshold
            rows.append(
                {"goal": goal, "ratio": ratio, "threshold": threshold, "met": met, "note": note}
            )

    local, sdp = _p50(wl.get("ours_local_certify")), _p50(wl.get("ours_sdp"))
    gtsam, rebuild = _p50(wl.get("gtsam_lm")), _p50(wl.get("cvxpy_rebuild"))
    row(
        f"ours_local_certify p50 <= 0.5 x gtsam_lm p50, {WAHBA_LANDMARKS} landmarks "
        "(ratio ours/gtsam)",
        _ratio(local, gtsam),
        0.5,
        True,
    )
    per_n = {
        n: _ratio(_p50(e.get("ours_local_certify")), _p50(e.get("gtsam_lm")))
        for n, e in scaling.items()
        if isinstance(e, dict) and not is_missing(e)
    }
    per_n = {n: r for n, r in per_n.items() if r is not None}
    worst = max(per_n, key=per_n.get) if per_n else None
    row(
        "ours_local_certify p50 <= gtsam_lm p50 at every N of the scaling table (worst ratio)",
        per_n.get(worst),
        1.0,
        True,
        f"worst at N={worst}" if worst else "",
    )
    form = wl.get("cvxpy_rebuild", {}).get("form", "")
    row(
        f"ours_local_certify >= 50x faster than cvxpy_rebuild ({form}; ratio rebuild/ours)",
        _ratio(rebuild, local),
        50.0,
        False,
    )
    row(
        f"ours_sdp >= 20x faster than cvxpy_rebuild ({form}; ratio rebuild/ours)",
        _ratio(rebuild, sdp),
        20.0,
        False,
    )
    for ours in CERTIFIED:
        big, small = scaling.get("500", {}).get(ours), scaling.get("10", {}).get(ours)
        row(
            f"{ours} p50(500 landmarks) <= 2x p50(10) (ratio)",
            _ratio(_p50(big), _p50(small)),
            SCALING_MAX_RATIO,
            True,
        )
    ro_form = ro.get("least_squares", {}).get("form", "")
    row(
        f"ours_local_certify range-only p50 <= 0.5 x least_squares p50 ({ro_form}; "
        f"{RANGE_HEADLINE_ANCHORS} anchors, ratio)",
        _ratio(_p50(ro.get("ours_local_certify")), _p50(ro.get("least_squares"))),
        0.5,
        True,
    )
    rr = results.get("ro_robust_latency_ms", {})
    rob = None if is_missing(rr) else _p50(rr.get("ours_robust_nlos_1_2"))
    row(
        f"robust range fix p50 <= {ROBUST_GOAL_MS:g} ms, {RANGE_HEADLINE_ANCHORS} anchors, 1-2 "
        f"NLOS ranges (measured p50 / {ROBUST_GOAL_MS:g} ms)",
        rob / ROBUST_GOAL_MS if rob else None,
        1.0,
        True,
    )
    hz = results.get("node_throughput_hz")
    row(
        f"node throughput >= {NODE_GOAL_HZ:g} certified poses/s (measured Hz / {NODE_GOAL_HZ:g})",
        hz / NODE_GOAL_HZ if isinstance(hz, (int, float)) else None,
        1.0,
        False,
    )
    ov = results.get("node_overload", {})
    p99 = ov.get("p99") if isinstance(ov, dict) and not is_missing(ov) else None
    row(
        f"node p99 latency under {OVERLOAD_FACTOR:g}x overload <= {OVERLOAD_P99_MS:g} ms "
        f"(measured p99 / {OVERLOAD_P99_MS:g} ms)",
        p99 / OVERLOAD_P99_MS if p99 else None,
        1.0,
        True,
    )
    det = results.get("detector_latency_ms", {})
    det_p50 = _p50(det.get("mono8")) if isinstance(det, dict) and not is_missing(det) else None
    goal_ms = det.get("goal_p50_ms", 4.0) if isinstance(det, dict) else 4.0
    row(
        f"stereo_tag_detector mono8 1280x720 p50 <= {goal_ms:g} ms (measured p50 / {goal_ms:g} ms)",
        det_p50 / goal_ms if det_p50 else None,
        1.0,
        True,
    )
    return rows


def _pct(frac) -> str:
    return "—" if frac is None else f"{100 * frac:.0f} %"


def _solver_table(entries: dict, first: str = "solver", trusted: bool = False) -> list[str]:
    """Rows p50 / p95 / error / certified (/ trusted) / failed of each entry."""
    extra = " trusted |" if trusted else ""
    lines = [
        f"| {first} | p50 [ms] | p95 [ms] | median pos. error [m] | certified |{extra} failed |",
        "|---|---|---|---|---|---|" + ("---|" if trusted else ""),
    ]
    for name, e in entries.items():
        if is_missing(e):
            lines.append(
                f"| {name} | missing: {e['missing']} | | | |" + (" |" if trusted else "") + " |"
            )
            continue
        tr = f" {_pct(e.get('trusted_frac'))} |" if trusted else ""
        lines.append(
            f"| {name} | {_fmt(e['p50'])} | {_fmt(e['p95'])} | {_fmt(e.get('err_pos_m'), 4)} | "
            f"{_pct(e.get('certified_frac'))} |{tr} {e.get('n_failed', 0)} |"
        )
    return lines


def markdown(results: dict) -> str:
    m = results.get("machine", {})
    rs = m.get("run_settings", {})
    out = [
        f"# Benchmark results ({rs.get('mode', '?')} run)",
        "",
        f"Machine: {m.get('cpu_model')}, {m.get('cores')} cores, load {m.get('load_average_1_5_15min')}, "
        f"Python {m.get('python')}, commit {m.get('git_commit')}, {m.get('date_utc')}.",
        "Libraries: " + ", ".join(f"{k} {v}" for k, v in m.get("libraries", {}).items()) + ".",
        "",
        f"## Wahba per pose ({WAHBA_LANDMARKS} landmarks, stereo noise of paper 001 table II, 3 m)",
        "",
    ]
    out += _solver_table(results.get("wahba_latency_ms", {}))
    out += ["", "## Scaling in landmarks: p50 [ms]", ""]
    scaling = results.get("wahba_scaling_ms", {})
    sizes = list(scaling)
    solvers = list(next(iter(scaling.values()), {}))
    out.append("| solver | " + " | ".join(f"N={n}" for n in sizes) + " |")
    out.append("|---|" + "---|" * len(sizes))
    for s in solvers:
        cells = [
            "missing" if is_missing(scaling[n][s]) else _fmt(scaling[n][s]["p50"]) for n in sizes
        ]
        out.append(f"| {s} | " + " | ".join(cells) + " |")
    out += ["", "## Range-only per position: p50 / p95 [ms], median pos. error [m]", ""]
    ro = results.get("ro_latency_ms", {})
    counts = next((list(e["by_anchors"]) for e in ro.values() if not is_missing(e)), [])
    out.append("| solver | " + " | ".join(f"{n} anchors" for n in counts) + " |")
    out.append("|---|" + "---|" * len(counts))
    for s, e in ro.items():
        if is_missing(e):
            out.append(f"| {s} | missing: {e['missing']} |" + " |" * max(len(counts) - 1, 0))
            continue
        cells = []
        for n in counts:
            c = e["by_anchors"][n]
            cells.append(
                "missing"
                if is_missing(c)
                else f"{_fmt(c['p50'])} / {_fmt(c['p95'])}, {_fmt(c.get('err_pos_m'), 4)}"
            )
        out.append(f"| {s} | " + " | ".join(cells) + " |")
    rr = results.get("ro_robust_latency_ms", {})
    if rr:
        out += [
            "",
            "## Range-only robust fix per window (8 anchors; clean windows and 1-2 NLOS ranges "
            "of +0.5..2 m; `RangeLocalizer`, `RobustRangeLocalizer`, declared tag height)",
            "",
        ]
        if is_missing(rr):
            out.append(f"missing: {rr['missing']}")
        else:
            out += _solver_table(rr, "case", trusted=True)
    out += ["", "## Learning: seconds per shipped template", ""]
    ls = results.get("learning_s", {})
    if is_missing(ls):
        out.append(f"missing: {ls['missing']}")
    else:
        out += ["| template | seconds |", "|---|---|"]
        out += [
            f"| {k} | {'missing: ' + v['missing'] if is_missing(v) else _fmt(v, 2)} |"
            for k, v in ls.items()
        ]
    out += ["", "## Node (stereo_localizer, in-process, 20 landmarks)", ""]
    hz, lat = results.get("node_throughput_hz"), results.get("node_latency_ms", {})
    out.append(
        "missing: " + hz["missing"]
        if is_missing(hz)
        else f"Sustained throughput: {hz:.1f} poses/s."
    )
    if not is_missing(lat):
        out.append(
            f"End-to-end latency publish -> certificate: p50 {lat['p50']:.3f} ms, p95 {lat['p95']:.3f} ms"
            f" (executor {lat.get('executor', '?')})."
        )
    ov = results.get("node_overload", {})
    if is_missing(ov):
        out.append(f"Overload: missing: {ov['missing']}")
    elif ov:
        out.append(
            f"Overload ({ov['factor']:g}x the solve rate, {ov['publish_hz_achieved']} Hz "
            f"published for {ov['seconds']:g} s, executor {ov['executor']}): input stamp -> "
            f"certificate p50 {ov['p50']} ms, p95 {ov['p95']} ms, p99 {ov['p99']} ms; "
            f"{ov['certificates']} answered ({ov['certified']} certified), dropped "
            f"{ov['dropped_overload']} parked + {ov['dropped_queue']} in the DDS queue."
        )
    det = results.get("detector_latency_ms", {})
    out += [
        "",
        f"## stereo_tag_detector per stereo pair ({det.get('resolution', '?')}, "
        "12 AprilTags 36h11, corners)",
        "",
    ]
    if is_missing(det):
        out.append("missing: " + det["missing"])
    else:
        out += ["| encoding | p50 [ms] | p95 [ms] | keypoints |", "|---|---|---|---|"]
        out += [
            f"| {k} | {_fmt(det[k]['p50'])} | {_fmt(det[k]['p95'])} | {det[k]['keypoints']} |"
            for k in ("mono8", "bgr8")
            if k in det
        ]
        side = det.get("side_by_side", {})
        if side:
            out += [
                "",
                "Side by side (interleaved pair by pair, camera moving ~1 px per pair, mono8; "
                "opencv_plain: the detector before the tracker):",
                "",
                "| search | p50 [ms] | p95 [ms] | corners found | false ids | "
                "corner error median / max [px] |",
                "|---|---|---|---|---|---|",
            ]
            out += [
                f"| {k} | {_fmt(e['p50'])} | {_fmt(e['p95'])} | {e['keypoints_found']}/"
                f"{e['keypoints_expected']} | {e['false_ids']} | "
                f"{_fmt(e['corner_error_px_median'])} / {_fmt(e['corner_error_px_max'])} |"
                for k, e in side.items()
            ]
    cold = results.get("cold_start", {})
    if cold and not is_missing(cold):
        out += [
            "",
            "## Cold start (first certified pose of a new process, 20 landmarks)",
            "",
            "| scenario | backend | import [s] | first pose [ms] | second pose [ms] | "
            "warm-up [s] | first pose after warm-up [ms] |",
            "|---|---|---|---|---|---|---|",
        ]
        out += [
            f"| {k} | {c['backend']} | {c['import_s']:.2f} | {c['first_pose_ms']:.1f} | "
            f"{c['second_pose_ms']:.3f} | {c['warm_up_s']:.2f} | {c['after_warm_up_ms']:.3f} |"
            for k, c in cold.items()
        ]
    elif is_missing(cold):
        out += ["", f"Cold start: missing: {cold['missing']}"]
    out += ["", "## Goals", "", "| goal | measured | threshold | met |", "|---|---|---|---|"]
    for g in evaluate_goals(results):
        met = "—" if g["met"] is None else ("yes" if g["met"] else "**no**")
        out.append(
            f"| {g['goal']} | {_fmt(g['ratio'], 2)} | {g['threshold']:g} | {met}"
            + (f" ({g['note']})" if g["note"] else "")
            + " |"
        )
    return "\n".join(out) + "\n"
