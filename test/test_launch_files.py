"""Launch files. Parsed (always): each imports only launch / launch_ros, starts executables that
setup.py installs, in a namespace, with shipped params files, inline parameters the node declares,
and remappings of topics the node really uses. Run (when ``launch`` and ``launch_ros`` import:
on a ROS install, or built from source as docs/robot.md describes, with AUTOTIGHT_LAUNCH_PATH
naming the directory; skipped otherwise): every argument has a description and the common ones
(namespace, params_file, map_file, use_sim_time, log_level) exist; each file, started from a colcon
install without map_file, brings its nodes up on the topics a namespaced robot expects (seen over
DDS) and stops cleanly on SIGINT."""

import ast
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from node_harness import NodeHarness

from autotight_ros.nodes.range_localizer import RANGE_PARAMS, RangeLocalizerNode
from autotight_ros.nodes.stereo_localizer import STEREO_PARAMS, StereoLocalizerNode
from autotight_ros.nodes.stereo_tag_detector import DETECTOR_PARAMS, StereoTagDetectorNode

REPO = Path(__file__).resolve().parent.parent
LAUNCH_FILES = sorted((REPO / "launch").glob("*.launch.py"))
NODES = {
    "stereo_localizer": (StereoLocalizerNode, STEREO_PARAMS),
    "range_localizer": (RangeLocalizerNode, RANGE_PARAMS),
    "stereo_tag_detector": (StereoTagDetectorNode, DETECTOR_PARAMS),
}


def _setup_py():
    tree = ast.parse((REPO / "setup.py").read_text())
    call = next(
        n
        for n in ast.walk(tree)
        if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "setup"
    )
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
            names = [s.topic_name for s in h.node.subscriptions] + [
                p.topic_name for p in h.node.publishers
            ]
            topics[exe] = {n[len(ns) :] for n in names if n.startswith(ns)}
        finally:
            h.close()
    return topics


HELPER = REPO / "launch" / "autotight_launch_common.py"
HELPER_MODULE = HELPER.stem


def _helper_functions() -> dict[str, ast.FunctionDef]:
    """Top-level functions of the helper the launch files load from their directory."""
    tree = ast.parse(HELPER.read_text())
    return {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef)}


def _constant_args(tree, func: str, index: int = 0) -> set:
    """Constant argument ``index`` of every call of ``func`` (a name) in ``tree``."""
    return {
        ast.literal_eval(c.args[index])
        for c in ast.walk(tree)
        if isinstance(c, ast.Call)
        and getattr(c.func, "id", "") == func
        and len(c.args) > index
        and isinstance(c.args[index], ast.Constant)
    }


def _helper_calls(tree) -> set:
    """Names of the helper's functions that ``tree`` calls, and those they call."""
    helpers = _helper_functions()

    def direct(t) -> set:
        return {
            c.func.id
            for c in ast.walk(t)
            if isinstance(c, ast.Call) and getattr(c.func, "id", "") in helpers
        }

    found, todo = set(), direct(tree)
    while todo:
        name = todo.pop()
        found.add(name)
        todo |= direct(helpers[name]) - found
    return found


def _single_node_calls(tree) -> list:
    """The ``single_node_launch(executable, ...)`` calls of a one-node file."""
    return [
        n
        for n in ast.walk(tree)
        if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "single_node_launch"
    ]


def _dict_keys(tree, name: str | None = None) -> set:
    """Literal keys of the ``{...}`` dicts in ``tree`` (assigned to ``name`` when given, else also
    returned ones) and of its ``name["key"] = ...`` items."""
    keys: set = set()
    for node in ast.walk(tree):
        if name is None and isinstance(node, ast.Return) and isinstance(node.value, ast.Dict):
            keys |= {ast.literal_eval(k) for k in node.value.keys if k is not None}
        if isinstance(node, (ast.Assign, ast.AnnAssign)) and node.value is not None:
            target = node.targets[0] if isinstance(node, ast.Assign) else node.target
            if isinstance(node.value, ast.Dict) and (
                name is None or (isinstance(target, ast.Name) and target.id == name)
            ):
                keys |= {ast.literal_eval(k) for k in node.value.keys if k is not None}
            if isinstance(target, ast.Subscript) and (
                name is None or getattr(target.value, "id", "") == name
            ):
                keys.add(ast.literal_eval(target.slice))
    return keys


