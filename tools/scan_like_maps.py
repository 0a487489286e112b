"""Write embedded scenes as ROS maps, as drawn and as a scan's cross-section would show them.

    python tools/scan_like_maps.py OUT --scenes test --count 10

OUT/clean/NAME.yaml is the scene's GT grid as it is; OUT/scan/NAME.yaml the same floor as a map cut
from a scan: gaps of 0.4-1 m in the outer walls (windows, glass, missing returns) onto the unknown
outside, ragged edges (each cell on an obstacle border flips with p = 0.3) and small speckle
obstacles (1-2 cells, about one per 2 m^2 of floor). Run both through `upen-run --scenes
'OUT/scan/*.yaml'` to see what imported real floor plans cost a method, on floors whose clean form
the embedded results already describe. The perturbation is seeded by the scene index.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from PIL import Image
from scipy import ndimage

from upen_pipeline.geometry import GridSpec
from upen_pipeline.map_classes import FREE, OCCUPIED, UNKNOWN
from upen_pipeline.sim.catalog import load_scene

CROSS = ndimage.generate_binary_structure(2, 1)
FREE_PIXEL, OCCUPIED_PIXEL, UNKNOWN_PIXEL = 254, 0, 205  # map_server's trinary image values


def write_ros_map(grid: np.ndarray, spec: GridSpec, path: Path) -> None:
    """`grid` (row = y) as a trinary ROS map: PATH (YAML) beside PATH with suffix .pgm."""
    image = np.full(grid.shape, UNKNOWN_PIXEL, np.uint8)
    image[grid == FREE], image[grid == OCCUPIED] = FREE_PIXEL, OCCUPIED_PIXEL
    Image.fromarray(np.flipud(image)).save(path.with_suffix(".pgm"))  # image row 0 is the top
    path.write_text(f"image: {path.with_suffix('.pgm').name}\nresolution: {spec.resolution}\n"
                    f"origin: [{spec.origin_xy[0]}, {spec.origin_xy[1]}, 0.0]\nnegate: 0\n"
                    "occupied_thresh: 0.65\nfree_thresh: 0.196\n")


def scan_like(grid: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """`grid` with wall gaps onto the outside, ragged obstacle edges and speckle (see the module)."""
    out = grid.copy()
    outer = (grid == OCCUPIED) & ndimage.binary_dilation(grid == UNKNOWN, CROSS, iterations=6)
    cells = np.argwhere(outer)
    for _ in range(int(rng.integers(3, 7))):
        r, c = cells[rng.integers(len(cells))]
        half = int(rng.integers(4, 10))  # cells: a gap of 0.4-1.0 m at 5 cm
        window = (slice(max(r - half, 0), r + half + 1), slice(max(c - half, 0), c + half + 1))
        out[window][outer[window]] = FREE
    occupied, free = out == OCCUPIED, out == FREE
    flips = rng.random(out.shape) < 0.3
    out[occupied & ndimage.binary_dilation(free, CROSS) & flips] = FREE
    out[free & ndimage.binary_dilation(occupied, CROSS) & (rng.random(out.shape) < 0.3)] = OCCUPIED
    floor = np.argwhere(out == FREE)
    for r, c in floor[rng.choice(len(floor), len(floor) // 800, replace=False)]:  # 1 per 2 m^2 at 5 cm
        size = int(rng.integers(1, 3))
        out[r:r + size, c:c + size] = OCCUPIED
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--scenes", default="test", help="an embedded split")
    parser.add_argument("--count", type=int, default=10)
    parser.add_argument("--resolution", type=float, default=0.05)
    args = parser.parse_args(argv)
    for kind in ("clean", "scan"):
        (args.out / kind).mkdir(parents=True, exist_ok=True)
    for index in range(args.count):
        scene = load_scene(f"{args.scenes}:{index}")
        grid, spec = scene.ground_truth(scene.grid_spec(args.resolution))
        name = f"{args.scenes}{index:02d}.yaml"
        write_ros_map(grid, spec, args.out / "clean" / name)
        write_ros_map(scan_like(grid, np.random.default_rng(index)), spec, args.out / "scan" / name)
        print(f"{args.scenes}:{index} -> {args.out / 'scan' / name}")


if __name__ == "__main__":
    main()
