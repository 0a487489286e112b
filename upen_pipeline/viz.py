"""Top-down figures: an episode (GT, observed map, predicted mean, uncertainty, trajectory, candidates)
and a scene (GT map, a rendered depth image and the camera frustum).

Episode figures are drawn in the agent's map frame (start pose at the origin, facing +x); the GT is
resampled into that frame through the true start pose, for display only. Scene figures are drawn in
the scene's world frame.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib import patheffects
from matplotlib.colors import ListedColormap, PowerNorm
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from upen_pipeline.camera import world_from_camera
from upen_pipeline.config import Config
from upen_pipeline.geometry import GridSpec, between
from upen_pipeline.map_classes import FREE
from upen_pipeline.mapping.grid import resample_to

UNKNOWN_GREY = "#d9d9d9"  # never observed nor predicted, in every panel
VOID_COLOUR = "#9ecae1"  # predicted outside the building (the void class): neither free nor worth exploring
CLASS_COLOURS = ListedColormap([UNKNOWN_GREY, "#303030", "#ffffff"])  # unknown, occupied, free
# Member variance of P(occupied) is drawn on a fixed 0..VARIANCE_MAX scale so figures compare; 0.25 is
# the variance of members split evenly between 0 and 1 (the unbiased estimate can exceed it: clipped).
# The scale is a square root (colour linear in the standard deviation): most predicted cells hold
# variances of 0.001-0.04, which a linear 0..0.25 scale would paint all black.
VARIANCE_MAX = 0.25
STYLE = {  # what every panel draws, and the legend under the figure
    "true": {"color": "#d62728", "lw": 1.6, "ls": "-", "label": "trajectory (true)"},
    "estimate": {"color": "#17becf", "lw": 1.2, "ls": "--", "label": "trajectory (estimated)"},
    "candidates": {"color": "#b0b0b0", "lw": 0.7, "ls": "-", "label": "candidate paths"},
    "path": {"color": "#ff7f0e", "lw": 2.0, "ls": "-", "label": "chosen path"},
    "stg": {"color": "#ff7f0e", "marker": "*", "ms": 13, "ls": "none", "mec": "black", "mew": 0.6,
            "label": "short-term goal"},
    "goal": {"color": "#e377c2", "marker": "X", "ms": 10, "ls": "none", "mec": "black", "mew": 0.6,
             "label": "goal"},
    "agent": {"color": "#17becf", "marker": "o", "ms": 6, "ls": "none", "mec": "black", "mew": 0.6,
              "label": "agent (estimated pose)"},
}


def _extent(spec, rows: slice, cols: slice):
    x0 = spec.origin_xy[0] + cols.start * spec.resolution
    y0 = spec.origin_xy[1] + rows.start * spec.resolution
    res = spec.resolution
    return (x0, x0 + (cols.stop - cols.start) * res, y0, y0 + (rows.stop - rows.start) * res)


def _view(known: np.ndarray, margin: int = 20) -> tuple[slice, slice]:
    rows, cols = np.nonzero(known)
    if len(rows) == 0:
        h, w = known.shape
        return slice(h // 2 - 40, h // 2 + 40), slice(w // 2 - 40, w // 2 + 40)
    h, w = known.shape  # clipped to the map: every layer is then read on the same window
    return (slice(max(rows.min() - margin, 0), min(rows.max() + margin + 1, h)),
            slice(max(cols.min() - margin, 0), min(cols.max() + margin + 1, w)))


def _agent_layers(agent, window):
    """Belief P(occupied) and member variance over `window`, masked where nothing is known (variance
    None without an ensemble of at least two members)."""
    mapper = agent.mapper
    known = mapper.observed.observed[window]
    maps = mapper.maps
    if maps is None:
        belief, variance = mapper.observed.probabilities(window)[1], None
    else:
        known = known | maps.predicted[window]
        if maps.members > 1:
            mean, variance = maps.mean_and_variance(window)
            belief = mean[1]
        else:
            belief, variance = maps.mean(window)[1], None
    masked = [None if layer is None else np.ma.masked_array(layer, ~known) for layer in (belief, variance)]
    return masked[0], masked[1]


def _void(agent, window) -> np.ndarray | None:
    """Cells the ensemble calls outside the building (predicted, unobserved, likeliest class void)."""
    maps = agent.mapper.maps
    if maps is None:
        return None
    return agent.mapper.view(window).void


def _colour_map(name: str):
    return matplotlib.colormaps[name].with_extremes(bad=UNKNOWN_GREY)


def render_panels(agent, truth, title: str = ""):
    """A matplotlib figure with four panels on one extent; the caller saves or rasterises it."""
    spec = agent.spec
    gt_local = resample_to(truth.gt_map, truth.spec, spec, between(truth.start_pose, np.zeros(3)))
    rows, cols = _view(gt_local > 0)
    ext = _extent(spec, rows, cols)
    belief, variance = _agent_layers(agent, (rows, cols))
    fig, axes = plt.subplots(1, 4, figsize=(17, 5.2), constrained_layout=True)
    ax_gt, ax_observed, ax_belief, ax_variance = axes
    show = {"origin": "lower", "extent": ext, "interpolation": "nearest"}
    classes = {"cmap": CLASS_COLOURS, "vmin": 0, "vmax": 2, **show}
    ax_gt.imshow(gt_local[rows, cols], **classes)
    ax_observed.imshow(agent.mapper.observed.classes((rows, cols)), **classes)
    image = ax_belief.imshow(belief, cmap=_colour_map("viridis"), vmin=0.0, vmax=1.0, **show)
    fig.colorbar(image, ax=ax_belief, shrink=0.8, label="P(occupied)")
    if variance is not None:
        norm = PowerNorm(0.5, vmin=0.0, vmax=VARIANCE_MAX)
        image = ax_variance.imshow(variance, cmap=_colour_map("magma"), norm=norm, **show)
        fig.colorbar(image, ax=ax_variance, shrink=0.8, extend="max", label="variance of P(occupied)")
    else:
        ax_variance.imshow(np.ma.masked_all(belief.shape), cmap=_colour_map("magma"), **show)
    void = _void(agent, (rows, cols))
    if void is not None:
        overlay = ListedColormap([VOID_COLOUR])
        for ax in (ax_belief, ax_variance):
            ax.imshow(np.ma.masked_array(np.zeros(void.shape), ~void), cmap=overlay, **show)
    names = ["ground truth", "observed map",
             "belief (ensemble mean)" if agent.mapper.maps is not None else "belief (observations only)",
             "uncertainty (member variance)" if variance is not None else "uncertainty: no ensemble"]
    for ax, name in zip(axes, names, strict=True):
        _draw_overlays(ax, agent, truth, with_plan=ax in (ax_belief, ax_variance))
        ax.set_title(name, fontsize=10)
        ax.set(xlim=ext[:2], ylim=ext[2:], xticks=[], yticks=[], aspect="equal")  # paths never stretch it
    _legend(fig, agent)
    if title:
        fig.suptitle(title, fontsize=11)
    return fig


def _draw_overlays(ax, agent, truth, with_plan: bool) -> None:
    outline = [patheffects.withStroke(linewidth=3.0, foreground="white", alpha=0.7)]
    plan = agent.plan
    if with_plan and plan is not None:
        for c in plan.candidates:
            ax.plot(c[:, 0], c[:, 1], **_line("candidates"))
        ax.plot(plan.path[:, 0], plan.path[:, 1], path_effects=outline, **_line("path"))
        ax.plot(*plan.stg, **_line("stg"))
    true = np.array([between(truth.start_pose, p) for p in truth.trajectory])
    est = np.array(agent.trajectory)
    ax.plot(true[:, 0], true[:, 1], path_effects=outline, **_line("true"))
    ax.plot(est[:, 0], est[:, 1], **_line("estimate"))
    ax.plot(*est[-1, :2], **_line("agent"))
    if agent.goal is not None:
        ax.plot(*agent.goal, **_line("goal"))


def _line(kind: str) -> dict:
    return {k: v for k, v in STYLE[kind].items() if k != "label"}


def _legend(fig, agent) -> None:
    kinds = ["true", "estimate", "agent", "candidates", "path", "stg"]
    kinds += ["goal"] if agent.goal is not None else []
    handles = [Line2D([], [], **STYLE[k]) for k in kinds]
    handles += [Patch(facecolor=c, edgecolor="#808080", label=n) for c, n in
                zip(CLASS_COLOURS.colors, ("unknown", "occupied", "free"), strict=True)]
    if agent.mapper.maps is not None:
        handles.append(Patch(facecolor=VOID_COLOUR, edgecolor="#808080", label="predicted outside"))
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=8, frameon=False)


def episode_figure(agent, truth, path: str) -> str:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    episode = truth.episode
    fig = render_panels(agent, truth, f"{episode.scene} episode {episode.episode_id}, {truth.steps} steps")
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return str(path)


class VideoRecorder:
    """Collects the panels every `every` steps and writes a GIF when the episode ends."""

    def __init__(self, path: str, every: int = 5):
        self.path, self.every, self.frames = Path(path), max(1, int(every)), []

    def on_step(self, t: int, agent, env) -> None:
        if t % self.every == 0:
            self.frames.append(self._rasterise(agent, env.ground_truth(), f"step {t}"))

    @staticmethod
    def _rasterise(agent, truth, title: str) -> np.ndarray:
        fig = render_panels(agent, truth, title)
        fig.set_dpi(60)
        fig.canvas.draw()
        image = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
        plt.close(fig)
        return image

    def close(self, agent, env) -> str:
        import imageio.v3 as iio

        self.frames.append(self._rasterise(agent, env.ground_truth(), "final"))
        shape = self.frames[0].shape
        frames = [f for f in self.frames if f.shape == shape]
        self.path.parent.mkdir(parents=True, exist_ok=True)
        iio.imwrite(self.path, np.stack(frames), duration=120, loop=0)
        return str(self.path)


# ----------------------------------------------------------------------------------------------
# Scenes
# ----------------------------------------------------------------------------------------------
def start_pose(scene, resolution: float = 0.05, radius: float = 0.18) -> np.ndarray:
    """The pose a scene figure looks from: navigable, a quarter of the way along the largest room's long
    axis, facing its centre; for imported plans without rooms, the most open navigable cell facing
    the longest free view."""
    from upen_pipeline.sim.geodesic import navigable_components, navigable_mask

    gt, spec = scene.ground_truth(scene.grid_spec(resolution))
    labels, n = navigable_components(navigable_mask(gt, resolution, radius))
    if n == 0:
        raise ValueError(f"scene '{scene.name}' has no navigable cell for a robot of radius {radius} m")
    largest = labels == np.argmax(np.bincount(labels.ravel())[1:]) + 1
    rooms = [r for r in scene.metadata.get("rooms", []) if r.get("kind") == "room"]
    if rooms:
        x0, y0, x1, y1 = max((r["interior"] for r in rooms), key=lambda b: (b[2] - b[0]) * (b[3] - b[1]))
        return _room_view((x0, y0, x1, y1), largest, spec)
    from scipy import ndimage

    clearance = ndimage.distance_transform_edt(gt == FREE)
    clearance[~largest] = -1
    r, c = np.unravel_index(np.argmax(clearance), clearance.shape)
    p = spec.cell_to_world(np.array([r, c]))
    yaws = np.linspace(-np.pi, np.pi, 36, endpoint=False)
    return np.array([p[0], p[1], max(yaws, key=lambda a: _free_run(gt, spec, p, a))])


def _room_view(interior, navigable: np.ndarray, spec: GridSpec) -> np.ndarray:
    """The navigable cell nearest a quarter along the room's long axis, facing the room centre."""
    x0, y0, x1, y1 = interior
    xs, ys = spec.cell_centers()
    px, py = np.meshgrid(xs, ys)
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    along_x = (x1 - x0) >= (y1 - y0)
    target = np.array([x0 + 0.25 * (x1 - x0), centre[1]] if along_x else [centre[0], y0 + 0.25 * (y1 - y0)])
    inside = (px >= x0) & (px <= x1) & (py >= y0) & (py <= y1)
    candidates = navigable & inside if (navigable & inside).any() else navigable
    d2 = (px - target[0]) ** 2 + (py - target[1]) ** 2
    d2[~candidates] = np.inf
    r, c = np.unravel_index(np.argmin(d2), d2.shape)
    p = spec.cell_to_world(np.array([r, c]))
    to_centre = centre - p
    facing_axis = 0.0 if along_x else np.pi / 2
    yaw = np.arctan2(to_centre[1], to_centre[0]) if np.hypot(*to_centre) > 0.3 else facing_axis
    return np.array([p[0], p[1], yaw])


