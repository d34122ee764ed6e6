"""Where the package's shipped files live: the ament share directory, else ``<prefix>/share`` of
the install prefix this module was installed into (``pip install .`` puts setup.py's data_files
there: ``<prefix>/lib/pythonX.Y/site-packages/autotight_ros/paths.py``), else the source tree."""
from __future__ import annotations

from pathlib import Path

PACKAGE = "autotight_ros"
_SOURCE_ROOT = Path(__file__).resolve().parent.parent
_HERE = Path(__file__).resolve()
# <prefix>/lib/pythonX.Y/site-packages/autotight_ros/paths.py -> <prefix>/share/autotight_ros
_PREFIX_SHARE = _HERE.parents[4] / "share" / PACKAGE if len(_HERE.parents) > 4 else None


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
    if _HERE.parent.parent.name == "site-packages" and _PREFIX_SHARE is not None \
            and (_PREFIX_SHARE / "config").is_dir():
        return _PREFIX_SHARE
    return _SOURCE_ROOT


def config_dir() -> Path:
    return share_dir() / "config"


def templates_dir() -> Path:
    """Directory with the shipped learned templates (``config/templates``)."""
    installed = config_dir() / "templates"
    if installed.is_dir() and any(installed.iterdir()):
        return installed
    return _SOURCE_ROOT / "config" / "templates"
