"""Map-frame code: world<->cell, egocentric layout, rotated crops and pastes."""

import numpy as np
import pytest

from upen_pipeline.geometry import GridSpec
from upen_pipeline.mapping.grid import crop, ego_spec, footprint_window, paste_window, window_spec


def smooth_pattern(h, w, channels=2):
    r, c = np.mgrid[0:h, 0:w].astype(float)
    return np.stack(
        [np.sin(r / 9.0) + np.cos(c / 7.0) + 0.01 * r + 0.02 * k for k in range(channels)]
    ).astype(np.float32)


def test_world_cell_world_within_half_a_cell():
    rng = np.random.default_rng(0)
    spec = GridSpec((-3.2, 1.7), 0.05, (120, 90))
    xy = rng.uniform([-3.2, 1.7], [-3.2 + 4.5, 1.7 + 6.0], size=(1000, 2))
    back = spec.cell_to_world(spec.world_to_cell(xy))
    assert np.all(np.abs(back - xy) <= 0.025 + 1e-12)


def test_ego_layout_agent_at_centre_cell_facing_plus_col():
    spec = ego_spec((160, 160), 0.05)
    assert np.allclose(spec.cell_to_world([80, 80]), [0.0, 0.0])
    assert np.allclose(spec.cell_to_world([80, 81]), [0.05, 0.0])  # +col = forward (agent x)
    assert np.allclose(spec.cell_to_world([81, 80]), [0.0, 0.05])  # +row = left (agent y)
    odd = ego_spec((41, 41), 0.1)
    assert np.allclose(odd.cell_to_world([20, 20]), [0.0, 0.0])


def test_crop_matches_hand_lookup():
    spec = GridSpec((0.0, 0.0), 0.1, (20, 30))
    r, c = np.mgrid[0:20, 0:30]
    G = (100 * r + c).astype(np.float32)[None]
    x, y = spec.cell_to_world([5, 7])  # agent on the centre of global cell (5, 7)
    for order in (0, 1):
        ego = crop(G, spec, (x, y, 0.0), (5, 5), order=order)[0]
        assert ego[2, 2] == pytest.approx(507, abs=1e-3)  # the agent's own cell
        assert ego[2, 3] == pytest.approx(508, abs=1e-3)  # one ahead = +x
        assert ego[3, 2] == pytest.approx(607, abs=1e-3)  # one to the left = +y
        ego = crop(G, spec, (x, y, np.pi / 2), (5, 5), order=order)[0]
        assert ego[2, 3] == pytest.approx(607, abs=1e-3)  # facing +y: ahead = +y
        assert ego[3, 2] == pytest.approx(506, abs=1e-3)  # left = -x
        assert ego[2, 4] == pytest.approx(707, abs=1e-3)
    # Half-way between two columns, bilinear gives the mean; nearest the containing cell.
    half = crop(G, spec, (x + 0.05, y, 0.0), (1, 1), order=1)[0, 0, 0]
    assert half == pytest.approx(507.5, abs=1e-3)
    assert crop(G, spec, (x + 0.04, y, 0.0), (1, 1), order=0)[0, 0, 0] == 507


def test_crop_fill_outside_is_per_channel():
    spec = GridSpec((0.0, 0.0), 0.1, (10, 10))
    G = np.zeros((3, 10, 10), dtype=np.float32)
    G[2] = 1.0  # everything free inside
    ego = crop(G, spec, (0.05, 0.05, 0.0), (5, 5), order=1, fill=(1.0, 0.0, 0.0))
    assert np.allclose(ego[:, 2, 2], [0, 0, 1])  # the corner cell of the map
    assert np.allclose(ego[:, 0, 0], [1, 0, 0])  # behind-right of the corner: outside -> fill
    assert np.allclose(ego.sum(axis=0), 1.0, atol=1e-6)  # the bilinear edge mixes fill and map
    with pytest.raises(ValueError, match="fill"):
        crop(G, spec, (0.5, 0.5, 0.0), (5, 5), fill=(1.0, 0.0))


def test_ninety_degree_turn_rotates_exactly():
    spec = GridSpec((0.0, 0.0), 0.05, (64, 64))
    rng = np.random.default_rng(1)
    G = rng.random((2, 64, 64)).astype(np.float32)
    x, y = spec.cell_to_world([30, 33])
    for order in (0, 1):
        c0 = crop(G, spec, (x, y, 0.0), (21, 21), order=order)
        c90 = crop(G, spec, (x, y, np.pi / 2), (21, 21), order=order)
        c180 = crop(G, spec, (x, y, np.pi), (21, 21), order=order)
        tol = 0 if order == 0 else 1e-5
        assert np.allclose(c90, np.rot90(c0, 1, axes=(1, 2)), atol=tol, rtol=0)
        assert np.allclose(c180, np.rot90(c0, 2, axes=(1, 2)), atol=tol, rtol=0)
    # Even crops: the agent is off the geometric centre by half a cell, so the rotation shifts by one.
    e0 = crop(G, spec, (x, y, 0.0), (20, 20), order=0)
    e90 = crop(G, spec, (x, y, np.pi / 2), (20, 20), order=0)
    assert np.array_equal(e90[:, 1:, :], np.rot90(e0, 1, axes=(1, 2))[:, :-1, :])