def _nodes(tree):
    return [
        n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "Node"
    ]


def _override_keys(tree, item) -> set:
    """Keys of an inline parameter dict: a literal, or a variable built from literals (its
    ``{...}`` assignment and ``name["key"] = ...`` items) or from a helper function's dict (an
    assignment ``name = helper(...)`` or a ``**helper(...)`` entry) in the launch file."""
    helpers = _helper_functions()

    def from_helpers(value) -> set:  # the helper functions called, and those they call
        calls = [c for c in ast.walk(value) if isinstance(c, ast.Call)]
        names = [c.func.id for c in calls if getattr(c.func, "id", "") in helpers]
        return set().union(*(_dict_keys(helpers[n]) | from_helpers(helpers[n]) for n in names))

    if isinstance(item, ast.Dict):
        keys = {ast.literal_eval(k) for k in item.keys if k is not None}
        return keys | {k for v in item.values for k in from_helpers(v)}
    keys = _dict_keys(tree, item.id)
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == item.id:
            keys |= from_helpers(node.value)
    assert keys, f"no parameter keys found for {item.id}"
    return keys


def test_the_helper_imports_only_launch_and_is_installed():
    tree = ast.parse(HELPER.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module != "__future__":
            assert node.module.split(".")[0] in ("launch", "launch_ros", "typing", "collections")
        if isinstance(node, ast.Import):
            assert all(a.name.split(".")[0] in ("launch", "launch_ros") for a in node.names)
    _, data_files = _setup_py()
    assert f"launch/{HELPER.name}" in data_files
    assert not list((REPO / "autotight_ros").rglob(HELPER.name))


def test_there_is_a_launch_file_per_node_and_two_pipelines():
    names = {p.name for p in LAUNCH_FILES}
    assert names >= {f"{exe}.launch.py" for exe in NODES} | {
        "stereo_pipeline.launch.py",
        "uwb_pipeline.launch.py",
    }
    _, data_files = _setup_py()
    assert "launch/*.launch.py" in data_files and "share/{PACKAGE}/launch" in data_files


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=lambda p: p.name)
def test_launch_file_matches_setup_py_and_the_nodes(path, node_topics):
    tree = ast.parse(path.read_text())
    allowed = ("launch", "launch_ros", HELPER_MODULE, "sys", "pathlib")
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            assert all(a.name.split(".")[0] in allowed for a in node.names)
        if isinstance(node, ast.ImportFrom):
            assert node.module.split(".")[0] in allowed, node.module
    helper_calls = _helper_calls(tree)
    assert "common_arguments" in helper_calls, "the common arguments come from the helper"
    assert any(
        isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description"
        for n in tree.body
    )
    scripts, _ = _setup_py()
    yaml_files = {
        c.value
        for c in ast.walk(tree)
        if isinstance(c, ast.Constant) and isinstance(c.value, str) and c.value.endswith(".yaml")
    }
    assert yaml_files, "no params file"
    for name in yaml_files:
        assert (REPO / "config" / name).is_file(), name
    helpers = _helper_functions()
    declared_args = _constant_args(tree, "DeclareLaunchArgument")
    for name in helper_calls:  # arguments the helper declares for the file
        declared_args |= _constant_args(helpers[name], "DeclareLaunchArgument")
    for c in ast.walk(tree):  # arguments declared from a module-level dict of topics
        if (
            isinstance(c, ast.Assign)
            and isinstance(c.value, ast.Dict)
            and c.targets[0].id.endswith("TOPICS")
        ):
            declared_args |= set(ast.literal_eval(c.value))
    used_args = _constant_args(tree, "LaunchConfiguration") | _constant_args(
        tree, "resolve_topic", 1
    )
    for name in helper_calls:  # arguments the helper's functions read
        used_args |= _constant_args(helpers[name], "LaunchConfiguration")
        for loop in ast.walk(helpers[name]):  # LaunchConfiguration(n) for n in ("a", "b")
            if isinstance(loop, ast.comprehension) and isinstance(loop.iter, ast.Tuple):
                used_args |= {e.value for e in loop.iter.elts if isinstance(e, ast.Constant)}
    assert used_args <= declared_args, used_args - declared_args
    assert {"namespace", "params_file", "map_file", "use_sim_time", "log_level"} <= declared_args
    nodes, singles = _nodes(tree), _single_node_calls(tree)
    assert nodes or singles
    declared_topics = {}
    for c in ast.walk(tree):  # TOPICS = {argument: the node's topic}
        if isinstance(c, ast.Assign) and getattr(c.targets[0], "id", "").endswith("TOPICS"):
            declared_topics = ast.literal_eval(c.value)
    for call in singles:  # the helper starts the node: its topics, inline overrides, params
        exe = ast.literal_eval(call.args[0])
        assert exe in scripts and exe in NODES
        kw = {k.arg: k.value for k in call.keywords}
        assert ast.literal_eval(kw["params_file"]) == f"{exe}.yaml"
        assert ast.unparse(kw["topics"]) == "TOPICS"
        assert set(declared_topics.values()) <= node_topics[exe], (exe, declared_topics)
        declared = {p.name for p in NODES[exe][1]} | {"use_sim_time"}
        takes_map = "takes_map" not in kw or ast.literal_eval(kw["takes_map"])
        for name in ("runtime_overrides",) if takes_map else ("sim_time_override",):
            assert _dict_keys(helpers[name]) <= declared, (exe, name)
    for call in nodes:
        kw = {k.arg: k.value for k in call.keywords}
        assert ast.literal_eval(kw["package"]) == "autotight_ros"
        exe = ast.literal_eval(kw["executable"])
        assert exe in scripts and exe in NODES
        assert "namespace" in kw
        params = kw["parameters"]
        while isinstance(params, ast.BinOp):  # [files, overrides] + ([extra] if extra else [])
            params = params.left
        assert isinstance(params, ast.List) and params.elts
        first = ast.unparse(params.elts[0])
        assert "params_file" in first  # the params file comes first, overrides after it
        declared = {p.name for p in NODES[exe][1]} | {"use_sim_time"}  # rclpy declares it
        for item in params.elts[1:]:
            assert isinstance(item, (ast.Dict, ast.Name))
            for key in _override_keys(tree, item):
                assert key in declared, (exe, key)
        for remap in kw["remappings"].elts if "remappings" in kw else []:
            source = ast.literal_eval(remap.elts[0])
            assert source in node_topics[exe], (exe, source, node_topics[exe])
    file_of = {exe: f"{exe}.yaml" for exe in NODES}
    for call in nodes:
        exe = ast.literal_eval({k.arg: k.value for k in call.keywords}["executable"])
        assert file_of[exe] in yaml_files, (path.name, exe)


