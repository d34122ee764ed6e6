"""Console entry points: ``--help``, a start-up check of the ``--params-file`` arguments, then start
a node and spin it; a bad configuration exits non-zero with one line, no traceback.

The console scripts (setup.py) call :func:`stereo_localizer` / :func:`range_localizer` /
:func:`stereo_tag_detector` here. This module imports nothing heavy at import time, so ``--help``
is answered from a help cache (``<sys.prefix>/var/cache/autotight_ros/help``) without importing
the node (rclpy, the estimators, numba, cvxpy: ~3 s) when the cached text was written by the same
sources: the cache key is the SHA-256 of every ``.py`` file of autotight_ros and msg_adapters.
Without a valid entry the node module answers (and writes the entry); ``make venv`` writes them
(``python -m autotight_ros.nodes.entry --write-help-cache``).
"""

from __future__ import annotations

import importlib
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from autotight_ros import paths

if TYPE_CHECKING:
    from .params import Param

EXIT_BAD_CONFIGURATION = 2
SIGNAL_POLL_S = 0.1  # longest idle wait before Ctrl-C / SIGTERM is noticed
#: console script -> module whose ``main`` starts the node
NODE_MODULES = {
    "stereo_localizer": "autotight_ros.nodes.stereo_localizer",
    "range_localizer": "autotight_ros.nodes.range_localizer",
    "stereo_tag_detector": "autotight_ros.nodes.stereo_tag_detector",
}


def _wants_help(argv: Sequence[str]) -> bool:
    argv = list(argv)
    user_args = argv[: argv.index("--ros-args")] if "--ros-args" in argv else argv
    return "-h" in user_args or "--help" in user_args


def help_cache_path(name: str) -> Path:
    """Help cache file of node ``name`` for the current sources (``AUTOTIGHT_HELP_CACHE``
    overrides the directory)."""
    base = os.environ.get("AUTOTIGHT_HELP_CACHE") or os.path.join(
        sys.prefix, "var", "cache", "autotight_ros", "help"
    )
    return Path(base) / f"{name}-{paths.source_hash()}.txt"


def _store_help(name: str, text: str) -> None:
    """Keep ``text`` for the next ``--help`` (silently skipped where not writable)."""
    try:
        path = help_cache_path(name)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(path)
    except OSError:
        pass


def console_main(name: str, args: list[str] | None = None) -> int:
    """Console script ``name``: ``--help`` from the help cache when valid, else the node's main."""
    argv = list(sys.argv[1:] if args is None else args)
    if _wants_help(argv):
        try:
            sys.stdout.write(help_cache_path(name).read_text(encoding="utf-8"))
            return 0
        except OSError:
            pass
    try:
        module = importlib.import_module(NODE_MODULES[name])
    except KeyboardInterrupt:  # Ctrl-C while rclpy, numba, scipy... load (seconds)
        print(f"[INFO] [{name}]: interrupted during start-up (imports): exiting", file=sys.stderr)
        return 0
    return module.main(args)


def stereo_localizer() -> int:
    return console_main("stereo_localizer")


def range_localizer() -> int:
    return console_main("range_localizer")


def stereo_tag_detector() -> int:
    return console_main("stereo_tag_detector")


def usage(name: str, summary: str, params: Sequence[Param]) -> str:
    """``--help`` text: how to run the node and its parameter table."""
    from .params import parameter_table

    return (
        "\n".join(
            [
                f"usage: ros2 run autotight_ros {name} [--ros-args [--params-file FILE] [-p NAME:=VALUE]"
                " [-r OLD:=NEW] [-r __ns:=/NAMESPACE]]",
                "",
                summary,
                "",
                f"shipped parameters: <share>/autotight_ros/config/{name}.yaml (keyed /** so any node "
                "name and namespace match)",
                "",
                "parameters:",
                parameter_table(params),
            ]
        )
        + "\n"
    )


def params_file_problem(args: Sequence[str]) -> str | None:
    """Reason text when a ``--params-file`` argument is missing, unreadable or not YAML."""
    from msg_adapters.errors import AdapterError
    from msg_adapters.yaml_files import load_yaml_file

    args = list(args)
    for k, arg in enumerate(args):
        if arg != "--params-file":
            continue
        if k + 1 >= len(args):
            return "--params-file needs a file name"
        path = Path(args[k + 1])
        try:
            load_yaml_file(path)  # bounded: no aliases, size and depth capped
        except AdapterError as err:
            return f"--params-file {err}"
    return None


