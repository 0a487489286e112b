"""One run directory: a Config and its episodes -> config.yaml, episodes.jsonl, summary.json.

    cfg = run_settings("explore", "explore", run_overrides(method="fbe", steps=200, out="runs/fbe"))
    results = run_config(cfg, generate_run_episodes(cfg), cfg.eval.out)

The `run` command line and the evaluation suite both build their settings with `run_settings` and
run with `run_config`, so a suite run and the command line the suite records for it give the same
directory. `episodes.jsonl` gets one line per finished episode: running again resumes.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path

from upen_pipeline.config import Config, dump_config, load_config
from upen_pipeline.eval.episode import episode_job
from upen_pipeline.eval.runner import run_jobs
from upen_pipeline.eval.summary import summarize
from upen_pipeline.policies.registry import get_method
from upen_pipeline.sim.catalog import load_scene, resolve_scenes
from upen_pipeline.sim.episodes import Episode, episode_to_dict, generate_scene_episodes, load_episodes
from upen_pipeline.sim.geodesic import SceneGeometry

# Flag name -> dotted key, in the order the overrides apply (after the user's own `--set`s).
_FLAG_KEYS = (("method", "policy.method"), ("planner", "planner.name"), ("scenes", "eval.scenes"),
              ("episodes", "eval.episodes"), ("steps", "eval.steps"), ("seed", "seed"), ("out", "eval.out"),
              ("backend", "eval.backend"), ("workers", "eval.workers"))


def run_overrides(sets: Sequence[str] = (), **flags) -> list[str]:
    """`sets` ('key=value') then one override per given flag (method, planner, scenes, episodes, steps,
    seed, out, backend, workers); flags that are None are left out."""
    unknown = set(flags) - {name for name, _ in _FLAG_KEYS}
    if unknown:
        valid = ", ".join(name for name, _ in _FLAG_KEYS)
        raise ValueError(f"unknown run setting(s) {sorted(unknown)}; valid: {valid}")
    return [*sets, *(f"{key}={flags[name]}" for name, key in _FLAG_KEYS if flags.get(name) is not None)]


def run_settings(config: str | Path | None = None, task: str | None = None,
                 overrides: Sequence[str] = ()) -> Config:
    """The Config of one run: `config` (a packaged name or a file; by default the task's) <- `overrides`.

    The task is `task`, else the file's `eval.task` when a file is given, else exploration; the episode
    set follows the task. A method that does not solve the task, or an unknown planner, is a ValueError.
    """
    base = config or ("pointnav" if task == "pointnav" else "explore")
    cfg = load_config(base, [*overrides, *([f"eval.task={task}"] if task else [])])
    task = task or (cfg.eval.task if config is not None else "explore")
    cfg.eval.task = task
    if task == "pointnav" and cfg.eval.episode_set == "explore":
        cfg.eval.episode_set = "pointnav-hard"
    if task == "explore":
        cfg.eval.episode_set = "explore"
    get_method(cfg.policy.method, task)
    from planners import PLANNERS

    if cfg.planner.name not in PLANNERS:
        raise ValueError(f"unknown planner '{cfg.planner.name}'; valid: {', '.join(sorted(PLANNERS))}")
    return cfg


def load_run_episodes(cfg: Config, path: str | Path, count: int | None = None) -> list[Episode]:
    """The episodes of a stored episode file (the first `count` when given), checked against `cfg`."""
    episodes = load_episodes(path, cfg)
    return episodes[:count] if count else episodes


def generate_run_episodes(cfg: Config, per_scene: int = 1) -> list[Episode]:
    """`cfg.eval.episodes` episodes of `cfg.eval.episode_set`, `per_scene` in each scene of `cfg.eval.scenes`.

    A single scene or floor plan holds all of them; a scene with no valid episode is skipped with a warning.
    """
    per_scene = max(1, per_scene)
    wanted = cfg.eval.episodes
    n_scenes = -(-wanted // per_scene)
    names = resolve_scenes(cfg.eval.scenes, count=n_scenes if ":" not in cfg.eval.scenes else None)
    if len(names) < n_scenes and names:
        per_scene = -(-wanted // len(names))
    episodes = []
    for name in names:
        geometry = SceneGeometry.from_scene(load_scene(name, cfg.scene), cfg)
        found = generate_scene_episodes(geometry, cfg.eval.episode_set, per_scene, seed=cfg.seed, config=cfg)
        if not found:
            print(f"warning: scene '{name}' yields no '{cfg.eval.episode_set}' episode; skipped",
                  file=sys.stderr)
        episodes.extend(found)
    return episodes[:wanted]


def episode_jobs(episodes: Sequence[Episode], out: Path, viz: bool = False,
                 video: bool = False) -> list[dict]:
    """Runner jobs keyed 'scene/episode_id', with the figure / GIF paths under `out` when asked for."""
    jobs = []
    for ep in episodes:
        key = f"{ep.scene}/{ep.episode_id}"
        job = {"key": key, "episode": episode_to_dict(ep)}
        stem = Path(key.replace("/", "_").replace(":", "-").replace("*", "")).name
        if viz:
            job["viz"] = str(out / "viz" / f"{stem}.png")
        if video:
            job["video"] = str(out / "video" / f"{stem}.gif")
        jobs.append(job)
    return jobs


def run_config(cfg: Config, episodes: Sequence[Episode], out: str | Path, viz: bool = False,
               video: bool = False, retry_failed: bool = False, ray_address: str | None = None,
               command: str = "") -> list[dict]:
    """Run (or resume) `episodes` under `cfg` into `out`; returns every episode's result in episode order.

    Writes out/config.yaml first, out/episodes.jsonl as episodes end and out/summary.json (with
    `command`, the command line that reproduces the run) at the end.
    """
    if not episodes:
        raise ValueError("no episodes to run")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(dump_config(cfg))
    pointnav = cfg.eval.task == "pointnav"
    keys = ("success", "spl") if pointnav else ("final_coverage_m2", "final_map_accuracy_m2")
    results = run_jobs(episode_job, cfg.model_dump(mode="json"), episode_jobs(episodes, out, viz, video),
                       out / "episodes.jsonl", backend=cfg.eval.backend, workers=cfg.eval.workers,
                       ray_address=ray_address, progress_keys=keys, retry_failed=retry_failed)
    (out / "summary.json").write_text(json.dumps(summarize(results, cfg, command=command), indent=2))
    return results
