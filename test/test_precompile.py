"""``estimators.precompile``: the compile profile (``--profile``) attributes numba compile CPU to
the kernel that compiled, a caller's own share excluding its callees; unknown groups and
``--opt 0`` are refused."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from autotight_ros.estimators import precompile


def test_profile_splits_a_callers_compile_from_its_callees():
    @numba.njit
    def inner(x):
        return np.linalg.eigvalsh(x)  # a callee with a real compile cost

    @numba.njit
    def outer(x):
        return inner(x).sum() + 1.0

    with precompile.CompileProfile() as prof:
        assert outer(np.eye(3)) == pytest.approx(4.0)
    rows = {name.split(".")[-1]: (inc, exc) for name, inc, exc in prof.top(50)}
    assert "outer" in rows and "inner" in rows, rows
    outer_inc, outer_exc = rows["outer"]
    inner_inc, _ = rows["inner"]
    assert 0.0 < outer_exc < outer_inc  # the callee's compile is not the caller's own
    assert outer_inc >= inner_inc
    with precompile.CompileProfile() as again:
        outer(np.eye(3))  # compiled: nothing is recorded
    assert again.rows == []


def test_unknown_group_and_level_zero_are_refused(capsys):
    with pytest.raises(ValueError, match="unknown kernel group"):
        precompile.compile_group("nope")
    with pytest.raises(SystemExit):
        precompile.main(["--opt", "0"])
    assert "must be one of" in capsys.readouterr().err


def test_ready_markers_skip_compiled_groups_and_expire_with_the_sources(
    tmp_path, monkeypatch, capsys
):
    from autotight_ros import paths

    monkeypatch.setenv("AUTOTIGHT_KERNEL_CACHE", str(tmp_path))
    assert precompile.missing_groups(["range"]) == ["sdp", "range"]
    assert precompile.missing_groups(["stereo"]) == ["wahba", "sdp", "front"]
    precompile._mark_ready("sdp")
    precompile._mark_ready("range")
    assert precompile.missing_groups(["range"]) == []
    assert precompile.missing_groups(["stereo", "range"]) == ["wahba", "front"]
    assert precompile.main(["--nodes", "range"]) == 0  # nothing left to compile: no worker
    assert "already in" in capsys.readouterr().out
    monkeypatch.setattr(paths, "source_hash", lambda: "other-sources")
    assert precompile.missing_groups(["range"]) == ["sdp", "range"]


def test_background_compile_reports_a_failing_group_and_skips_groups_it_did_not_start():
    compiling = precompile.Background(["nope"], jobs=1)
    try:
        assert compiling.wait(["range"]) == []  # not started here: nothing to wait for
        with pytest.raises(ValueError, match="unknown kernel group"):
            compiling.wait(["nope"])  # the worker's error, raised in the caller
    finally:
        compiling.close()


def test_demo_starts_no_compiler_on_a_filled_cache(monkeypatch):
    from autotight_ros.bags import demo

    monkeypatch.setattr(demo, "missing_groups", lambda nodes: [])
    assert demo._start_compile(0, quiet=True) is None
