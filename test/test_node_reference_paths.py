"""The stereo node's shipped per-pose paths against its reference paths, message for message.

Shipped: the keypoint cloud read from its CDR bytes, the pixel-space check in one compiled call,
the certificate written as CDR bytes. Reference (``benchmarks.profile_node.reference_paths``):
rclpy deserialisation, the step-wise pixel-space check, a fresh certificate per pose. The same
serialised inputs (good, noisy, one gross outlier, far, a NaN pixel, an unknown id, a duplicate
id, too few landmarks; float32 and float64 clouds) go through one node on each; every
certificate (minus its timings) and every published pose must be the same bytes.
"""

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from node_harness import NodeHarness
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message

from autotight_ros.nodes.stereo_localizer import StereoLocalizerNode
from autotight_ros.types import PointMap
from benchmarks.instances import stereo_instances
from benchmarks.profile_node import reference_paths
from msg_adapters.keypoints import cloud_from_keypoints
from msg_adapters.maps import save_point_map_yaml
from msg_adapters.stamps import sec_to_stamp


def _frames(rng, insts):
    ids_all, points, frames, offset = [], [], [], 0
    for inst in insts:
        n = len(inst.meas.landmarks)
        ids = offset + np.arange(n)
        offset += n
        ids_all.append(ids)
        points.append(inst.meas.landmarks)
        px = np.asarray(inst.pixels, dtype=float)
        noisy = px + rng.normal(0.0, 4.0, px.shape)
        outlier = px.copy()
        outlier[rng.integers(n)] += rng.normal(0.0, 40.0, 4)
        far = px.copy()
        far[:, 2] = far[:, 0] - rng.uniform(0.01, 0.5, n)
        nan = px.copy()
        nan[0, 1] = np.nan
        frames += [(ids, px), (ids, noisy), (ids, outlier), (ids, far), (ids, nan)]
        frames.append((np.concatenate([ids[:-1], [10**6]]), px))
        frames.append((np.concatenate([ids[:-1], ids[:1]]), px))
        frames.append((ids[:2], px[:2]))
    return PointMap(ids=np.concatenate(ids_all), points=np.concatenate(points)), frames


def _outputs(map_file, camera, raws, reference: bool):
    params = {
        "map_file": str(map_file),
        **{k: float(getattr(camera, k)) for k in ("fu", "fv", "cu", "cv", "baseline")},
        "pixel_sigma_u": float(camera.sigma_u),
        "pixel_sigma_v": float(camera.sigma_v),
        "publish_untrusted": True,
    }
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    certificates, poses = [], []
    with NodeHarness(StereoLocalizerNode, parameter_overrides=overrides) as h:
        node = h.node
        for pub, store in ((node.certificate_pub, certificates), (node.pose_pub, poses)):
            real = pub.publish

            def publish(msg, real=real, store=store):
                store.append(msg if store is certificates else serialize_message(msg))
                if store is certificates:  # what a subscriber gets, timings left out
                    got = msg  # the shipped path sends CDR bytes: what a subscriber decodes
                    if isinstance(got, bytes):
                        got = deserialize_message(got, DiagnosticArray)
                    status = got.status[0]
                    store[-1] = (
                        status.level,
                        status.message,
                        [(kv.key, kv.value) for kv in status.values if not kv.key.endswith("_ms")],
                    )
                real(msg)

            pub.publish = publish
        if reference:
            with reference_paths():
                for raw in raws:
                    node._solve_now(raw)
        else:
            for raw in raws:
                node._solve_now(raw)
    return certificates, poses


def test_shipped_paths_publish_what_the_reference_paths_publish(tmp_path):
    rng = np.random.default_rng(7)
    insts = stereo_instances(11, 8, 20) + stereo_instances(12, 4, 6) + stereo_instances(13, 4, 4)
    point_map, frames = _frames(rng, insts)
    map_file = tmp_path / "landmarks.yaml"
    save_point_map_yaml(point_map, map_file)
    raws = []
    for k, (ids, px) in enumerate(frames):
        cloud = cloud_from_keypoints(ids, px, float_type=(np.float64, np.float32)[k % 2])
        cloud.header.stamp = sec_to_stamp(1.0 + 1e-3 * k)
        raws.append(serialize_message(cloud))
    ref_certs, ref_poses = _outputs(map_file, insts[0].camera, raws, reference=True)
    certs, poses = _outputs(map_file, insts[0].camera, raws, reference=False)
    assert len(ref_certs) == len(frames) and len(ref_poses) > len(frames) // 3
    assert certs == ref_certs
    assert poses == ref_poses
    certified = sum(("certified", "true") in values for _, _, values in certs)
    assert certified > len(frames) // 3  # the comparison covered certified poses, not rejects
