import numpy as np

from upen_pipeline.geometry import GridSpec
from upen_pipeline.policies.bump_marks import BumpMarks

SPEC = GridSpec(origin_xy=(-1.5, -1.5), resolution=0.05, shape=(60, 60))


def test_a_mark_covers_its_square_and_expires_after_its_lifetime():
    marks = BumpMarks(SPEC, radius_m=0.08, lifetime=5)
    marks.mark([0.0, 0.0], step=10)
    rc = SPEC.world_to_cell(np.array([0.0, 0.0]))
    alive = marks.mask(14)
    assert alive[rc[0], rc[1]] and alive.sum() == (2 * 2 + 1) ** 2  # 0.08 m: 2 cells either side
    assert not marks.mask(15).any()


def test_a_window_reads_the_same_marks_as_the_whole_map():
    marks = BumpMarks(SPEC, radius_m=0.08, lifetime=50)
    for xy in ([0.0, 0.0], [1.45, 1.45], [-1.5, 0.3]):  # the last two clipped at the map's edge
        marks.mark(xy, step=0)
    whole = marks.mask(1)
    rows, cols = slice(20, 60), slice(5, 58)
    np.testing.assert_array_equal(marks.mask(1, rows, cols), whole[rows, cols])