# -- run for real -----------------------------------------------------------------------------
STUB = '''"""Test stub: launch_ros imports composition_interfaces for composable nodes only."""


class LoadNode:
    class Request:
        pass

    class Response:
        pass
'''
RUNNER = """import sys
from launch import LaunchDescription, LaunchService
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import (PythonLaunchDescriptionSource,
                                               get_launch_description_from_python_launch_file)
mode, path, *args = sys.argv[1:]
if mode == "show-args":
    for arg in get_launch_description_from_python_launch_file(path).get_launch_arguments():
        print(f"ARG {arg.name}\\t{arg.description}")
    sys.exit(0)
service = LaunchService()
service.include_launch_description(LaunchDescription([IncludeLaunchDescription(
    PythonLaunchDescriptionSource(path), launch_arguments=[a.split(":=", 1) for a in args])]))
sys.exit(service.run())
"""
COMMON_ARGS = {"namespace", "params_file", "map_file", "use_sim_time", "log_level"}
# launch file, arguments, {topic: what the test waits for (subscribed / published)}
RUNS = {
    "uwb_pipeline.launch.py": (
        ["namespace:=robot1", "use_sim_time:=true"],
        {"/robot1/uwb/ranges": "sub", "/robot1/uwb/pose": "pub", "/robot1/uwb/anchors": "sub"},
    ),
    "range_localizer.launch.py": (
        ["namespace:=robot2/uwb", "log_level:=debug"],
        {"/robot2/uwb/ranges": "sub", "/robot2/uwb/certificate": "pub"},
    ),
    "stereo_pipeline.launch.py": (
        ["namespace:=robot1"],
        {
            "/robot1/camera/left/image_rect": "sub",
            "/robot1/camera/right/camera_info": "sub",
            "/robot1/stereo/keypoints": "pub",
            "/robot1/stereo/landmarks": "sub",
            "/robot1/stereo/pose": "pub",
        },
    ),
    "stereo_localizer.launch.py": (
        ["namespace:=robot3/stereo"],
        {"/robot3/stereo/keypoints": "sub", "/robot3/stereo/pose": "pub"},
    ),
    "stereo_tag_detector.launch.py": (
        ["namespace:=robot3/stereo"],
        {"/robot3/stereo/left/image_rect": "sub", "/robot3/stereo/keypoints": "pub"},
    ),
}


