"""Certificate soundness on a few hundred adversarial problems (the 10,000-problem run is
``make soundness``, ``autotight_ros.validation.soundness``): no certified estimate may cost more than the independent oracle's optimum
(``validation.global_optimum``, no code shared with the estimators) beyond the certificate's
tolerance, and no oracle minimum at least as good may lie outside the published radius; this
also checks the radius empirically. Every family and strategy of the tool runs."""

import pytest
from judge_faults import break_the_judge

from autotight_ros.validation import soundness

N_PROBLEMS = 192  # 96 Wahba (16 per family) + 96 range-only (6 per family)


@pytest.fixture(scope="module")
def tool():
    return soundness


@pytest.fixture(scope="module")
def summary(tool):
    summary, _ = tool.run(N_PROBLEMS, seed=2024, workers=1, checker=tool.Checker())
    return summary


def test_no_false_certificates(summary):
    assert summary["n_problems"] == N_PROBLEMS
    assert summary["n_decisions"] == 3 * N_PROBLEMS
    assert summary["false_certificates"] == 0, summary["counts"]


def test_non_degenerate_problems_are_certified(summary):
    assert summary["non_degenerate_problems"] > 20
    assert summary["non_degenerate_rate"] >= 0.95


def test_the_run_exercises_both_outcomes(summary):
    """Meaningful only if local minima were met and rejected and optima certified."""
    c = summary["counts"]
    assert c["wahba/planted_local_minimum/local"].get("rejected", 0) > 0
    assert c["wahba/planted_local_minimum/fallback"].get("certified", 0) > 0
    assert c["range/near_coplanar_h0mm/fallback"].get("certified", 0) == 0
    assert c["range/three_ranges/fallback"].get("certified", 0) == 0
    assert c["range/general/fallback"].get("certified", 0) > 0


def test_checker_detects_a_broken_certifier(tool, monkeypatch):
    """Fault injection: a certifier reporting a zero gap and a zero radius certifies local
    minima; the checker must count those as false (so a zero above is not vacuous)."""
    break_the_judge(monkeypatch)
    checker = tool.Checker()
    false = 0
    for index in range(10, 60, 12):  # Wahba planted local minima (family 5)
        inst, lifting = tool.make_instance(7, index)
        assert inst.family == "planted_local_minimum"
        false += checker.check(inst, lifting)["outcomes"]["local"]["false"]
    assert false > 0


def test_readme_table_between_markers(tool, tmp_path, summary):
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\n{tool.README_BEGIN}\nold\n{tool.README_END}\n\nrest\n")
    tool.write_readme(readme, dict(summary, wall_s=1.0, workers=1, command="t"))
    text = readme.read_text()
    assert "old" not in text and "rest" in text and "false certificates" in text
    assert text.count(tool.README_BEGIN) == 1
