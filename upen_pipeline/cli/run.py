"""`upen-run` (`python -m upen_pipeline.cli.run`): run exploration or point-goal episodes and summarise them.

    upen-run --task explore --method upen --scenes test --episodes 5 --steps 500
    upen-run --task pointnav --method upen-greedy --planner BITstar --set noise.odometry=true

Writes DIR/episodes.jsonl (one line per finished episode; rerunning resumes and retries failed
episodes), DIR/summary.json, DIR/config.yaml and DIR/run.json. A DIR that holds another run (other
settings, task or episodes) is refused; --overwrite moves it aside to DIR.old-N/. --tensorboard TB
also writes every episode's metrics as TensorBoard scalars (step = the episode's index) to TB.
Exit status 1 if any episode failed, 2 on bad input, 130 on Ctrl-C (what finished is kept: rerun
to resume).
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from upen_pipeline.config import Config, config_names
from upen_pipeline.eval.run_dir import (
    check_run_dir,
    ensure_directory,
    generate_run_episodes,
    load_run_episodes,
    run_config,
    run_overrides,
    run_settings,
)
from upen_pipeline.eval.runner import Interrupted
from upen_pipeline.eval.summary import check_tensorboard, format_summary, summarize, write_scalars
from upen_pipeline.policies.registry import TASKS, method_names

COMMAND = "python -m upen_pipeline.cli.run"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="upen-run", description=__doc__.split("\n")[0])
    p.add_argument("--task", choices=TASKS, default=None)
    p.add_argument("--method", choices=method_names(), default=None)
    p.add_argument("--planner", default=None,
                   help="an OMPL planner (RRT, RRTstar, BITstar, ...), a registered name or module:Class")
    p.add_argument("--scenes", default=None,
                   help="test | val | train | split:index | floor-plan PATH or GLOB")
    p.add_argument("--episode-file", default=None,
                   help="a habitat-style .json.gz episode file instead of --scenes")
    p.add_argument("--episodes", type=int, default=None, help="number of episodes")
    p.add_argument("--per-scene", type=int, default=1, help="episodes per scene")
    p.add_argument("--steps", type=int, default=None, help="step budget T")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--config", default=None,
                   help=f"YAML file or a packaged config ({', '.join(config_names())})")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", default=None, help="output directory")
    p.add_argument("--backend", choices=("serial", "process", "ray"), default=None)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--ray-address", default=None)
    p.add_argument("--viz", action="store_true", help="a PNG of the final maps per episode")
    p.add_argument("--video", action="store_true", help="an episode GIF of the map panels over time")
    p.add_argument("--overwrite", action="store_true",
                   help="start afresh: move what DIR holds aside to DIR.old-N/ (nothing is deleted)")
    p.add_argument("--tensorboard", default=None, metavar="DIR",
                   help="also write per-episode scalars for TensorBoard to DIR (needs the tensorboard extra)")
    p.add_argument("--retry-failed", action="store_true",
                   help="accepted for older command lines: failed episodes are always retried now")
    return p


def configure(args: argparse.Namespace) -> Config:
    overrides = run_overrides(args.overrides, method=args.method, planner=args.planner, scenes=args.scenes,
                              episodes=args.episodes, steps=args.steps, seed=args.seed, out=args.out,
                              backend=args.backend, workers=args.workers)
    return run_settings(args.config, args.task, overrides)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    # The recorded command resumes the run: without --overwrite, which would move the results aside.
    command = f"{COMMAND} {shlex.join(a for a in argv if a != '--overwrite')}"
    try:
        if args.tensorboard:  # before any episode runs, not after the last one
            check_tensorboard()
    except RuntimeError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    try:
        cfg, results = _run(args, command)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except Interrupted as stop:
        _tensorboard(args.tensorboard, stop.results)
        again = "rerun without --overwrite" if args.overwrite else "rerun the same command"
        print(f"interrupted: {len(stop.results)} of {stop.total} episodes finished; {again} to resume",
              file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("interrupted before any episode ran", file=sys.stderr)
        return 130
    print(format_summary(summarize(results, cfg, command)))
    _tensorboard(args.tensorboard, results)
    failed = [r for r in results if r.get("status") != "ok"]
    for r in failed:
        print(f"episode {r['key']} failed: {r.get('error')}", file=sys.stderr)
    return 1 if failed else 0


def _run(args: argparse.Namespace, command: str) -> tuple[Config, list[dict]]:
    cfg = configure(args)
    out = ensure_directory(Path(cfg.eval.out), "--out")
    if not args.overwrite:  # refuse another run's directory before spending time on its episodes
        check_run_dir(out, cfg)
    episodes = (load_run_episodes(cfg, args.episode_file, args.episodes) if args.episode_file
                else generate_run_episodes(cfg, args.per_scene))
    results = run_config(cfg, episodes, out, viz=args.viz, video=args.video, ray_address=args.ray_address,
                         command=command, overwrite=args.overwrite)
    return cfg, results


def _tensorboard(log_dir: str | None, results: list[dict]) -> None:
    if log_dir:
        print(f"tensorboard scalars written to {write_scalars(results, log_dir)}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
