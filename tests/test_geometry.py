import numpy as np
import pytest

from slam import se2
from upen_pipeline.camera import intrinsics, world_from_camera
from upen_pipeline.geometry import GridSpec, between, compose, transform_points, wrap_angle


def test_wrap_angle_range():
    a = wrap_angle(np.linspace(-10, 10, 1001))
    assert np.all(a > -np.pi) and np.all(a <= np.pi)
    assert wrap_angle(-np.pi) == pytest.approx(np.pi)
    assert wrap_angle(3 * np.pi / 2) == pytest.approx(-np.pi / 2)


def test_wrap_angle_convention_at_the_boundaries():
    # (-pi, pi]: both ends of the circle come out as +pi, scalars stay Python floats.
    for angle in (np.pi, -np.pi, 3 * np.pi, -3 * np.pi):
        assert wrap_angle(angle) == np.pi and type(wrap_angle(angle)) is float
    assert wrap_angle(0.0) == 0.0 and wrap_angle(2 * np.pi) == 0.0
    just_above = np.nextafter(-np.pi, 0.0)
    assert wrap_angle(just_above) == just_above  # already inside the range: unchanged
    arr = wrap_angle(np.array([[-np.pi, np.pi], [7.0, -7.0]]))
    assert arr.shape == (2, 2) and arr[0, 0] == np.pi and arr[0, 1] == np.pi
    np.testing.assert_allclose(arr[1], [7.0 - 2 * np.pi, -7.0 + 2 * np.pi], atol=1e-15)
    # mod(a + pi, 2 pi) - pi, bit for bit
    a = np.random.default_rng(2).uniform(-30.0, 30.0, 1000)
    assert np.array_equal(wrap_angle(a), np.mod(a + np.pi, 2 * np.pi) - np.pi)


def test_product_pose_maths_is_the_slam_library_one():
    assert wrap_angle is se2.wrap and compose is se2.compose and between is se2.between
    assert transform_points is se2.transform_points
    # Lists, tuples and float32 are read as float64.
    p32 = np.array([1.0, 2.0, 0.3], dtype=np.float32)
    out = compose(p32, (1, 0, 0))
    assert out.dtype == np.float64
    np.testing.assert_array_equal(out, compose(p32.astype(np.float64), [1.0, 0.0, 0.0]))
    assert compose([0.0, 0.0, 3.0], [0.0, 0.0, 3.0])[2] == wrap_angle(6.0)


def test_compose_uses_the_agent_frame():
    # Facing +y, moving 1 m forward goes +y in the world, not +x (the authors' frame bug).
    p = compose([1.0, 2.0, np.pi / 2], [1.0, 0.0, 0.0])
    np.testing.assert_allclose(p, [1.0, 3.0, np.pi / 2], atol=1e-12)


def test_between_inverts_compose():
    rng = np.random.default_rng(0)
    for _ in range(100):
        a = rng.uniform([-5, -5, -np.pi], [5, 5, np.pi])
        d = rng.uniform([-1, -1, -np.pi], [1, 1, np.pi])
        np.testing.assert_allclose(between(a, compose(a, d)), d, atol=1e-9)


def test_transform_points_matches_compose():
    pose = np.array([0.5, -1.0, 0.3])
    pts = np.array([[1.0, 0.0], [0.0, 2.0]])
    world = transform_points(pose, pts)
    np.testing.assert_allclose(world[1], compose(pose, [0.0, 2.0, 0.0])[:2])


def test_world_cell_round_trip_within_half_a_cell():
    spec = GridSpec((-3.2, 1.7), 0.05, (400, 300))
    rng = np.random.default_rng(1)
    xy = rng.uniform([-3.2, 1.7], [-3.2 + 15, 1.7 + 20], size=(1000, 2))
    back = spec.cell_to_world(spec.world_to_cell(xy))
    assert np.abs(back - xy).max() <= 0.025 + 1e-12
    assert spec.contains(spec.world_to_cell(xy)).all()


def test_centered_grid_puts_the_agent_at_the_centre_cell():
    spec = GridSpec.centered((160, 160), 0.05)
    np.testing.assert_array_equal(spec.world_to_cell([0.0, 0.0]), [80, 80])
    np.testing.assert_allclose(spec.cell_to_world([80, 80]), [0.0, 0.0], atol=1e-12)
    np.testing.assert_array_equal(spec.world_to_cell([1.0, 0.0]), [80, 100])  # forward = +col


def test_bad_grid_spec():
    with pytest.raises(ValueError, match="resolution"):
        GridSpec((0, 0), 0.0, (10, 10))
    with pytest.raises(ValueError, match="shape"):
        GridSpec((0, 0), 0.05, (10, 0))


def test_camera_looks_along_the_heading():
    T = world_from_camera([1.0, 2.0, np.pi / 2], 1.25)
    np.testing.assert_allclose(T[:3, 2], [0, 1, 0], atol=1e-12)  # optical axis = heading
    np.testing.assert_allclose(T[:3, 1], [0, 0, -1], atol=1e-12)  # image down = world down
    np.testing.assert_allclose(T[:3, 3], [1.0, 2.0, 1.25])
    K = intrinsics(256, 256, 90.0)
    assert K[0, 0] == pytest.approx(128.0) and K[0, 2] == 128.0
