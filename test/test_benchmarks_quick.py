"""Benchmark suite: structure of latest.json and correctness of the peer solvers.

No timing assertions: timings are the suite's output, not its contract.
"""

import json
import math

import numpy as np
import pytest

from autotight_ros.geometry.stereo import project
from autotight_ros.problems.wahba import PAPER_TABLE_II_CAMERA as CAM
from autotight_ros.problems.wahba import simulate_stereo
from benchmarks.cases import measure_solver, pose_error
from benchmarks.config import RANGE_ANCHORS, SuiteConfig
from benchmarks.instances import StereoInstance, range_instances, stereo_instances
from benchmarks.peers_range import RANGE_FASTEST_OF, RANGE_PEERS
from benchmarks.peers_wahba import FASTEST_OF, PEERS, Unavailable
from benchmarks.run import RESULT_KEYS, broken_entries, run_suite
from benchmarks.timing import TimingPlan, time_solver


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    results, problems = run_suite(SuiteConfig.tiny(), out, log=lambda _msg: None)
    return out, results, problems


def _entries(section: dict):
    return [(k, v) for k, v in section.items() if "missing" not in v]


def test_tiny_run_writes_exactly_the_issue_keys(tiny_run):
    out, results, problems = tiny_run
    assert problems == []
    data = json.loads((out / "latest.json").read_text())
    assert tuple(data) == RESULT_KEYS
    assert set(data["wahba_latency_ms"]) >= set(PEERS) | {"ours_local_certify", "ours_sdp"}
    assert set(data["wahba_scaling_ms"]) == {"5", "20"}
    assert set(data["ro_latency_ms"]) >= set(RANGE_PEERS) | set(RANGE_FASTEST_OF)
    assert "p50" in data["ro_robust_latency_ms"]["ours_robust_nlos_1_2"]
    ls = data["ro_latency_ms"]["least_squares"]  # the faster scipy form
    assert ls["form"] in RANGE_FASTEST_OF["least_squares"]
    assert ls["p50"] == data["ro_latency_ms"][ls["form"]]["p50"]
    machine = data["machine"]
    assert machine["cores"] >= 1 and machine["cpu_model"] and "numpy" in machine["libraries"]
    md = (out / "latest.md").read_text()
    assert "| solver | p50 [ms]" in md and "## Goals" in md
    cold = data["cold_start"]
    assert cold["cached"]["first_certified"] and cold["cached"]["backend"] == "numba"
    assert "numpy" not in cold  # one implementation: no numpy backend to time
    assert 0 < cold["cached"]["second_pose_ms"] < cold["cached"]["first_pose_ms"]


def test_every_reported_number_is_finite(tiny_run):
    _, results, _ = tiny_run
    sections = [
        results["wahba_latency_ms"],
        results["ro_latency_ms"],
        *results["wahba_scaling_ms"].values(),
    ]
    measured = [e for s in sections for _, e in _entries(s)]
    assert measured, "no solver was measured at all"
    for e in measured:
        for key in ("p50", "p95", "err_pos_m"):
            assert math.isfinite(e[key]), e
        assert 0 < e["p50"] <= e["p95"]
    # the installed peers (cvxpy, gtsam, opencv) must really run, not be reported missing
    for name in ("cvxpy_rebuild", "cvxpy_param", "gtsam_lm", "gtsam_stereo_lm", "opencv_sqpnp"):
        assert "missing" not in results["wahba_latency_ms"][name], results["wahba_latency_ms"][name]
    # each fair CVXPY peer is the faster of its two measured forms
    wl = results["wahba_latency_ms"]
    for peer, forms in FASTEST_OF.items():
        assert wl[peer]["form"] in forms
        assert wl[peer]["p50"] == min(wl[f]["p50"] for f in forms)
    for e in _entries(results["ro_latency_ms"]):
        assert set(e[1]["by_anchors"]) == {str(n) for n in RANGE_ANCHORS}
    node = results["node_throughput_hz"]
    assert isinstance(node, float) and math.isfinite(node) and node > 0, node
    from autotight_ros.nodes.executors import DEFAULT_EXECUTOR

    assert results["node_latency_ms"]["executor"] == DEFAULT_EXECUTOR  # the node as shipped
    ov = results["node_overload"]  # 10x overload, separate publisher process
    assert "missing" not in ov, ov
    assert ov["factor"] == 10.0 and ov["executor"] == DEFAULT_EXECUTOR
    assert 0 < ov["p50"] <= ov["p95"] <= ov["p99"] <= ov["max"], ov
    assert ov["published"] > ov["certificates"] > 0 and ov["n_samples"] > 0, ov
    assert ov["answered_stamps_increase"], ov  # newest wins: answers never go back in time
    assert ov["dropped_overload"] + ov["dropped_queue"] > 0, ov  # 10x: most inputs dropped
    for name in ("ours_local_certify", "ours_sdp"):
        assert "missing" not in results["wahba_latency_ms"][name]
        assert "missing" not in results["ro_latency_ms"][name]


