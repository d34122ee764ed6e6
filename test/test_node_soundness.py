"""Smoke test of the node pass of the soundness campaign (``bags.node_soundness``; the
full pass is part of ``make soundness``): a handful of problems as real messages through the
in-process nodes, judged by the independent oracle. A planted mirror (exactly coplanar anchors)
is not certified through the node; with the certifier and the mirror test broken by fault
injection the same messages give certificates that the judge counts as false."""

import pytest
from judge_faults import break_the_judge

from autotight_ros.bags import node_soundness
from autotight_ros.validation.soundness import add_node_results, markdown_table, summarize

# Wahba general (0, 2), range mirror h=0 (1, 3), Wahba planted local minimum (10),
# range general (25), three ranges (29), range planted local minimum (31)
INDICES = [0, 1, 2, 3, 10, 25, 29, 31]


@pytest.fixture(scope="module")
def results():
    return node_soundness.run_nodes(INDICES, seed=0)


def test_node_pass_counts_make_sense(results):
    assert [r["index"] for r in results] == INDICES
    summary = add_node_results(summarize([]) | {"counts": {}}, results, 1.0)
    assert summary["node_problems"] == len(INDICES)
    assert summary["node_decisions"] == 2 * len(INDICES)
    assert summary["node_false_certificates"] == 0, summary["node_counts"]
    by = {r["index"]: r["outcomes"] for r in results}
    for i in (0, 2, 25):  # non-degenerate: certified through the node, both strategies
        assert by[i]["fallback"]["certified"] and by[i]["sdp"]["certified"], by[i]
    for i in (1, 3):  # mirror through coplanar anchors: never certified
        for o in by[i].values():
            assert not o["certified"] and o["status"] == "not_certified", o
    assert "mirror ambiguity" in by[1]["fallback"]["reason"]
    assert not any(o["certified"] for o in by[29].values())  # three ranges: two fixes
    assert "node/range/near_coplanar_h0mm/fallback" in summary["node_counts"]
    assert "node/range/near_coplanar_h0mm/fallback" in markdown_table(summary)


def test_node_pass_detects_a_broken_certifier(monkeypatch):
    """Fault injection in the node's estimator: gap and radius forced to 0 and the mirror test
    off; the node then certifies one of the two mirror positions and the judge counts it false."""
    import autotight_ros.estimators.ambiguity as ambiguity

    # the one judge (sdp/judge.py) reports a zero gap and a zero radius
    break_the_judge(monkeypatch)
    monkeypatch.setattr(ambiguity, "range_mirror", lambda *args, **kwargs: None)
    out = node_soundness.run_nodes([1, 3], seed=0)
    fallback = [r["outcomes"]["fallback"] for r in out]
    assert all(o["certified"] for o in fallback)
    assert all(o["false"] and o["outside"] for o in fallback)


def test_node_indices_are_a_seeded_subset():
    a = node_soundness.node_indices(1000, 50, seed=3)
    assert a == node_soundness.node_indices(1000, 50, seed=3) and len(set(a)) == 50
    assert a != node_soundness.node_indices(1000, 50, seed=4)
    assert all(0 <= i < 1000 for i in a) and a == sorted(a)


def test_cli_reuses_an_earlier_estimator_run(tmp_path):
    """``--reuse-details`` rebuilds the same estimator counts from an earlier run's details and
    refuses a details file of another size."""
    import json

    from autotight_ros.bags import soundness_cli as cli

    first, details = tmp_path / "a.json", tmp_path / "a.jsonl"
    assert (
        cli.main(
            [
                "--n",
                "4",
                "--node-n",
                "0",
                "--workers",
                "1",
                "--out",
                str(first),
                "--details",
                str(details),
            ]
        )
        == 0
    )
    second = tmp_path / "b.json"
    assert (
        cli.main(
            [
                "--n",
                "4",
                "--node-n",
                "0",
                "--out",
                str(second),
                "--reuse-details",
                str(details),
                "--reuse-summary",
                str(first),
            ]
        )
        == 0
    )
    a, b = json.loads(first.read_text()), json.loads(second.read_text())
    assert a["counts"] == b["counts"] and b["wall_s"] == a["wall_s"]
    with pytest.raises(SystemExit):
        cli.main(
            ["--n", "5", "--node-n", "0", "--out", str(second), "--reuse-details", str(details)]
        )
