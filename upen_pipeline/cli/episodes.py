"""`upen-episodes` (`python -m upen_pipeline.cli.episodes`): episode sets from the command line.

    upen-episodes generate --split test --set pointnav-hard --scenes 5 --per-scene 4 \
        --seed 0 --out runs/episodes/test_hard.json.gz
    upen-episodes stats runs/episodes/test_hard.json.gz [--validate]
    upen-episodes generate --split 'maps/*.yaml' --set explore --out maps/episodes.json.gz

Floor-plan scenes are written as paths relative to the episode file's folder (see `sim/episodes.py`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from upen_pipeline.config import load_config
from upen_pipeline.eval.run_dir import ensure_directory
from upen_pipeline.sim.catalog import resolve_scenes, source_relative_to
from upen_pipeline.sim.episodes import (
    EPISODE_SETS,
    generate_episodes,
    load_episodes,
    read_episode_file,
    save_episodes,
    table_iv_stats,
)


def format_table_iv(name: str, stats: dict) -> str:
    """One markdown row in the paper's Table IV layout (plus the episode and scene counts)."""
    head = "| set | episodes | scenes | Avg GD (m) | Avg GEDR | Min GEDR |\n|---|---|---|---|---|---|"
    row = (
        f"| {name} | {stats['count']} | {stats['scenes']} | {stats['avg_geodesic']:.2f} | "
        f"{stats['avg_gedr']:.2f} | {stats['min_gedr']:.2f} |"
    )
    return f"{head}\n{row}"


def _output_file(text: str) -> Path:
    """--out as a file path whose folder exists (created here, before any episode is generated)."""
    path = Path(text)
    if path.is_dir():
        raise ValueError(f"--out '{path}' is a directory; name the episode file, e.g. "
                         f"'{path / 'episodes.json.gz'}'")
    ensure_directory(path.parent, "--out folder")
    return path


def _generate(args) -> int:
    out = _output_file(args.out)
    config = load_config(args.config, args.override)
    names = resolve_scenes(args.split, count=args.scenes)
    episodes, found = generate_episodes(names, args.set, args.per_scene, seed=args.seed, config=config)
    for name, n in found.items():
        if n < args.per_scene:
            print(f"scene {name}: only {n}/{args.per_scene} '{args.set}' episodes "
                  "(rejection budget exhausted)")
    path = save_episodes(
        episodes, out, goal_radius=config.policy.success_radius, episode_set=args.set, split=args.split,
        seed=args.seed, scenes=[source_relative_to(source, out.parent) for source in found],
    )
    print(f"wrote {len(episodes)} episodes to {path}")
    print(format_table_iv(args.set, table_iv_stats(episodes)))
    return 0


def _stats(args) -> int:
    episodes, meta = read_episode_file(args.file)
    if args.validate:
        load_episodes(args.file, load_config(args.config, args.override))
        print(f"{args.file}: all {len(episodes)} episodes valid")
    stats = table_iv_stats(episodes)
    print(format_table_iv(str(meta.get("episode_set", args.file)), stats))
    if stats["difficulty"]:
        print("difficulty: " + ", ".join(f"{k} {v}" for k, v in stats["difficulty"].items()))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="upen-episodes", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    gen = sub.add_parser("generate", help="generate an episode set and write it as json.gz")
    gen.add_argument("--split", default="test",
                     help="scene split or scene spec (test, val, test:3, plan.yaml, glob)")
    gen.add_argument("--set", default="pointnav", choices=sorted(EPISODE_SETS))
    gen.add_argument("--scenes", type=int, default=None, help="number of scenes of the split (default: all)")
    gen.add_argument("--per-scene", type=int, default=4)
    gen.add_argument("--seed", type=int, default=0)
    gen.add_argument("--out", required=True)
    st = sub.add_parser("stats", help="print Table IV statistics of an episode file")
    st.add_argument("file")
    st.add_argument("--validate", action="store_true", help="also check every episode against its scene")
    for p in (gen, st):
        p.add_argument("--config", default=None, help="config YAML (a path or a packaged config name)")
        p.add_argument("--override", action="append", default=[], metavar="KEY=VALUE")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return _generate(args) if args.command == "generate" else _stats(args)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
