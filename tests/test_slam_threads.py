"""Registration is bit-reproducible: Open3D runs it on one thread, and the caller's thread limit survives."""

import numpy as np
import open3d as o3d
import pytest

from slam import se2
from slam.icp import IcpConfig, depth_to_cloud, register
from slam.threads import single_threaded


def noisy_clouds(rig, scene):
    """(source, target) of a 0.2 m / 6 deg move in the box room, depth with 1 % multiplicative noise."""
    rng = np.random.default_rng(0)
    pose_a = np.array([2.0, 3.2, 0.2])
    out = []
    for pose in (se2.compose(pose_a, np.array([0.2, -0.05, np.deg2rad(6.0)])), pose_a):
        depth = rig.render(scene, pose)
        depth *= (1.0 + 0.01 * rng.standard_normal(depth.shape)).astype(np.float32)
        out.append(depth_to_cloud(depth, rig.K, rig.camera_height, min_depth=0.1, max_depth=6.0))
    return out


@pytest.mark.parametrize("method", ["generalized", "point_to_plane"])
def test_the_same_registration_gives_bit_identical_results(box_rig, box_room, method):
    # With Open3D's default threads, 29 of 30 repeats of this registration differed (by ~1e-15 m).
    source, target = noisy_clouds(box_rig, box_room)
    init = np.array([0.23, -0.07, np.deg2rad(6.5)])
    results = [register(source, target, init, IcpConfig(method=method)) for _ in range(12)]
    assert results[0].ok
    assert len({r.delta.tobytes() for r in results}) == 1
    assert len({r.information.tobytes() for r in results}) == 1


def test_the_callers_thread_limit_is_restored_even_after_an_error():
    before = o3d.utility.get_max_threads()
    try:
        o3d.utility.set_max_threads(2)
        with single_threaded():
            assert o3d.utility.get_max_threads() == 1
        assert o3d.utility.get_max_threads() == 2
        with pytest.raises(RuntimeError), single_threaded():
            raise RuntimeError("inside")
        assert o3d.utility.get_max_threads() == 2
    finally:
        o3d.utility.set_max_threads(before)
