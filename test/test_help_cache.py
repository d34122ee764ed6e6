"""Node ``--help`` without importing the node: the console scripts (nodes/entry.py) answer from a
help cache written by the node's own ``--help`` for the same sources; a cache of other sources is
not used; the cached answer imports neither rclpy nor the estimators."""

import subprocess
import sys
from pathlib import Path

import pytest

from autotight_ros.nodes import entry

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("AUTOTIGHT_HELP_CACHE", str(tmp_path))
    return tmp_path


@pytest.mark.parametrize("name", sorted(entry.NODE_MODULES))
def test_cached_help_is_the_nodes_own_help(name, cache, capfd):
    assert entry.console_main(name, ["--help"]) == 0  # no entry yet: the node answers, stores
    first = capfd.readouterr().out
    assert first.startswith(f"usage: ros2 run autotight_ros {name} ")
    assert entry.help_cache_path(name).read_text() == first
    assert entry.console_main(name, ["--help"]) == 0
    assert capfd.readouterr().out == first


def test_cache_of_other_sources_is_not_used(cache, capfd, monkeypatch):
    stale = cache / "stereo_localizer-0123.txt"
    stale.write_text("stale help\n")
    monkeypatch.setattr(entry, "help_cache_path", lambda name: stale.with_name("missing.txt"))
    assert entry.console_main("stereo_localizer", ["--help"]) == 0
    assert "stale" not in capfd.readouterr().out


def test_cached_help_imports_no_node(cache):
    import os

    env = dict(os.environ, PYTHONPATH=str(REPO), AUTOTIGHT_HELP_CACHE=str(cache))
    probe = (
        "import sys; from autotight_ros.nodes.entry import console_main as m; "
        "code = m('range_localizer', ['--help']); "
        "print('HEAVY', sorted(k for k in ('rclpy', 'cvxpy', 'numba', 'scipy') "
        "if k in sys.modules)); sys.exit(code)"
    )
    runs = [
        subprocess.run(
            [sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=120
        )
        for _ in range(2)
    ]
    assert all(r.returncode == 0 for r in runs), runs[0].stderr
    assert runs[0].stdout.split("HEAVY")[0] == runs[1].stdout.split("HEAVY")[0]
    assert "'rclpy'" in runs[0].stdout.split("HEAVY")[1]  # first: the node module answered
    assert runs[1].stdout.split("HEAVY")[1].strip() == "[]"  # then: the cache alone


def test_write_help_cache_only_missing_keeps_entries(cache):
    """The demo's call after its replays: missing entries are written by the nodes' own --help,
    an existing entry of these sources is left as it is."""
    kept = entry.help_cache_path("stereo_localizer")
    kept.write_text("kept\n")
    entry.write_help_cache(only_missing=True)
    assert kept.read_text() == "kept\n"
    for name in sorted(set(entry.NODE_MODULES) - {"stereo_localizer"}):
        text = entry.help_cache_path(name).read_text()
        assert text.startswith(f"usage: ros2 run autotight_ros {name} ")