def _free_run(gt: np.ndarray, spec: GridSpec, p: np.ndarray, yaw: float, step: float = 0.05,
              limit: float = 10.0) -> float:
    s = np.arange(0.0, limit, step)
    rc = spec.world_to_cell(p + s[:, None] * np.array([np.cos(yaw), np.sin(yaw)]))
    ok = spec.contains(rc)
    blocked = ~ok
    blocked[ok] = gt[rc[ok, 0], rc[ok, 1]] != FREE
    return float(s[np.argmax(blocked)] if blocked.any() else limit)


def scene_figure(scene, cfg: Config, pose, depth: np.ndarray, K: np.ndarray):
    """GT map with low objects outlined, the camera frustum and where the middle depth row hits; and
    the depth image rendered at `pose` with intrinsics `K`. The caller saves the figure."""
    gt, spec = scene.ground_truth(
        scene.grid_spec(cfg.scene.gt_resolution), cfg.mapping.obstacle_height, cfg.mapping.ceiling_cut
    )
    fig, (ax_map, ax_depth) = plt.subplots(1, 2, figsize=(13, 6))
    (x0, y0), (w, h) = spec.origin_xy, spec.extent_xy
    ax_map.imshow(gt, origin="lower", cmap=CLASS_COLOURS, vmin=0, vmax=2, extent=[x0, x0 + w, y0, y0 + h],
                  interpolation="nearest")
    for kind, box in zip(scene.kinds, scene.boxes, strict=True):  # below the obstacle height: free in the GT
        if kind == "low":
            ax_map.add_patch(plt.Rectangle((box[0], box[1]), box[3] - box[0], box[4] - box[1], fill=False,
                                           ec="tab:orange", lw=0.8))
    _draw_frustum(ax_map, cfg, pose, depth, K)
    ax_map.set_xlim(x0, x0 + w)
    ax_map.set_ylim(y0, y0 + h)
    ax_map.set_aspect("equal")
    ax_map.legend(loc="upper right", fontsize=8)
    free_m2 = float((gt == FREE).sum() * spec.cell_area)
    ax_map.set_title(f"{scene.name}: {scene.num_rooms} rooms, {free_m2:.0f} m² free, pose ({pose[0]:.2f}, "
                     f"{pose[1]:.2f}, {np.rad2deg(pose[2]):.0f}°)")
    im = ax_depth.imshow(np.where(depth > 0, depth, np.nan), cmap="viridis")
    fig.colorbar(im, ax=ax_depth, label="z-depth (m)")
    ax_depth.set_title(f"depth {depth.shape[1]}x{depth.shape[0]}, HFOV {cfg.sensor.hfov_deg:.0f}°")
    fig.tight_layout()
    return fig


