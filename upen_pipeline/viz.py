"""Top-down figures of an episode: GT, observed map, predicted mean, uncertainty, trajectory, candidates.

Everything is drawn in the agent's map frame (start pose at the origin, facing +x); the GT is
resampled into that frame through the true start pose, for display only.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import ListedColormap

from upen_pipeline.eval.metrics import resample_to
from upen_pipeline.geometry import between

CLASS_COLOURS = ListedColormap(["#d9d9d9", "#303030", "#ffffff"])  # unknown, occupied, free


def _extent(spec, rows: slice, cols: slice):
    x0 = spec.origin_xy[0] + cols.start * spec.resolution
    y0 = spec.origin_xy[1] + rows.start * spec.resolution
    return (x0, x0 + (cols.stop - cols.start) * spec.resolution, y0, y0 + (rows.stop - rows.start) * spec.resolution)


def _view(known: np.ndarray, margin: int = 20) -> tuple[slice, slice]:
    rows, cols = np.nonzero(known)
    if len(rows) == 0:
        h, w = known.shape
        return slice(h // 2 - 40, h // 2 + 40), slice(w // 2 - 40, w // 2 + 40)
    return (slice(max(rows.min() - margin, 0), rows.max() + margin + 1),
            slice(max(cols.min() - margin, 0), cols.max() + margin + 1))


def render_panels(agent, truth, title: str = ""):
    """A matplotlib figure with four panels; the caller saves or rasterises it."""
    spec = agent.spec
    gt_local = resample_to(truth.gt_map, truth.spec, spec, between(truth.start_pose, np.zeros(3)))
    rows, cols = _view(gt_local > 0)
    ext = _extent(spec, rows, cols)
    observed = agent.mapper.observed.classes()[rows, cols]
    if agent.mapper.maps is not None:
        mean, variance = agent.mapper.maps.mean_and_variance((rows, cols))
        belief, uncertainty = mean[1], variance
    else:
        belief, uncertainty = agent.mapper.observed.probabilities((rows, cols))[1], None
    est = np.array(agent.trajectory)
    true = np.array([between(truth.start_pose, p) for p in truth.trajectory])
    fig, axes = plt.subplots(1, 4, figsize=(16, 4.4), constrained_layout=True)
    panels = [("ground truth", gt_local[rows, cols], CLASS_COLOURS, (0, 2)),
              ("observed map", observed, CLASS_COLOURS, (0, 2)),
              ("belief P(occupied)", belief, "viridis", (0, 1)),
              ("uncertainty (member variance)" if uncertainty is not None else "no ensemble",
               uncertainty if uncertainty is not None else np.zeros_like(belief), "magma", None)]
    for ax, (name, image, cmap, limits) in zip(axes, panels):
        kwargs = {"vmin": limits[0], "vmax": limits[1]} if limits else {}
        ax.imshow(image, origin="lower", extent=ext, cmap=cmap, interpolation="nearest", **kwargs)
        ax.plot(true[:, 0], true[:, 1], "-", color="#1f77b4", lw=1.2, label="true")
        ax.plot(est[:, 0], est[:, 1], "--", color="#ff7f0e", lw=1.0, label="estimate")
        ax.plot(*est[-1, :2], "o", color="#ff7f0e", ms=4)
        ax.set_title(name, fontsize=10)
        ax.set_xticks([]), ax.set_yticks([])
    plan = agent.plan
    if plan is not None:
        for ax in axes[2:]:
            for c in plan.candidates:
                ax.plot(c[:, 0], c[:, 1], "-", color="#aaaaaa", lw=0.7)
            ax.plot(plan.path[:, 0], plan.path[:, 1], "-", color="#2ca02c", lw=1.6)
            ax.plot(*plan.stg, "*", color="#2ca02c", ms=9)
    if agent.goal is not None:
        for ax in axes:
            ax.plot(*agent.goal, "X", color="#d62728", ms=8)
    axes[0].legend(loc="lower left", fontsize=7)
    if title:
        fig.suptitle(title, fontsize=11)
    return fig


def episode_figure(agent, truth, path: str) -> str:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = render_panels(agent, truth, f"{truth.episode.scene} episode {truth.episode.episode_id}, {truth.steps} steps")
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


__all__ = ["VideoRecorder", "episode_figure", "render_panels"]
