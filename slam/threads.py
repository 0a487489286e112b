"""Open3D calls whose results must not depend on thread scheduling.

Open3D 0.20 parallelises with TBB: registration sums its per-point Jacobians in per-thread partial
sums whose grouping changes from run to run, so two identical ICP calls differ by ~1e-15 m, and the
pose graph, the maps and every metric built on them drift apart (measured: ATE ~1e-10 m apart
after 40 steps). One thread sums in a fixed order. The limit is process-wide in Open3D, so it is
held only for the duration of the call and the caller's limit is restored.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import open3d as o3d


@contextmanager
def single_threaded() -> Iterator[None]:
    """Run the enclosed Open3D calls on one thread (bit-identical results), then restore the limit."""
    previous = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(1)
    try:
        yield
    finally:
        o3d.utility.set_max_threads(previous)