def run_node(
    node_class, name: str, args: list[str] | None, params: Sequence[Param] = (), summary: str = ""
) -> int:
    """Start ``node_class`` and spin it; an invalid configuration exits with EXIT_BAD_CONFIGURATION."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    from autotight_ros.types import InvalidMeasurement
    from msg_adapters.errors import AdapterError

    from .params import ParameterError

    argv = list(sys.argv[1:] if args is None else args)
    if _wants_help(argv):
        text = usage(name, summary, params)
        sys.stdout.write(text)
        _store_help(name, text)
        return 0
    problem = params_file_problem(argv)
    if problem:
        print(f"[FATAL] [{name}]: refusing to start: {problem}", file=sys.stderr)
        return EXIT_BAD_CONFIGURATION
    try:
        rclpy.init(args=args)
    except RuntimeError as err:  # rclpy's RCLError: arguments rcl cannot parse
        print(f"[FATAL] [{name}]: refusing to start: {str(err).split(', at ')[0]}", file=sys.stderr)
        return EXIT_BAD_CONFIGURATION
    try:
        node = construct_interruptibly(node_class, name)
    except (ParameterError, AdapterError, InvalidMeasurement, ValueError) as err:
        rclpy.logging.get_logger(name).fatal(f"refusing to start: {err}")
        rclpy.try_shutdown()
        return EXIT_BAD_CONFIGURATION
    executor = None
    try:
        executor = node_executor(node)
        executor.add_node(node)
        # spin_once with a timeout, not spin(): the EventsExecutor waits in C++, where Python's
        # SIGINT handler (KeyboardInterrupt) cannot run; this returns to Python every 0.1 s idle.
        while node.context.ok():
            executor.spin_once(timeout_sec=SIGNAL_POLL_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if executor is not None:
            executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def construct_interruptibly(node_class: Callable[[], Any], name: str) -> Any:
    """``node_class()`` in a worker thread while this (the main) thread watches for Ctrl-C /
    SIGTERM: the constructor warms the kernels up (numba compiles them on the first start after
    an install, a minute or more), which no signal can interrupt. rclpy's handler shuts the
    context down on SIGINT / SIGTERM (and Python raises KeyboardInterrupt here when SIGINT is not
    ignored); either way the process logs one line and exits 0 at once, without waiting for the
    compiler. numba writes its cache files atomically, so an interrupted compile leaves no broken
    entry. Exceptions of the constructor are raised here, in the caller's thread."""
    import threading

    import rclpy

    box: dict = {}

    def build() -> None:
        try:
            box["node"] = node_class()
        except BaseException as err:  # noqa: BLE001 (re-raised in the main thread)
            box["error"] = err

    rclpy.logging.get_logger(name).info(
        "starting (a localizer compiles its kernels on its first start after an install: a "
        "minute or more)"
    )
    started = time.monotonic()
    worker = threading.Thread(target=build, name=f"{name}-start", daemon=True)
    worker.start()
    try:
        while worker.is_alive():
            worker.join(SIGNAL_POLL_S)
            if worker.is_alive() and not rclpy.ok():
                raise KeyboardInterrupt
    except KeyboardInterrupt:
        _exit_during_start(name, time.monotonic() - started)
    if "error" in box and not rclpy.ok():  # the constructor failed on the shut-down context
        _exit_during_start(name, time.monotonic() - started)
    if "error" in box:
        raise box["error"]
    return box["node"]


def _exit_during_start(name: str, seconds: float) -> None:
    """One log line, then exit 0 now (``os._exit``: the worker thread is still in the compiler,
    which a normal interpreter exit would wait for or crash under)."""
    import rclpy

    # written as rcutils would, not through rclpy's logger: with the context shut down by the
    # signal, its /rosout publisher would add "Failed to publish log message to rosout"
    print(
        f"[INFO] [{time.time():.9f}] [{name}]: interrupted during start-up (kernel warm-up, "
        f"{seconds:.1f} s): exiting before the node started",
        file=sys.stderr,
    )
    sys.stdout.flush()
    sys.stderr.flush()
    rclpy.try_shutdown()
    os._exit(0)


def node_executor(node):
    """The executor named by the node's ``executor`` parameter (executors.py); a node without
    that parameter (stereo_tag_detector) is spun by ``SingleThreadedExecutor``. Where the
    EventsExecutor is missing (an rclpy before Jazzy) the node says so and falls back."""
    from .executors import make_executor

    name = getattr(node, "params", {}).get("executor", "single_threaded")
    try:
        executor = make_executor(name, node.context)
    except RuntimeError as err:
        node.get_logger().warning(f"{err}; spinning with single_threaded instead")
        name, executor = "single_threaded", make_executor("single_threaded", node.context)
    node.get_logger().info(f"executor: {name}")
    return executor


def write_help_cache(only_missing: bool = False) -> None:
    """Each node's own ``--help`` text into the help cache (``only_missing``: the nodes without
    a valid entry; the demo calls it after its replays, whose node modules are imported)."""
    import contextlib
    import io

    for name, module in NODE_MODULES.items():
        if only_missing and help_cache_path(name).is_file():
            continue
        with contextlib.redirect_stdout(io.StringIO()):
            importlib.import_module(module).main(["--help"])


if __name__ == "__main__":
    if sys.argv[1:] != ["--write-help-cache"]:
        sys.exit("usage: python -m autotight_ros.nodes.entry --write-help-cache")
    write_help_cache()
    print(f"--help texts in {help_cache_path('NODE').parent}")
