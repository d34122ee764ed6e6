"""Where the package's shipped files live: the ament share directory, else ``<prefix>/share`` of
the install prefix this module was installed into (``pip install .`` puts setup.py's data_files
there: ``<prefix>/lib/pythonX.Y/site-packages/autotight_ros/paths.py``), else the source tree."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

from autotight_ros.errors import AutotightError

PACKAGE = "autotight_ros"
_SOURCE_ROOT = Path(__file__).resolve().parent.parent
_HERE = Path(__file__).resolve()
# <prefix>/lib/pythonX.Y/site-packages/autotight_ros/paths.py -> <prefix>/share/autotight_ros
#: the installed sources whose content keys the help cache and the kernel-ready markers
_PACKAGES = (_SOURCE_ROOT / PACKAGE, _SOURCE_ROOT / "msg_adapters")
_PREFIX_SHARE = _HERE.parents[4] / "share" / PACKAGE if len(_HERE.parents) > 4 else None


def share_dir() -> Path:
    """Installed share directory (colcon / ament index) or the source checkout root."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            return Path(get_package_share_directory(PACKAGE))
        except (
            PackageNotFoundError,
            ValueError,
            LookupError,
            OSError,
        ):  # OSError: no AMENT_PREFIX_PATH
            pass
    except ImportError:
        pass
    if (
        _HERE.parent.parent.name == "site-packages"
        and _PREFIX_SHARE is not None
        and (_PREFIX_SHARE / "config").is_dir()
    ):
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


#: a run / task name that may become one path component under an output directory
_SAFE_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+-]{0,127}")


class UnsafePathError(AutotightError, ValueError):
    """A name from a dataset or a user would make a path outside the output directory."""


def safe_name(name: str, what: str = "name") -> str:
    """``name`` when it is one safe path component (ASCII letters, digits, ``_ . + -``, at most
    128 characters, not starting with ``.`` or ``-``, no ``..``); UnsafePathError otherwise."""
    if not isinstance(name, str) or not _SAFE_NAME.fullmatch(name) or ".." in name:
        raise UnsafePathError(
            f"{what} {str(name)[:80]!r} is not a safe file name (letters, "
            "digits, '_.+-'; no '/', '..', leading '.' or '-')"
        )
    return name


def inside(out, path) -> Path:
    """``path`` (absolute, symlinks resolved) after proving it lies strictly inside the output
    directory ``out`` (also resolved); UnsafePathError otherwise. Call it on every path built
    from a dataset or user string before writing or removing it."""
    root = Path(out).resolve()
    target = Path(path)
    target = (target if target.is_absolute() else Path.cwd() / target).resolve()
    if target == root or root not in target.parents:
        raise UnsafePathError(f"{path} is not inside the output directory {root}")
    return target


def source_hash() -> str:
    """SHA-256 of every .py file of the installed autotight_ros and msg_adapters (sorted paths):
    the key of the node help cache and of the precompiled-kernel markers."""
    digest = hashlib.sha256()
    for root in _PACKAGES:
        for path in sorted(root.rglob("*.py")) if root.is_dir() else ():
            digest.update(str(path.relative_to(root.parent)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:32]