def _draw_frustum(ax, cfg: Config, pose, depth: np.ndarray, K: np.ndarray) -> None:
    """The HFOV wedge out to the sensor range, the projection range arc and the middle row's hits."""
    half = np.deg2rad(cfg.sensor.hfov_deg) / 2
    for side in (-half, half):
        a = pose[2] + side
        ax.plot([pose[0], pose[0] + cfg.sensor.max_depth * np.cos(a)],
                [pose[1], pose[1] + cfg.sensor.max_depth * np.sin(a)], "b-", lw=1)
    arc = pose[2] + np.linspace(-half, half, 50)
    reach = cfg.mapping.proj_max_depth
    ax.plot(pose[0] + reach * np.cos(arc), pose[1] + reach * np.sin(arc), "b--", lw=1)
    v = depth.shape[0] // 2
    row = depth[v]
    u = np.arange(depth.shape[1]) + 0.5
    cam = np.stack([(u - K[0, 2]) / K[0, 0] * row, np.full_like(row, (v + 0.5 - K[1, 2]) / K[1, 1]) * row,
                    row, np.ones_like(row)])
    hits = (world_from_camera(pose, cfg.sensor.camera_height) @ cam)[:2, row > 0]
    ax.plot(hits[0], hits[1], ".", color="tab:red", ms=2, label="depth, middle row")
    ax.plot(*pose[:2], "o", color="tab:blue")


__all__ = ["VideoRecorder", "episode_figure", "render_panels", "scene_figure", "start_pose"]
