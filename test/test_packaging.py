"""A package that installs: package.xml declares every third-party runtime import (rosdep key or
the pip-only note), and ``pip install .`` gives console scripts that find the shipped params files
and templates (autotight_ros/paths.py) outside the source tree."""
import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from catkin_pkg.package import parse_package

REPO = Path(__file__).resolve().parent.parent
ROSDEP_KEY = {"numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml",
              "cv2": "python3-opencv", "matplotlib": "python3-matplotlib", "tqdm": "python3-tqdm",
              "tf2_ros": "tf2_ros_py"}
PIP_ONLY = {"cvxpy", "clarabel", "rosbags", "mcap", "gtsam", "dask", "distributed", "numba"}
OWN = {"autotight_ros", "msg_adapters"}


def _runtime_imports() -> set[str]:
    found = set()
    for root in ("autotight_ros", "msg_adapters"):
        for path in (REPO / root).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Import):
                    found |= {a.name.split(".")[0] for a in node.names}
                elif isinstance(node, ast.ImportFrom) and node.level == 0:
                    found.add(node.module.split(".")[0])
    return found - set(sys.stdlib_module_names) - OWN


def test_every_runtime_import_is_declared():
    package = parse_package(str(REPO / "package.xml"))
    exec_deps = {d.name for d in package.exec_depends}
    text = (REPO / "package.xml").read_text()
    pip_note = text[text.index("pip-only"):]
    for module in sorted(_runtime_imports()):
        if module in PIP_ONLY:
            assert module in pip_note.split("-->")[0], module
        else:
            assert ROSDEP_KEY.get(module, module) in exec_deps, module


def test_pip_install_gives_working_console_scripts(tmp_path):
    prefix = tmp_path / "prefix"
    source = tmp_path / "source"  # a copy: the in-tree build writes build/ and *.egg-info
    shutil.copytree(REPO, source, ignore=shutil.ignore_patterns(
        ".venv", ".git", "build", "install", "log", "out", "*.egg-info", "__pycache__",
        ".pytest_cache", ".hypothesis", "*.mcap"))
    done = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                           "--no-build-isolation", "--prefix", str(prefix), str(source)],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    if done.returncode != 0 and "bdist_wheel" in done.stderr:
        pytest.skip("this setuptools cannot build wheels (pin wheel from requirements.txt)")
    assert done.returncode == 0, done.stderr
    for exe in ("stereo_localizer", "range_localizer", "stereo_tag_detector", "autotight-learn",
                "autotight-bag", "autotight-replay", "autotight-eval", "autotight-study"):
        assert (prefix / "bin" / exe).is_file(), exe
    share = prefix / "share" / "autotight_ros"
    assert (share / "config" / "stereo_localizer.yaml").is_file()
    assert any((share / "config" / "templates").iterdir())
    assert (share / "launch" / "stereo_pipeline.launch.py").is_file()
    site = prefix / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / \
        "site-packages"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "AMENT_PREFIX_PATH")}
    env["PYTHONPATH"] = str(site)
    probe = ("import autotight_ros.paths as p; print(p.__file__); print(p.templates_dir()); "
             "print(p.config_dir())")
    out = subprocess.run([sys.executable, "-c", probe], env=env, cwd=tmp_path,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    module, templates, config = out.stdout.split()
    assert module.startswith(str(site))
    assert Path(templates) == share / "config" / "templates"
    assert Path(config) == share / "config"
    # the installed node starts from the installed files and refuses a bad parameter cleanly
    run = subprocess.run([str(prefix / "bin" / "stereo_localizer"), "--ros-args", "-p",
                          "strategy:=nope"], env=env, cwd=tmp_path, capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 2 and "'strategy'" in run.stderr and "Traceback" not in run.stderr