def test_robust_range_rows_in_the_report():
    """The robust fix beside the plain one (8 anchors, clean and 1-2 NLOS windows): every row
    measured, finite, accurate on clean windows, and written into latest.md with its goal."""
    from benchmarks.range_robust import SUITE_CASES, suite_case
    from benchmarks.report import markdown

    res = suite_case(SuiteConfig.tiny(), log=lambda _msg: None)
    names = {n for rows in SUITE_CASES.values() for n in rows}
    assert set(res) == names
    for name, e in res.items():
        assert "missing" not in e, (name, e)
        assert 0 < e["p50"] <= e["p95"] and math.isfinite(e["err_pos_m"]), (name, e)
        assert 0.0 <= e["trusted_frac"] <= e["certified_frac"] <= 1.0, (name, e)
        assert e["n_anchors"] == 8
    assert res["ours_robust_clean"]["err_pos_m"] < 0.3
    gone = {"missing": "not run here"}
    md = markdown(
        {"ro_robust_latency_ms": res, "node_throughput_hz": gone, "node_latency_ms": gone}
    )
    for name in names:
        assert f"| {name} | " in md
    assert "robust range fix p50 <= 1 ms" in md


def test_peers_recover_the_pose_at_low_noise():
    rng = np.random.default_rng(3)
    insts = []
    for _ in range(3):
        pose, meas = simulate_stereo(rng, noise=0.01, n_landmarks=20)
        insts.append(
            StereoInstance(camera=CAM, pose_gt=pose, pixels=project(CAM, meas.points), meas=meas)
        )
    for name, factory in PEERS.items():
        solve = factory()  # every peer's library is pinned in requirements.txt: Unavailable fails
        for inst in insts:
            pose = solve(inst)
            assert pose_error(pose, inst) < 0.02, name
            assert np.linalg.norm(pose.C - inst.pose_gt.C) < 0.02, name


def test_range_peers_recover_the_position_without_noise():
    insts = range_instances(seed=1, n_instances=3, n_anchors=8, sigma=0.0)
    for name, factory in RANGE_PEERS.items():
        solve = factory()
        for inst in insts:
            assert np.linalg.norm(solve(inst) - inst.position_gt) < 1e-6, name


def test_failing_and_unavailable_solvers_are_recorded_not_raised():
    insts = stereo_instances(seed=0, n_instances=2, n_landmarks=5)
    plan = TimingPlan(warmup=0, repeats=2, min_repeats=2)

    def broken(_inst):
        raise ValueError("boom")

    def unavailable():
        raise Unavailable("library not installed")

    res = time_solver(broken, insts, plan)
    assert res.outputs == [None, None] and "boom" in res.errors[0]
    entry = measure_solver(lambda: broken, insts, plan, pose_error)
    assert entry["missing"].startswith("failed on every instance")
    assert broken_entries({"wahba_latency_ms": {"x": entry}})  # counts as a broken suite
    assert measure_solver(unavailable, insts, plan, pose_error) == {
        "missing": "library not installed"
    }
    assert broken_entries({"wahba_latency_ms": {"y": {"missing": "library not installed"}}}) == []
    # our own entries are never merely "missing"
    assert broken_entries({"wahba_latency_ms": {"ours_sdp": {"missing": "ImportError"}}})
    assert broken_entries({"node_throughput_hz": {"missing": "node benchmark not importable"}})