def test_batched_crop_equals_member_crops():
    spec = GridSpec((-1.0, -1.0), 0.05, (50, 60))
    rng = np.random.default_rng(2)
    G = rng.random((4, 3, 50, 60)).astype(np.float32)
    pose = (0.3, 0.2, 0.7)
    batched = crop(G, spec, pose, (15, 17), fill=(1, 0, 0))
    assert batched.shape == (4, 3, 15, 17)
    for i in range(4):
        assert np.allclose(batched[i], crop(G[i], spec, pose, (15, 17), fill=(1, 0, 0)))


@pytest.mark.parametrize("yaw", [0.0, np.pi / 2, -np.pi / 2])
def test_paste_then_crop_nearest_is_exact_at_right_angles(yaw):
    spec = GridSpec((-5.0, -5.0), 0.05, (200, 200))
    patch = smooth_pattern(31, 40)
    pose = (0.313, -0.171, yaw)  # deliberately not on a cell centre
    rows, cols, resampled, valid = paste_window(patch, pose, spec, order=0)
    G = np.zeros((2, 200, 200), dtype=np.float32)
    G[:, rows, cols] = resampled
    back = crop(G, spec, pose, (31, 40), order=0)
    assert np.array_equal(back, patch)
    assert valid.sum() == 31 * 40


def test_paste_then_crop_bilinear_small_error_away_from_borders():
    spec = GridSpec((-5.0, -5.0), 0.05, (200, 200))
    patch = smooth_pattern(41, 41)
    pose = (0.21, 0.37, 0.5236)  # 30 degrees
    rows, cols, resampled, _ = paste_window(patch, pose, spec, order=1)
    G = np.zeros((2, 200, 200), dtype=np.float32)
    G[:, rows, cols] = resampled
    back = crop(G, spec, pose, (41, 41), order=1)
    inner = (slice(None), slice(3, -3), slice(3, -3))
    # Two bilinear passes on a pattern with per-cell slope <= ~0.15: error well below one step.
    assert np.max(np.abs(back[inner] - patch[inner])) < 0.02
    assert np.max(np.abs(back[inner] - patch[inner])) > 0  # really resampled, not copied


def test_paste_window_footprint_and_valid_area():
    spec = GridSpec((0.0, 0.0), 0.1, (100, 100))
    patch = np.ones((1, 20, 30), dtype=np.float32)
    rows, cols, resampled, valid = paste_window(patch, (5.0, 5.0, np.pi / 4), spec)
    assert resampled.shape[1:] == valid.shape == (rows.stop - rows.start, cols.stop - cols.start)
    assert abs(valid.sum() - 600) < 0.05 * 600  # rotated rectangle covers ~its own area
    assert np.allclose(resampled[0][valid], 1, atol=1e-6) and np.all(resampled[0][~valid] == 0)
    # At 0 degrees the window is exactly the patch's cells.
    x, y = spec.cell_to_world([40, 50])
    rows, cols, _, valid = paste_window(patch, (x, y, 0.0), spec)
    assert (rows, cols) == (slice(30, 50), slice(35, 65)) and valid.all()
    # Clipped at the map border, and empty entirely outside.
    rows, cols, _, valid = paste_window(patch, (0.0, 0.0, 0.0), spec)
    assert rows.start == 0 and cols.start == 0 and valid.shape == (10, 15)
    rows, cols, resampled, valid = paste_window(patch, (-50.0, -50.0, 0.0), spec)
    assert rows.stop == rows.start and resampled.shape == (1, 0, 0) and not valid.any()


def test_window_spec_and_footprint_pad():
    spec = GridSpec((1.0, 2.0), 0.5, (10, 12))
    sub = window_spec(spec, slice(2, 5), slice(3, 9))
    assert sub.shape == (3, 6) and sub.origin_xy == (2.5, 3.0)
    assert np.allclose(sub.cell_to_world([0, 0]), spec.cell_to_world([2, 3]))
    x, y = spec.cell_to_world([5, 6])
    assert footprint_window((x, y, 0.0), (3, 3), spec, pad=1) == (slice(3, 8), slice(4, 9))


def test_bad_inputs_raise_clear_errors():
    spec = GridSpec((0.0, 0.0), 0.1, (10, 10))
    with pytest.raises(ValueError, match="global_map"):
        crop(np.zeros((10, 10)), spec, (0, 0, 0), (3, 3))
    with pytest.raises(ValueError, match="does not match"):
        crop(np.zeros((1, 9, 10)), spec, (0, 0, 0), (3, 3))
    with pytest.raises(ValueError, match="pose"):
        crop(np.zeros((1, 10, 10)), spec, (0, np.nan, 0), (3, 3))
    with pytest.raises(ValueError, match="order"):
        crop(np.zeros((1, 10, 10)), spec, (0.5, 0.5, 0), (3, 3), order=3)
    with pytest.raises(ValueError, match="patch"):
        paste_window(np.zeros((4, 4)), (0, 0, 0), spec)
