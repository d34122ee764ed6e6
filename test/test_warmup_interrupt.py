"""Ctrl-C / SIGTERM while a node warms its kernels up (an empty kernel cache: numba compiles for
a minute or more) stops the node at once: exit status 0, the "interrupted during start-up" log
line, no traceback; so does one during the imports. Each node runs as its own process through
its console-script function (``nodes/entry.py``, what ``ros2 run`` / launch start) with a fresh
kernel cache."""

from __future__ import annotations

import os
import random
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
#: the line nodes/entry.py logs before it constructs the node (and so before the warm-up)
STARTING = "starting (a localizer compiles its kernels on its first start after an install"
#: the warm-up must still be running this long after the line (it compiles for a minute or more)
IN_WARM_UP_S = 3.0
#: the node must be gone this long after the signal (polls every 0.1 s)
PROMPT_S = 5.0


def _start(node: str, cache: Path) -> subprocess.Popen:
    env = dict(os.environ)
    env.update(
        AUTOTIGHT_KERNEL_CACHE=str(cache),
        PYTHONPATH=str(REPO) + os.pathsep + env.get("PYTHONPATH", ""),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_DOMAIN_ID=str(random.randint(1, 100)),
        PYTHONUNBUFFERED="1",
    )
    return subprocess.Popen(
        [
            sys.executable,
            "-c",
            f"import sys; from autotight_ros.nodes import entry; sys.exit(entry.{node}())",
        ],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _read_until(proc: subprocess.Popen, needle: str, timeout_s: float) -> str:
    """Output of ``proc`` up to and including the line holding ``needle``."""
    assert proc.stdout is not None
    out, deadline = [], time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.5)
        if ready:
            line = proc.stdout.readline()
            if not line:
                break
            out.append(line)
            if needle in line:
                return "".join(out)
    proc.kill()
    pytest.fail(f"no {needle!r} within {timeout_s} s:\n{''.join(out)}")


@pytest.mark.parametrize(
    "node, sig",
    [
        ("stereo_localizer", signal.SIGINT),
        ("range_localizer", signal.SIGINT),
        ("stereo_localizer", signal.SIGTERM),
    ],
)
def test_signal_during_warm_up_exits_promptly_and_cleanly(node, sig, tmp_path):
    pytest.importorskip("rclpy")
    proc = _start(node, tmp_path / "kernels")
    try:
        head = _read_until(proc, STARTING, timeout_s=120.0)
        time.sleep(IN_WARM_UP_S)
        assert proc.poll() is None, head + (proc.stdout.read() if proc.stdout else "")
        sent = time.monotonic()
        proc.send_signal(sig)
        rc = proc.wait(timeout=60.0)
        took = time.monotonic() - sent
        rest = proc.stdout.read() if proc.stdout else ""
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    out = head + rest
    assert "ready:" not in out, out  # the signal landed in the warm-up, not after it
    assert rc == 0, out
    assert took < PROMPT_S, (took, out)
    assert "interrupted during start-up (kernel warm-up" in out, out
    assert "Traceback" not in out, out


def test_ctrl_c_during_the_imports_is_one_line(tmp_path):
    """SIGINT a second after the start (rclpy, numba, scipy still loading, or the warm-up begun
    on a fast machine): exit 0, one "interrupted during start-up" line, no traceback."""
    pytest.importorskip("rclpy")
    proc = _start("range_localizer", tmp_path / "kernels")
    try:
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=60.0)
        out = proc.stdout.read() if proc.stdout else ""
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert rc == 0, out
    assert "interrupted during start-up" in out and "Traceback" not in out, out