@pytest.fixture(scope="module")
def launch_env(tmp_path_factory):
    """Environment of a colcon install of this package plus launch / launch_ros (importable
    here, or from AUTOTIGHT_LAUNCH_PATH) and, when missing, a composition_interfaces stub."""
    tmp = tmp_path_factory.mktemp("launch")
    extra = [p for p in os.environ.get("AUTOTIGHT_LAUNCH_PATH", "").split(os.pathsep) if p]
    stubs = tmp / "stubs"
    (stubs / "composition_interfaces").mkdir(parents=True)
    (stubs / "composition_interfaces" / "__init__.py").write_text('"""Test stub."""\n')
    (stubs / "composition_interfaces" / "srv.py").write_text(STUB)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    probe = subprocess.run(
        [sys.executable, "-c", "import composition_interfaces"],
        env=dict(env, PYTHONPATH=os.pathsep.join(extra)),
        cwd=tmp,
        capture_output=True,
    )
    path = extra + ([] if probe.returncode == 0 else [str(stubs)])
    probe = subprocess.run(
        [sys.executable, "-c", "from launch import LaunchService; import launch_ros.actions"],
        env=dict(env, PYTHONPATH=os.pathsep.join(path)),
        cwd=tmp,
        capture_output=True,
        text=True,
    )
    if probe.returncode != 0:
        pytest.skip(
            "launch / launch_ros not importable (no ROS install; docs/robot.md builds "
            "them from source, then AUTOTIGHT_LAUNCH_PATH=<dir>): "
            + probe.stderr.strip().splitlines()[-1]
        )
    colcon = Path(sys.executable).parent / "colcon"
    if not colcon.exists():
        pytest.skip(f"colcon not installed next to {sys.executable}")
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    done = subprocess.run(
        [
            str(colcon),
            "--log-base",
            str(tmp / "log"),
            "build",
            "--merge-install",
            "--build-base",
            str(tmp / "build"),
            "--install-base",
            str(tmp / "install"),
            "--base-paths",
            str(REPO),
        ],
        cwd=tmp,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, f"colcon build failed:\n{done.stdout}\n{done.stderr}"
    done = subprocess.run(
        ["bash", "-c", f"source '{tmp / 'install' / 'setup.bash'}' && env -0"],
        env=env,
        capture_output=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr.decode()
    env = dict(item.split("=", 1) for item in done.stdout.decode().split("\0") if "=" in item)
    env["PYTHONPATH"] = os.pathsep.join([env.get("PYTHONPATH", "")] + path)
    env["ROS_LOG_DIR"] = str(tmp / "ros_log")
    (tmp / "runner.py").write_text(RUNNER)
    return env, tmp / "install" / "share" / "autotight_ros" / "launch", tmp / "runner.py"


@pytest.mark.parametrize("name", sorted(RUNS))
def test_every_argument_is_described(launch_env, name):
    env, share, runner = launch_env
    done = subprocess.run(
        [sys.executable, str(runner), "show-args", str(share / name)],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    args = dict(
        line[4:].split("\t", 1) for line in done.stdout.splitlines() if line.startswith("ARG ")
    )
    assert COMMON_ARGS <= set(args), COMMON_ARGS - set(args)
    for arg, description in args.items():
        assert description.strip() and description != "no description given", arg


def _ctrl_c(proc: subprocess.Popen) -> None:
    """SIGINT to the launch's process group, as Ctrl-C in a terminal: launch then does not
    signal its processes itself (they got the SIGINT too) and escalates to SIGTERM after 5 s."""
    os.killpg(proc.pid, signal.SIGINT)


def _graph(node, topic: str, kind: str) -> bool:
    count = node.count_subscribers if kind == "sub" else node.count_publishers
    return count(topic) > 0


def _not_spinning(probe, prefix: str, deadline: float) -> set:
    """Nodes under ``prefix`` whose parameter service has not answered by ``deadline``: a node
    answers only once it spins, i.e. after its kernel warm-up (its topics exist before)."""
    from rcl_interfaces.srv import ListParameters
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=probe.context)
    executor.add_node(probe)
    waiting: set = {prefix}
    while waiting and time.monotonic() < deadline:
        nodes = [
            name[: -len("/list_parameters")]
            for name, _ in probe.get_service_names_and_types()
            if name.startswith(prefix + "/") and name.endswith("/list_parameters")
        ]
        waiting = set(nodes) or {prefix}
        for node in nodes:
            client = probe.create_client(ListParameters, f"{node}/list_parameters")
            future = client.call_async(ListParameters.Request())
            stop = min(deadline, time.monotonic() + 10.0)
            while not future.done() and time.monotonic() < stop:
                executor.spin_once(timeout_sec=0.2)
            if future.done():
                waiting.discard(node)
            probe.destroy_client(client)
        if waiting:
            time.sleep(0.5)
    executor.remove_node(probe)
    executor.shutdown()
    return waiting


@pytest.mark.parametrize("name", sorted(RUNS))
def test_launch_file_runs_without_a_map_file_and_stops_cleanly(launch_env, name):
    import rclpy
    from rclpy.context import Context

    env, share, runner = launch_env
    args, expected = RUNS[name]
    proc = subprocess.Popen(
        [sys.executable, str(runner), "run", str(share / name), *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,  # a process group of its own: Ctrl-C is sent to all of it
    )
    # read the output while waiting: a full pipe (log_level:=debug writes a lot) would block
    # launch and the nodes it relays, and then they cannot stop in time
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    context = Context()
    rclpy.init(context=context)
    probe = rclpy.create_node("launch_probe", context=context)
    missing = dict(expected)
    try:
        deadline = time.monotonic() + 90.0
        while missing and time.monotonic() < deadline and proc.poll() is None:
            missing = {t: k for t, k in missing.items() if not _graph(probe, t, k)}
            time.sleep(0.2)
        # stop once every node spins (answers its parameter service: part of the check)
        prefix = "/" + next(a for a in args if a.startswith("namespace:=")).split(":=")[1]
        not_spinning = _not_spinning(probe, prefix, deadline) if not missing else set()
        running = proc.poll() is None
        _ctrl_c(proc)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)  # launch and the nodes it started
            proc.wait()
        reader.join(timeout=10)
        probe.destroy_node()
        rclpy.shutdown(context=context)
    output = "".join(lines)
    assert running, f"launch ended early:\n{output}"
    assert not missing, f"topics not seen: {missing}\n{output}"
    assert not not_spinning, f"not answering: {not_spinning}\n{output}"
    assert proc.returncode == 0, output
    assert "process has died" not in output and "Traceback" not in output, output
    assert output.count("process has finished cleanly") == output.count("process started"), output
    assert "escalating to 'SIGTERM'" not in output, output  # stopped by the Ctrl-C itself


def test_launch_stopped_during_the_kernel_warm_up_exits_cleanly(launch_env, tmp_path):
    """Ctrl-C to a launch whose node is still compiling its kernels (an empty kernel cache):
    the node exits 0 with its "interrupted during start-up" line within launch's SIGINT grace
    period (launch escalates to SIGTERM after 5 s: it must not here), launch ends 0."""
    env, share, runner = launch_env
    env = dict(env, AUTOTIGHT_KERNEL_CACHE=str(tmp_path / "kernels"), PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, str(runner), "run", str(share / "range_localizer.launch.py")],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and proc.poll() is None:
            if any("starting (a localizer compiles its kernels" in line for line in lines):
                break
            time.sleep(0.2)
        time.sleep(3.0)  # well inside the warm-up: it compiles for a minute or more
        warming = proc.poll() is None and not any("ready:" in line for line in lines)
        sent = time.monotonic()
        _ctrl_c(proc)
        proc.wait(timeout=60)
        took = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)  # launch and the nodes it started
            proc.wait()
        reader.join(timeout=10)
    output = "".join(lines)
    assert warming, output
    assert proc.returncode == 0, output
    assert took < 30.0, (took, output)  # launch's own shutdown included (a loaded machine)
    assert "interrupted during start-up (kernel warm-up" in output, output
    assert "process has finished cleanly" in output, output
    assert "Traceback" not in output and "process has died" not in output, output
    assert "escalating to 'SIGTERM'" not in output, output
