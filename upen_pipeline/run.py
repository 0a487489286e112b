"""`python -m upen_pipeline.run`: run exploration or point-goal episodes and summarise them.

    python -m upen_pipeline.run --task explore --method upen --scenes test --episodes 5 --steps 500
    python -m upen_pipeline.run --task pointnav --method upen-greedy --planner BITstar --set noise.odometry=true

Writes DIR/episodes.jsonl (one line per finished episode; rerunning resumes), DIR/summary.json
and DIR/config.yaml. Exit status 1 if any episode failed.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from upen_pipeline.config import Config, dump_config, load_config
from upen_pipeline.eval.episode import episode_job
from upen_pipeline.eval.runner import run_jobs
from upen_pipeline.eval.summary import format_table, summarize
from upen_pipeline.policies.registry import get_method, method_names
from upen_pipeline.sim.episodes import episode_to_dict, generate_scene_episodes, load_episodes
from upen_pipeline.sim.geodesic import SceneGeometry
from upen_pipeline.sim.scenes import load_scene, resolve_scenes



def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m upen_pipeline.run", description=__doc__.split("\n")[0])
    p.add_argument("--task", choices=("explore", "pointnav"), default=None)
    p.add_argument("--method", choices=method_names(), default=None)
    p.add_argument("--planner", default=None, help="any OMPL geometric planner by name (RRT, RRTstar, BITstar, ...)")
    p.add_argument("--scenes", default=None, help="test | val | train | split:index | floor-plan PATH or GLOB")
    p.add_argument("--episode-file", default=None, help="a habitat-style .json.gz episode file instead of --scenes")
    p.add_argument("--episodes", type=int, default=None, help="number of episodes")
    p.add_argument("--per-scene", type=int, default=1, help="episodes per scene")
    p.add_argument("--steps", type=int, default=None, help="step budget T")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--config", default=None, help="YAML file or a name in configs/ (explore, pointnav, noisy, ...)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", default=None, help="output directory")
    p.add_argument("--backend", choices=("serial", "process", "ray"), default=None)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--ray-address", default=None)
    p.add_argument("--viz", action="store_true", help="a PNG of the final maps per episode")
    p.add_argument("--video", action="store_true", help="an episode GIF of the map panels over time")
    p.add_argument("--retry-failed", action="store_true", help="rerun episodes recorded as failed")
    return p


def configure(args) -> Config:
    task = args.task or "explore"
    base = args.config or ("pointnav" if task == "pointnav" else "explore")
    overrides = list(args.overrides)
    for key, value in (("eval.task", args.task), ("policy.method", args.method), ("planner.name", args.planner),
                       ("eval.scenes", args.scenes), ("eval.episodes", args.episodes), ("eval.steps", args.steps),
                       ("seed", args.seed), ("eval.out", args.out), ("eval.backend", args.backend),
                       ("eval.workers", args.workers)):
        if value is not None:
            overrides.append(f"{key}={value}")
    cfg = load_config(base, overrides)
    if args.task is None and args.config is not None:
        task = cfg.eval.task
    cfg.eval.task = task
    if task == "pointnav" and cfg.eval.episode_set == "explore":
        cfg.eval.episode_set = "pointnav-hard"
    if task == "explore":
        cfg.eval.episode_set = "explore"
    get_method(cfg.policy.method, task)  # a method that does not solve the task is a one-line error
    from planners import PLANNERS

    if cfg.planner.name not in PLANNERS:
        raise ValueError(f"unknown planner '{cfg.planner.name}'; valid: {', '.join(sorted(PLANNERS))}")
    return cfg


def make_episodes(cfg: Config, args) -> list:
    if args.episode_file:
        episodes = load_episodes(args.episode_file, cfg)
        return episodes[: cfg.eval.episodes] if args.episodes else episodes
    per_scene = max(1, args.per_scene)
    n_scenes = -(-cfg.eval.episodes // per_scene)
    names = resolve_scenes(cfg.eval.scenes, count=n_scenes if ":" not in cfg.eval.scenes else None)
    if len(names) < n_scenes and names:  # a single floor plan or scene: several episodes in it
        per_scene = -(-cfg.eval.episodes // len(names))
    episodes = []
    for name in names:
        geometry = SceneGeometry.from_scene(load_scene(name, cfg.scene), cfg)
        found = generate_scene_episodes(geometry, cfg.eval.episode_set, per_scene, seed=cfg.seed, config=cfg)
        if not found:
            print(f"warning: scene '{name}' yields no '{cfg.eval.episode_set}' episode; skipped", file=sys.stderr)
        episodes.extend(found)
    return episodes[: cfg.eval.episodes]


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = configure(args)
        episodes = make_episodes(cfg, args)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not episodes:
        print("error: no episodes to run", file=sys.stderr)
        return 2
    out = Path(cfg.eval.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(dump_config(cfg))
    jobs = []
    for ep in episodes:
        key = f"{ep.scene}/{ep.episode_id}"
        job = {"key": key, "episode": episode_to_dict(ep)}
        safe = key.replace("/", "_").replace(":", "-").replace("*", "")
        if args.viz:
            job["viz"] = str(out / "viz" / f"{Path(safe).name}.png")
        if args.video:
            job["video"] = str(out / "video" / f"{Path(safe).name}.gif")
        jobs.append(job)
    keys = ("success", "spl") if cfg.eval.task == "pointnav" else ("final_coverage_m2", "final_map_accuracy_m2")
    results = run_jobs(episode_job, cfg.model_dump(mode="json"), jobs, out / "episodes.jsonl",
                       backend=cfg.eval.backend, workers=cfg.eval.workers, ray_address=args.ray_address,
                       progress_keys=keys, retry_failed=args.retry_failed)
    summary = summarize(results, cfg, command=" ".join(["python -m upen_pipeline.run", *(argv or sys.argv[1:])]))
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(format_table(summary))
    failed = [r for r in results if r.get("status") != "ok"]
    for r in failed:
        print(f"episode {r['key']} failed: {r.get('error')}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
