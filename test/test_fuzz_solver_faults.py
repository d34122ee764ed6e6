"""Solver faults inside a running node: an exception, a non-optimal status and a time-out
(``max_solve_ms``) in the SDP are published as an ERROR certificate naming the reason, no pose, and
the node keeps serving (the next message is certified once the fault is gone).

The faults are injected into ``FastSdpSolver`` (the Clarabel fast path, sdp/fast.py) so that the
real error handling of the solver wrapper, the estimator and the node is exercised. The default
interior-point solver (sdp/ipm.py) is made to fail first (``_ipm_fails``), so every fault reaches
the Clarabel fallback as it would in the field.
"""

import time
from types import SimpleNamespace

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_fuzz_nodes import RSCENE, RangeUnderTest, StereoUnderTest, _values, assert_certified

from autotight_ros.kernels import sdp_post
from autotight_ros.linalg.svec import svec
from autotight_ros.sdp.certificate import Certifier
from autotight_ros.sdp.fast import FastSdpSolver
from autotight_ros.sdp.ipm import IpmSdp

NON_OPTIMAL = [
    "MaxIterations",
    "MaxTime",
    "PrimalInfeasible",
    "DualInfeasible",
    "NumericalError",
    "InsufficientProgress",
    "AlmostPrimalInfeasible",
]


def _fake_solution(solver: FastSdpSolver, status: str, value: float = 0.0):
    m = len(solver.constraints.mats)
    return SimpleNamespace(
        status=f"SolverStatus.{status}",
        x=np.full(m, value),
        z=np.full(len(svec(np.zeros((solver.n, solver.n)))), value),
        iterations=100,
    )


def _ipm_fails(monkeypatch):
    """The interior-point solver fails (the Python route reports non-convergence, the compiled
    route raises), so FastSdpSolver falls back to Clarabel on either route."""

    def compiled_fails(*args):
        raise ArithmeticError("ipm failed (test)")

    monkeypatch.setattr(IpmSdp, "solve", lambda self, Qn: (None, None, "ipm_max_iter", 100))
    monkeypatch.setattr(sdp_post, "solve_and_assemble", compiled_fails)


def _inject(monkeypatch, solve):
    """Every FastSdpSolver's Clarabel solver is replaced by one whose solve() is ``solve(self)``
    (after the interior-point solver failed)."""

    def fake_get_solver(self, b, time_limit_s):
        return SimpleNamespace(solve=lambda: solve(self, time_limit_s))

    _ipm_fails(monkeypatch)
    monkeypatch.setattr(FastSdpSolver, "_get_solver", fake_get_solver)


def _never_certify_locally(monkeypatch):
    """local_certify: the least-squares certificate refuses, so the SDP fallback must run."""
    real = Certifier.certify

    def refuse(self, Q, x_hat, bound=None, use_sdp=True, multipliers=None, **kw):
        cert = real(self, Q, x_hat, bound, use_sdp, multipliers, **kw)
        if multipliers is None:
            cert.certified, cert.reason = False, "refused by the test"
        return cert

    monkeypatch.setattr(Certifier, "certify", refuse)  # every route certifies through it
    # the fused Wahba step's own certificate is handed back, so the certifier decides
    from autotight_ros.estimators.wahba import _WahbaAdapter

    monkeypatch.setattr(_WahbaAdapter, "_step_certificate", lambda self, *args: None)


def _one_certificate(rec, stamp):
    certs = [c for c in rec.certificates if c.header.stamp == stamp]
    assert len(certs) == 1
    assert not [p for p in rec.poses if p.header.stamp == stamp]
    return certs[0].status[0], _values(certs[0])


@pytest.fixture(params=["sdp", "local_certify"])
def stereo(request, tmp_path):
    s = StereoUnderTest(tmp_path, strategy=request.param)
    s.strategy = request.param
    yield s
    s.h.close()


def _fault_then_recovery(stereo, monkeypatch, inject, needle):
    if stereo.strategy == "local_certify":
        _never_certify_locally(monkeypatch)
    inject()
    msg = stereo.good()
    stereo.feed(msg)
    status, values = _one_certificate(stereo.rec, msg.header.stamp)
    assert status.level == DiagnosticStatus.ERROR, status.message
    assert values["certified"] is False and values["status"] == "solver_error"
    assert needle in values["reason"], values["reason"]
    assert "internal error" not in values["reason"]
    monkeypatch.undo()
    stereo.assert_next_good_certified()


def test_solver_exception_is_an_error_and_the_node_keeps_serving(stereo, monkeypatch):
    def boom(self, limit):
        raise RuntimeError("clarabel exploded")

    _fault_then_recovery(
        stereo, monkeypatch, lambda: _inject(monkeypatch, boom), "clarabel exploded"
    )


