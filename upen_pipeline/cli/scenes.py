"""`upen-scenes` (`python -m upen_pipeline.cli.scenes`): look at simulator scenes from the command line.

    upen-scenes show test:3 --out scene.png
    upen-scenes show maps/office.yaml --out office.png --pose 1.0 2.0 0.0
    upen-scenes stats test --count 20

`show` draws the GT map (origin lower), a rendered depth image from a start pose in the largest room,
and the camera frustum on the map; `stats` prints the statistics real building floors are compared by
(free area, footprint, clutter, clearance, Manhattan share: p25 / median / p75) beside those of real
floors, and the generation time.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from tqdm import tqdm

from upen_pipeline.config import Config, load_config
from upen_pipeline.sim.catalog import load_scene, resolve_scenes
from upen_pipeline.sim.scene_stats import format_comparison, scene_statistics, summarize


def show(name: str, out: str, cfg: Config, pose: list[float] | None) -> None:
    import matplotlib.pyplot as plt

    from upen_pipeline.sim.renderer import DepthRenderer
    from upen_pipeline.viz import scene_figure, start_pose

    scene = load_scene(name, cfg.scene)
    pose = np.asarray(pose, dtype=float) if pose is not None else start_pose(scene, cfg.scene.gt_resolution,
                                                                             cfg.robot.radius)
    renderer = DepthRenderer(scene, cfg.sensor)
    fig = scene_figure(scene, cfg, pose, renderer.render(pose), renderer.K)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    print(f"wrote {out}")


def stats(spec: str, count: int | None, cfg: Config, per_scene: bool = False) -> None:
    """The real-floor statistics (`sim/scene_stats.py`) over the scenes, beside the real floors' ranges."""
    names = resolve_scenes(spec, count)
    if per_scene:
        print(f"{'scene':<24} {'free m2':>8} {'footprint':>9} {'rooms':>5} {'triangles':>9} {'gen ms':>7}")
    times, rows = [], []
    for name in tqdm(names, desc="scenes", unit="scene", disable=per_scene or len(names) < 5, leave=False):
        t0 = time.perf_counter()
        scene = load_scene(name, cfg.scene)
        times.append(time.perf_counter() - t0)
        gt, grid = scene.ground_truth(
            scene.grid_spec(cfg.scene.gt_resolution), cfg.mapping.obstacle_height, cfg.mapping.ceiling_cut
        )
        rows.append(scene_statistics(gt, grid.resolution))
        if per_scene:
            print(f"{scene.name:<24} {rows[-1]['free_area_m2']:8.1f} {rows[-1]['footprint_m2']:9.1f} "
                  f"{scene.num_rooms:5d} {len(scene.mesh_arrays()[1]):9d} {times[-1] * 1e3:7.1f}")
    print(format_comparison(summarize(rows), len(names)))
    print(f"{len(names)} scenes, generation time median {np.median(times) * 1e3:.1f} ms, "
          f"max {max(times) * 1e3:.1f} ms")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="upen-scenes", description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default=None, help="config YAML (a path or a packaged config name)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="config override, repeatable")
    sub = parser.add_subparsers(dest="command", required=True)
    p_show = sub.add_parser("show", help="GT map, depth image and camera frustum of one scene")
    p_show.add_argument("scene", help="split:index (e.g. test:3) or a floor-plan file")
    p_show.add_argument("--out", default="scene.png", help="output image (PNG)")
    p_show.add_argument("--pose", type=float, nargs=3, metavar=("X", "Y", "YAW"),
                        help="robot pose (m, m, rad)")
    p_stats = sub.add_parser("stats", help="how much the scenes look like real building floors")
    p_stats.add_argument("scenes", help="split (test), split:index, a floor-plan file or a glob")
    p_stats.add_argument("--count", type=int, default=None, help="first COUNT scenes of a split")
    p_stats.add_argument("--per-scene", action="store_true",
                         help="also one line per scene (free area, footprint, rooms, triangles, time)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = load_config(args.config, args.set)
        if args.command == "show":
            show(args.scene, args.out, cfg, args.pose)
        else:
            stats(args.scenes, args.count, cfg, args.per_scene)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
