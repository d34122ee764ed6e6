"""Console entry points: start a localizer node, spin it, exit non-zero on a bad configuration."""
from __future__ import annotations

from typing import Optional

import rclpy
from rclpy.executors import ExternalShutdownException

from autotight_ros.types import InvalidMeasurement
from msg_adapters.errors import AdapterError

from .params import ParameterError

EXIT_BAD_CONFIGURATION = 2


def run_node(node_class, name: str, args: Optional[list[str]]) -> int:
    """Start ``node_class`` and spin it; an invalid configuration exits with EXIT_BAD_CONFIGURATION."""
    rclpy.init(args=args)
    try:
        node = node_class()
    except (ParameterError, AdapterError, InvalidMeasurement) as err:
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
