"""Console entry points: ``--help``, a start-up check of the ``--params-file`` arguments, then start
a node and spin it; a bad configuration exits non-zero with one line, no traceback."""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional, Sequence

import rclpy
import yaml
from rclpy.executors import ExternalShutdownException

from autotight_ros.types import InvalidMeasurement
from msg_adapters.errors import AdapterError

from .params import Param, ParameterError, parameter_table

EXIT_BAD_CONFIGURATION = 2


def usage(name: str, summary: str, params: Sequence[Param]) -> str:
    """``--help`` text: how to run the node and its parameter table."""
    return "\n".join([
        f"usage: ros2 run autotight_ros {name} [--ros-args [--params-file FILE] [-p NAME:=VALUE]"
        " [-r OLD:=NEW] [-r __ns:=/NAMESPACE]]", "", summary, "",
        f"shipped parameters: <share>/autotight_ros/config/{name}.yaml (keyed /** so any node "
        "name and namespace match)", "", "parameters:", parameter_table(params)]) + "\n"


def params_file_problem(args: Sequence[str]) -> Optional[str]:
    """Reason text when a ``--params-file`` argument is missing, unreadable or not YAML."""
    args = list(args)
    for k, arg in enumerate(args):
        if arg != "--params-file":
            continue
        if k + 1 >= len(args):
            return "--params-file needs a file name"
        path = Path(args[k + 1])
        try:
            yaml.safe_load(path.read_text(encoding="utf-8"))
        except OSError as err:
            return f"--params-file {path}: {err.strerror or err}"
        except yaml.YAMLError as err:
            return f"--params-file {path}: not valid YAML: {str(err).splitlines()[0]}"
    return None


def run_node(node_class, name: str, args: Optional[list[str]],
             params: Sequence[Param] = (), summary: str = "") -> int:
    """Start ``node_class`` and spin it; an invalid configuration exits with EXIT_BAD_CONFIGURATION."""
    argv = list(sys.argv[1:] if args is None else args)
    user_args = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
    if "-h" in user_args or "--help" in user_args:
        sys.stdout.write(usage(name, summary, params))
        return 0
    problem = params_file_problem(argv)
    if problem:
        print(f"[FATAL] [{name}]: refusing to start: {problem}", file=sys.stderr)
        return EXIT_BAD_CONFIGURATION
    try:
        rclpy.init(args=args)
    except RuntimeError as err:  # rclpy's RCLError: arguments rcl cannot parse
        print(f"[FATAL] [{name}]: refusing to start: {str(err).split(', at ')[0]}",
              file=sys.stderr)
        return EXIT_BAD_CONFIGURATION
    try:
        node = node_class()
    except (ParameterError, AdapterError, InvalidMeasurement, ValueError) as err:
        rclpy.logging.get_logger(name).fatal(f"refusing to start: {err}")
        rclpy.try_shutdown()
        return EXIT_BAD_CONFIGURATION
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
