"""Range node: per-anchor calibration file and the robust diagnostic keys."""

from __future__ import annotations

import numpy as np
import pytest
from node_harness import NodeHarness, RangeScene, range_scene
from rclpy.parameter import Parameter
from test_nodes import RangeRig, _values
from test_range_robust import (
    NLOS_WINDOW_ANCHORS,
    NLOS_WINDOW_IDS,
    NLOS_WINDOW_RANGES,
    NLOS_WINDOW_TRUTH,
)

from autotight_ros.calibration.range_calibration_file import (
    RangeCalibration,
    write_range_calibration,
)
from autotight_ros.nodes.params import ParameterError
from autotight_ros.nodes.range_localizer import RangeLocalizerNode
from autotight_ros.types import PointMap


def _scene_with_sigma():
    scene = range_scene(seed=2, n_anchors=8, noise=0.005)
    return scene


def test_calibration_file_is_applied_and_nlos_rejected(tmp_path):
    scene = _scene_with_sigma()
    ids = scene.anchors.ids
    bias = {int(a): 0.05 * (k - 3) for k, a in enumerate(ids)}
    cal = write_range_calibration(
        tmp_path / "cal.yaml", RangeCalibration(bias=bias, sigma={int(a): 0.01 for a in ids})
    )
    rig = RangeRig(scene, tmp_path, calibration_file=str(cal))
    try:
        biased = scene.ranges + np.array([bias[int(a)] for a in ids])
        cert, pose = rig.wait(rig.send_window(50.0, ranges=biased))
        v = _values(cert)
        assert v["trusted"] is True and v["robust"] == "consensus" and v["n_outliers"] == 0
        p = pose.pose.pose.position
        assert (
            np.linalg.norm(
                [p.x - scene.position[0], p.y - scene.position[1], p.z - scene.position[2]]
            )
            < 0.05
        )
        nlos = biased.copy()
        nlos[2] += 1.5  # one range much longer than the geometry allows
        cert, pose = rig.wait(rig.send_window(60.0, ranges=nlos))
        v = _values(cert)
        assert v["trusted"] is True and v["robust"] == "consensus"
        assert v["n_outliers"] == 1 and str(v["outlier_ids"]) == str(int(ids[2]))
    finally:
        rig.h.close()


def test_without_calibration_the_bias_makes_the_fix_untrusted(tmp_path):
    scene = _scene_with_sigma()
    rig = RangeRig(scene, tmp_path, range_sigma=0.01, robust=False)
    try:
        biased = scene.ranges + 0.05 * (np.arange(len(scene.ranges)) - 3)
        cert, _ = rig.wait(rig.send_window(50.0, ranges=biased))
        v = _values(cert)
        assert v["trusted"] is False and v["robust"] == "none"
    finally:
        rig.h.close()


@pytest.mark.parametrize(
    "text, word",
    [
        ("format: other\nversion: 1\nanchors: [{id: 1}]\n", "format"),
        (
            "format: autotight_range_calibration\nversion: 1\nanchors: [{id: 1, sigma_m: -1}]\n",
            "sigma",
        ),
        ("[unclosed", "cannot read"),
    ],
)
def test_bad_calibration_file_refuses_start(tmp_path, text, word):
    path = tmp_path / "cal.yaml"
    path.write_text(text)
    with pytest.raises(ParameterError, match=f"calibration_file.*{word}"):
        NodeHarness(
            RangeLocalizerNode, parameter_overrides=[Parameter("calibration_file", value=str(path))]
        )


def test_position_floor_and_uncalibrated_gate_reach_the_topics(tmp_path):
    scene = _scene_with_sigma()
    ids = scene.anchors.ids
    cal = write_range_calibration(
        tmp_path / "cal.yaml",
        RangeCalibration(
            bias={int(a): 0.0 for a in ids}, sigma={int(a): 0.01 for a in ids}, position_sigma=0.2
        ),
    )
    rig = RangeRig(scene, tmp_path, calibration_file=str(cal))
    try:
        cert, pose = rig.wait(rig.send_window(50.0))
        assert _values(cert)["trusted"] is True, _values(cert)["reason"]
        cov = np.array(pose.pose.covariance).reshape(6, 6)[:3, :3]
        assert np.all(np.diag(cov) >= 0.04) and np.all(np.diag(cov) < 0.05)
    finally:
        rig.h.close()
    rig = RangeRig(scene, tmp_path, range_sigma=0.01, max_error_m=1e-3)
    try:  # no calibration file: a gate tighter than any fix refuses it, and says why
        cert, _ = rig.wait(rig.send_window(50.0))
        v = _values(cert)
        assert v["trusted"] is False and v["certified"] is True
        assert "common range offset unknown" in str(v["reason"])
    finally:
        rig.h.close()


@pytest.mark.parametrize(("mode", "gate"), [("auto", False), ("never", False), ("always", True)])
def test_influence_gate_parameter_reaches_the_fix(tmp_path, mode, gate):
    """The STAR-loc window whose two in-gate NLOS ranges lift the fix 1 m (test_range_robust),
    no calibration file: trusted with the node defaults (auto: off without a file), refused with
    ``influence_gate`` always, the reason says why."""
    scene = RangeScene(
        NLOS_WINDOW_TRUTH,
        PointMap(ids=NLOS_WINDOW_IDS, points=NLOS_WINDOW_ANCHORS),
        NLOS_WINDOW_RANGES,
    )
    params = {"range_sigma": 0.0959, "influence_gate": mode}
    rig = RangeRig(scene, tmp_path, **params)
    try:
        cert, _ = rig.wait(rig.send_window(50.0))
        v = _values(cert)
        assert v["certified"] is True
        assert v["trusted"] is (not gate), v["reason"]
        assert ("error bound" in str(v["reason"])) is gate
    finally:
        rig.h.close()


def test_influence_gate_auto_is_on_with_a_calibration_file(tmp_path):
    """auto + calibration file: a 4-anchor window (nothing to leave out) is not trusted."""
    scene = range_scene(seed=2, n_anchors=4, noise=0.001)
    ids = scene.anchors.ids
    cal = write_range_calibration(
        tmp_path / "cal.yaml",
        RangeCalibration(bias={int(a): 0.0 for a in ids}, sigma={int(a): 0.01 for a in ids}),
    )
    for mode, trusted in (("never", True), ("auto", False)):
        rig = RangeRig(scene, tmp_path, calibration_file=str(cal), influence_gate=mode)
        try:
            cert, _ = rig.wait(rig.send_window(50.0))
            v = _values(cert)
            assert v["certified"] is True and v["trusted"] is trusted, v["reason"]
            assert ("leave none out" in str(v["reason"])) is not trusted
        finally:
            rig.h.close()


def test_subset_check_parameter_reaches_the_fix(tmp_path):
    """A room with two anchor ids swapped (test_range_swap): the consensus rejects two ranges
    and keeps a wrong subset 3.15 m off; ``subset_check`` never trusts it, the default
    (rejected) refuses it and says which subset explains the window elsewhere."""
    from test_range_swap import _swapped_room

    A, x, r = _swapped_room(0, 9)
    scene = RangeScene(x, PointMap(ids=np.arange(len(A)), points=A), r)
    for mode, trusted in (("never", True), ("rejected", False)):
        rig = RangeRig(scene, tmp_path, range_sigma=0.05, swap_check=False, subset_check=mode)
        try:
            cert, _ = rig.wait(rig.send_window(50.0))
            v = _values(cert)
            assert v["trusted"] is trusted, v["reason"]
            assert ("another subset" in str(v["reason"])) is (not trusted)
        finally:
            rig.h.close()
