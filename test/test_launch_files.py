"""Launch files (launch/ launch_ros are not on PyPI, so they are parsed, not run): each imports only
launch / launch_ros, starts executables that setup.py installs, in a namespace, with shipped params
files, inline parameters the node declares, and remappings of topics the node really uses."""
import ast
from pathlib import Path

import pytest

from autotight_ros.nodes.range_localizer import RANGE_PARAMS, RangeLocalizerNode
from autotight_ros.nodes.stereo_localizer import STEREO_PARAMS, StereoLocalizerNode
from autotight_ros.nodes.stereo_tag_detector import DETECTOR_PARAMS, StereoTagDetectorNode
from node_harness import NodeHarness

REPO = Path(__file__).resolve().parent.parent
LAUNCH_FILES = sorted((REPO / "launch").glob("*.launch.py"))
NODES = {"stereo_localizer": (StereoLocalizerNode, STEREO_PARAMS),
         "range_localizer": (RangeLocalizerNode, RANGE_PARAMS),
         "stereo_tag_detector": (StereoTagDetectorNode, DETECTOR_PARAMS)}


def _setup_py():
    tree = ast.parse((REPO / "setup.py").read_text())
    call = next(n for n in ast.walk(tree) if isinstance(n, ast.Call)
                and getattr(n.func, "id", "") == "setup")
    kw = {k.arg: k.value for k in call.keywords}
    scripts = ast.literal_eval(kw["entry_points"])["console_scripts"]
    data_files = ast.unparse(kw["data_files"])
    return {s.split("=")[0].strip() for s in scripts}, data_files


@pytest.fixture(scope="module")
def node_topics():
    """Relative topic names each node subscribes or publishes (instantiated, not guessed)."""
    topics = {}
    for exe, (cls, _) in NODES.items():
        h = NodeHarness(cls)
        try:
            ns = h.namespace + "/"
            names = [s.topic_name for s in h.node.subscriptions] + \
                    [p.topic_name for p in h.node.publishers]
            topics[exe] = {n[len(ns):] for n in names if n.startswith(ns)}
        finally:
            h.close()
    return topics


def _nodes(tree):
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "Node"]


def test_there_is_a_launch_file_per_node_and_two_pipelines():
    names = {p.name for p in LAUNCH_FILES}
    assert names >= {f"{exe}.launch.py" for exe in NODES} | {"stereo_pipeline.launch.py",
                                                             "uwb_pipeline.launch.py"}
    _, data_files = _setup_py()
    assert "launch/*.launch.py" in data_files and "share/{PACKAGE}/launch" in data_files


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=lambda p: p.name)
def test_launch_file_matches_setup_py_and_the_nodes(path, node_topics):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            assert all(a.name.split(".")[0] in ("launch", "launch_ros") for a in node.names)
        if isinstance(node, ast.ImportFrom):
            assert node.module.split(".")[0] in ("launch", "launch_ros"), node.module
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description"
               for n in tree.body)
    scripts, _ = _setup_py()
    yaml_files = {c.value for c in ast.walk(tree) if isinstance(c, ast.Constant)
                  and isinstance(c.value, str) and c.value.endswith(".yaml")}
    assert yaml_files, "no params file"
    for name in yaml_files:
        assert (REPO / "config" / name).is_file(), name
    declared_args = {ast.literal_eval(c.args[0]) for c in ast.walk(tree) if isinstance(c, ast.Call)
                     and getattr(c.func, "id", "") == "DeclareLaunchArgument"}
    used_args = {ast.literal_eval(c.args[0]) for c in ast.walk(tree) if isinstance(c, ast.Call)
                 and getattr(c.func, "id", "") == "LaunchConfiguration"}
    assert used_args <= declared_args, used_args - declared_args
    nodes = _nodes(tree)
    assert nodes
    for call in nodes:
        kw = {k.arg: k.value for k in call.keywords}
        assert ast.literal_eval(kw["package"]) == "autotight_ros"
        exe = ast.literal_eval(kw["executable"])
        assert exe in scripts and exe in NODES
        assert "namespace" in kw
        params = kw["parameters"]
        assert isinstance(params, ast.List) and params.elts
        first = ast.unparse(params.elts[0])
        assert "params_file" in first  # the params file comes first, overrides after it
        declared = {p.name for p in NODES[exe][1]}
        for item in params.elts[1:]:
            assert isinstance(item, ast.Dict)
            keys = {ast.literal_eval(k) for k in item.keys}
            assert keys <= declared, keys - declared
        for remap in (kw["remappings"].elts if "remappings" in kw else []):
            source = ast.literal_eval(remap.elts[0])
            assert source in node_topics[exe], (exe, source, node_topics[exe])
    file_of = {exe: f"{exe}.yaml" for exe in NODES}
    for call in nodes:
        exe = ast.literal_eval({k.arg: k.value for k in call.keywords}["executable"])
        assert file_of[exe] in yaml_files, (path.name, exe)
