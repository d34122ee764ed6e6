"""Certificate soundness on a few hundred random problems (the 10,000-problem run is
``tools/soundness_at_scale.py``, a CLI of
``autotight_ros.validation.soundness``): no certified Wahba or range-only estimate may cost more than the
best solution found by anything (SDP, fallback, Gauss-Newton from many starts) beyond the
certificate's own tolerance, also when the local solver starts in a deliberately bad place."""
import pytest

from autotight_ros.sim.soundness_cases import make_case
from autotight_ros.validation import soundness

N_PROBLEMS = 240   # 120 Wahba + 120 range-only, every case kind several times


@pytest.fixture(scope="module")
def summary():
    summary, _ = soundness.run(N_PROBLEMS, seed=2024, workers=1, checker=soundness.Checker())
    return summary


def test_no_false_certificates(summary):
    assert summary["n_problems"] == N_PROBLEMS
    assert summary["false_certificates"] == 0, summary["counts"]
    for key, counts in summary["counts"].items():
        assert counts.get("false_certificates", 0) == 0, key


def test_the_run_exercises_both_outcomes(summary):
    """The check is only meaningful if genuine local minima were met and rejected, and global
    optima certified: every problem family has certified and (for the local path) rejected runs."""
    counts = summary["counts"]
    for problem in ("wahba", "range"):
        assert counts[f"{problem}/local"].get("certified", 0) > 0
        rejected = counts[f"{problem}/local"].get("rejected", 0)
        optimal = counts[f"{problem}/local"].get("rejected_although_optimal", 0)
        assert rejected - optimal > 0, f"{problem}: no local minimum was reached"
        assert counts[f"{problem}/fallback"].get("certified", 0) > 0
    assert summary["kinds"]["wahba/local_minimum"] > 0 and summary["kinds"]["range/local_minimum"] > 0


def test_checker_detects_a_broken_certifier(monkeypatch):
    """Fault injection: a certifier that reports a zero duality gap certifies local minima; the
    checker must count those as false certificates (so a zero above is not vacuous)."""
    import autotight_ros.sdp.certificate as certificate

    monkeypatch.setattr(certificate, "rdg", lambda *args, **kwargs: 0.0)
    checker = soundness.Checker()
    false = 0
    for index in (0, 2, 12, 24, 1, 11, 21):   # Wahba and range local-minimum cases first
        case, rng = make_case(7, index)
        if case.kind != "local_minimum":
            continue
        result = checker.check(case, rng)
        false += result["outcomes"]["local"]["false"]
    assert false > 0