@pytest.mark.parametrize("status", NON_OPTIMAL)
def test_non_optimal_status_is_an_error_naming_it(stereo, monkeypatch, status):
    _fault_then_recovery(
        stereo,
        monkeypatch,
        lambda: _inject(monkeypatch, lambda self, lim: _fake_solution(self, status)),
        status,
    )


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_non_finite_solution_is_an_error(stereo, monkeypatch, value):
    _fault_then_recovery(
        stereo,
        monkeypatch,
        lambda: _inject(monkeypatch, lambda self, lim: _fake_solution(self, "Solved", value)),
        "SDP solver status",
    )


def test_time_out_is_an_error_naming_the_budget(tmp_path, monkeypatch):
    """A solver that overruns ``max_solve_ms``: ERROR 'time budget', the next frame is served.
    The budget (150 ms) is far above a normal solve (~10 ms) and far below the injected one."""
    stereo = StereoUnderTest(tmp_path, strategy="sdp", max_solve_ms=150.0)
    try:
        real = FastSdpSolver._get_solver
        seen_limits = []

        def slow(self, b, time_limit_s):
            seen_limits.append(time_limit_s)
            solver = real(self, b, time_limit_s)
            return SimpleNamespace(solve=lambda: (time.sleep(0.3), solver.solve())[1])

        _ipm_fails(monkeypatch)
        monkeypatch.setattr(FastSdpSolver, "_get_solver", slow)
        msg = stereo.good()
        stereo.feed(msg)
        status, values = _one_certificate(stereo.rec, msg.header.stamp)
        assert status.level == DiagnosticStatus.ERROR and values["certified"] is False
        assert "time budget" in values["reason"] and "150" in values["reason"]
        # the remaining budget is handed to Clarabel as its own time limit
        assert seen_limits and all(0 < lim <= 0.15 for lim in seen_limits)
        monkeypatch.undo()
        stereo.assert_next_good_certified()
    finally:
        stereo.h.close()


def test_clarabel_time_limit_status_is_reported(tmp_path, monkeypatch):
    """Clarabel stops at its own time limit (status MaxTime): ERROR naming it."""
    stereo = StereoUnderTest(tmp_path, strategy="sdp", max_solve_ms=1000.0)
    try:
        _inject(monkeypatch, lambda self, lim: _fake_solution(self, "MaxTime"))
        msg = stereo.good()
        stereo.feed(msg)
        status, values = _one_certificate(stereo.rec, msg.header.stamp)
        assert status.level == DiagnosticStatus.ERROR and "MaxTime" in values["reason"]
        monkeypatch.undo()
        stereo.assert_next_good_certified()
    finally:
        stereo.h.close()


def test_unexpected_exception_type_is_contained_by_the_node(stereo, monkeypatch):
    """A bug-like exception (KeyError) escaping the estimator is caught by the callback guard:
    ERROR certificate naming it, node still serving."""
    from autotight_ros.estimators import wahba

    def broken(*args, **kwargs):
        raise KeyError("broken lookup")

    monkeypatch.setattr(wahba.WahbaEstimator, "estimate", broken)
    msg = stereo.good()
    stereo.feed(msg)
    status, values = _one_certificate(stereo.rec, msg.header.stamp)
    assert status.level == DiagnosticStatus.ERROR and "broken lookup" in values["reason"]
    monkeypatch.undo()
    stereo.assert_next_good_certified()


@settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(faults=st.lists(st.sampled_from(["ok", "raise", "status", "nan"]), min_size=1, max_size=6))
def test_range_node_survives_any_sequence_of_solver_faults(tmp_path_factory, faults):
    """Range node, SDP strategy: each window is certified exactly when its solve was healthy."""
    from _pytest.monkeypatch import MonkeyPatch

    rn = RangeUnderTest(tmp_path_factory.mktemp("rf"), strategy="sdp")
    mp = MonkeyPatch()
    try:
        for fault in faults:
            mp.undo()
            if fault == "raise":
                _inject(mp, lambda self, lim: (_ for _ in ()).throw(RuntimeError("solver died")))
            elif fault == "status":
                _inject(mp, lambda self, lim: _fake_solution(self, "NumericalError"))
            elif fault == "nan":
                _inject(mp, lambda self, lim: _fake_solution(self, "Solved", np.nan))
            rn.rec.clear()
            stamp = rn.window()
            certs = [c for c in rn.rec.certificates if c.header.stamp == stamp]
            assert len(certs) == 1
            level, values = certs[0].status[0].level, _values(certs[0])
            if fault == "ok":
                assert level == DiagnosticStatus.OK, values["reason"]
                assert_certified(rn.rec, stamp, RSCENE.position)
            else:
                assert level == DiagnosticStatus.ERROR and values["certified"] is False
                assert values["reason"] and not rn.rec.poses
        mp.undo()
        rn.assert_next_good_certified()
    finally:
        mp.undo()
        rn.h.close()
