"""Where the package's shipped files live: the ament share directory, else the source tree."""
from __future__ import annotations

from pathlib import Path

PACKAGE = "autotight_ros"
_SOURCE_ROOT = Path(__file__).resolve().parent.parent


def share_dir() -> Path:
    """Installed share directory (colcon / ament index) or the source checkout root."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            return Path(get_package_share_directory(PACKAGE))
        except (PackageNotFoundError, ValueError, LookupError, OSError):  # OSError: no AMENT_PREFIX_PATH
            pass
    except ImportError:
        pass
    return _SOURCE_ROOT


def config_dir() -> Path:
    return share_dir() / "config"


def templates_dir() -> Path:
    """Directory with the shipped learned templates (``config/templates``)."""
    installed = config_dir() / "templates"
    if installed.is_dir() and any(installed.iterdir()):
        return installed
    return _SOURCE_ROOT / "config" / "templates"
