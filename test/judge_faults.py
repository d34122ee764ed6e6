"""Fault injection of the one judge (sdp/judge.py) for the soundness checkers' own tests: a
certifier that reports a zero gap and a zero radius certifies local minima, which an independent
checker must count as false (so its zero false certificates are not vacuous)."""

from __future__ import annotations


def break_the_judge(monkeypatch) -> None:
    """Make ``sdp.judge`` report a zero gap (certified whenever the residual test passes and the
    bound is not inconsistent) and a zero lifted radius, for the rest of the test."""
    import autotight_ros.sdp.judge as judge

    real = judge.judgement

    def zero_gap(cost_n, min_eig, rho, eps, roundoff, B, Hn, scale_h, cr, q_scale, thr):
        lower, _, inconsistent, _, cost_up, allowance = real(
            cost_n, min_eig, rho, eps, roundoff, B, Hn, scale_h, cr, q_scale, thr
        )
        certified = bool(eps <= thr.eps_max and not inconsistent)
        return lower, 0.0, inconsistent, certified, cost_up, allowance

    monkeypatch.setattr(judge, "judgement", zero_gap)
    monkeypatch.setattr(judge.Judge, "lifted_radius", lambda *args, **kwargs: 0.0)
