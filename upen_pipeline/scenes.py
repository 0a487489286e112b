"""Look at simulator scenes from the command line.

    python -m upen_pipeline.scenes show test:3 --out scene.png
    python -m upen_pipeline.scenes show maps/office.yaml --out office.png --pose 1.0 2.0 0.0
    python -m upen_pipeline.scenes stats test --count 20

`show` draws the GT map (origin lower), a rendered depth image from a start pose in the largest room,
and the camera frustum on the map; `stats` prints free area, rooms, triangles and generation time.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from upen_pipeline.config import Config, load_config
from upen_pipeline.geometry import GridSpec
from upen_pipeline.sim.scene import FREE, Scene
from upen_pipeline.sim.scenes import load_scene, navigable_components, navigable_mask, resolve_scenes


def start_pose(scene: Scene, resolution: float = 0.05, radius: float = 0.18) -> np.ndarray:
    """A navigable pose in the largest room (a quarter of the way along its long axis), facing its centre.

    For imported plans without rooms: the most open navigable cell, facing the longest free view.
    """
    gt, spec = scene.ground_truth(scene.grid_spec(resolution))
    nav = navigable_mask(gt, resolution, radius)
    labels, n = navigable_components(nav)
    if n == 0:
        raise ValueError(f"scene '{scene.name}' has no navigable cell for a robot of radius {radius} m")
    largest = labels == np.argmax(np.bincount(labels.ravel())[1:]) + 1
    rooms = [r for r in scene.metadata.get("rooms", []) if r.get("kind") == "room"]
    xs, ys = spec.cell_centers()
    px, py = np.meshgrid(xs, ys)
    if rooms:
        x0, y0, x1, y1 = max(
            rooms, key=lambda r: (r["interior"][2] - r["interior"][0]) * (r["interior"][3] - r["interior"][1])
        )["interior"]
        centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
        along_x = (x1 - x0) >= (y1 - y0)
        target = (
            np.array([x0 + 0.25 * (x1 - x0), centre[1]])
            if along_x
            else np.array([centre[0], y0 + 0.25 * (y1 - y0)])
        )
        inside = (px >= x0) & (px <= x1) & (py >= y0) & (py <= y1)
        candidates = largest & inside if (largest & inside).any() else largest
        d2 = (px - target[0]) ** 2 + (py - target[1]) ** 2
        d2[~candidates] = np.inf
        r, c = np.unravel_index(np.argmin(d2), d2.shape)
        p = spec.cell_to_world(np.array([r, c]))
        to_centre = centre - p
        yaw = (
            np.arctan2(to_centre[1], to_centre[0])
            if np.hypot(*to_centre) > 0.3
            else (0.0 if along_x else np.pi / 2)
        )
        return np.array([p[0], p[1], yaw])
    from scipy import ndimage

    clearance = ndimage.distance_transform_edt(gt == FREE)
    clearance[~largest] = -1
    r, c = np.unravel_index(np.argmax(clearance), clearance.shape)
    p = spec.cell_to_world(np.array([r, c]))
    yaws = np.linspace(-np.pi, np.pi, 36, endpoint=False)
    return np.array([p[0], p[1], max(yaws, key=lambda a: _free_run(gt, spec, p, a))])


def _free_run(
    gt: np.ndarray, spec: GridSpec, p: np.ndarray, yaw: float, step: float = 0.05, limit: float = 10.0
) -> float:
    s = np.arange(0.0, limit, step)
    pts = p + s[:, None] * np.array([np.cos(yaw), np.sin(yaw)])
    rc = spec.world_to_cell(pts)
    ok = spec.contains(rc)
    blocked = ~ok
    blocked[ok] = gt[rc[ok, 0], rc[ok, 1]] != FREE
    return float(s[np.argmax(blocked)] if blocked.any() else limit)


def show(name: str, out: str, cfg: Config, pose: list[float] | None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    from upen_pipeline.camera import world_from_camera
    from upen_pipeline.sim.renderer import DepthRenderer

    scene = load_scene(name, cfg.scene)
    gt, spec = scene.ground_truth(
        scene.grid_spec(cfg.scene.gt_resolution), cfg.mapping.obstacle_height, cfg.mapping.ceiling_cut
    )
    pose = (
        np.asarray(pose, dtype=float)
        if pose is not None
        else start_pose(scene, cfg.scene.gt_resolution, cfg.robot.radius)
    )
    renderer = DepthRenderer(scene, cfg.sensor)
    depth = renderer.render(pose)

    fig, (ax_map, ax_depth) = plt.subplots(1, 2, figsize=(13, 6))
    x0, y0 = spec.origin_xy
    w, h = spec.extent_xy
    cmap = ListedColormap(["#d9d9d9", "#303030", "#ffffff"])  # unknown, occupied, free
    ax_map.imshow(
        gt,
        origin="lower",
        cmap=cmap,
        vmin=0,
        vmax=2,
        extent=[x0, x0 + w, y0, y0 + h],
        interpolation="nearest",
    )
    # Objects below the obstacle threshold are free in the GT: outline them.
    for kind, box in zip(scene.kinds, scene.boxes):
        if kind == "low":
            ax_map.add_patch(
                plt.Rectangle(
                    (box[0], box[1]), box[3] - box[0], box[4] - box[1], fill=False, ec="tab:orange", lw=0.8
                )
            )
    # Frustum: the HFOV wedge out to the sensor range, and where the middle image row hits.
    half = np.deg2rad(cfg.sensor.hfov_deg) / 2
    for side in (-half, half):
        a = pose[2] + side
        ax_map.plot(
            [pose[0], pose[0] + cfg.sensor.max_depth * np.cos(a)],
            [pose[1], pose[1] + cfg.sensor.max_depth * np.sin(a)],
            "b-",
            lw=1,
        )
    arc = pose[2] + np.linspace(-half, half, 50)
    ax_map.plot(
        pose[0] + cfg.mapping.proj_max_depth * np.cos(arc),
        pose[1] + cfg.mapping.proj_max_depth * np.sin(arc),
        "b--",
        lw=1,
    )
    v = depth.shape[0] // 2
    row = depth[v]
    u = np.arange(depth.shape[1]) + 0.5
    K = renderer.K
    cam = np.stack(
        [
            (u - K[0, 2]) / K[0, 0] * row,
            np.full_like(row, (v + 0.5 - K[1, 2]) / K[1, 1]) * row,
            row,
            np.ones_like(row),
        ]
    )
    hits = (world_from_camera(pose, cfg.sensor.camera_height) @ cam)[:2, row > 0]
    ax_map.plot(hits[0], hits[1], ".", color="tab:red", ms=2, label="depth, middle row")
    ax_map.plot(*pose[:2], "o", color="tab:blue")
    ax_map.set_xlim(x0, x0 + w)
    ax_map.set_ylim(y0, y0 + h)
    ax_map.set_aspect("equal")
    ax_map.legend(loc="upper right", fontsize=8)
    free_m2 = float((gt == FREE).sum() * spec.cell_area)
    ax_map.set_title(
        f"{scene.name}: {scene.num_rooms} rooms, {free_m2:.0f} m² free, pose ({pose[0]:.2f}, {pose[1]:.2f}, {np.rad2deg(pose[2]):.0f}°)"
    )
    im = ax_depth.imshow(np.where(depth > 0, depth, np.nan), cmap="viridis")
    fig.colorbar(im, ax=ax_depth, label="z-depth (m)")
    ax_depth.set_title(f"depth {depth.shape[1]}x{depth.shape[0]}, HFOV {cfg.sensor.hfov_deg:.0f}°")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    print(f"wrote {out}")


def stats(spec: str, count: int | None, cfg: Config) -> None:
    names = resolve_scenes(spec, count)
    print(f"{'scene':<24} {'free m2':>8} {'rooms':>5} {'triangles':>9} {'gen ms':>7}")
    times = []
    for name in names:
        t0 = time.perf_counter()
        scene = load_scene(name, cfg.scene)
        dt = time.perf_counter() - t0
        times.append(dt)
        gt, grid = scene.ground_truth(
            scene.grid_spec(cfg.scene.gt_resolution), cfg.mapping.obstacle_height, cfg.mapping.ceiling_cut
        )
        free_m2 = float((gt == FREE).sum() * grid.cell_area)
        print(
            f"{scene.name:<24} {free_m2:8.1f} {scene.num_rooms:5d} {len(scene.mesh_arrays()[1]):9d} {dt * 1e3:7.1f}"
        )
    print(
        f"{len(names)} scenes, generation time median {np.median(times) * 1e3:.1f} ms, max {max(times) * 1e3:.1f} ms"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m upen_pipeline.scenes", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("--config", default=None, help="config YAML (path or name in configs/)")
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="config override, repeatable"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p_show = sub.add_parser("show", help="GT map, depth image and camera frustum of one scene")
    p_show.add_argument("scene", help="split:index (e.g. test:3) or a floor-plan file")
    p_show.add_argument("--out", default="scene.png", help="output image (PNG)")
    p_show.add_argument(
        "--pose", type=float, nargs=3, metavar=("X", "Y", "YAW"), help="robot pose (m, m, rad)"
    )
    p_stats = sub.add_parser("stats", help="free area, rooms, triangles, generation time per scene")
    p_stats.add_argument("scenes", help="split (test), split:index, a floor-plan file or a glob")
    p_stats.add_argument("--count", type=int, default=None, help="first COUNT scenes of a split")
    args = parser.parse_args(argv)
    try:
        cfg = load_config(args.config, args.set)
        if args.command == "show":
            show(args.scene, args.out, cfg, args.pose)
        else:
            stats(args.scenes, args.count, cfg)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
