"""`upen-bench` (`python -m upen_pipeline.cli.bench`): per-stage step timing against the speed targets.

    upen-bench                       # everything, the packaged `bench` config
    upen-bench --only sim --out runs/bench-sim.json
    upen-bench --only planning --set planner.name=BITstar

The sections and what they time are described in `upen_pipeline.eval.benchmark`. Writes the results,
the targets met or missed, the host and the config as strict JSON to --out and prints a table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import sys
from pathlib import Path

from upen_pipeline.config import load_config
from upen_pipeline.eval.benchmark import SECTIONS, checks, run_benchmark
from upen_pipeline.eval.report_files import json_safe

COMMAND = "python -m upen_pipeline.cli.bench"


def format_benchmark(results: dict, targets: list[dict]) -> str:
    """Markdown: each target (measured, p95, target, met or missed), then the other timings and ratios."""
    lines = ["| measurement | value (ms) | p95 (ms) | target (ms) | |", "|---|---|---|---|---|"]
    for c in targets:
        lines.append(f"| {c['name']} ({c['statistic']}) | {c['measured_ms']:.2f} | {c['p95_ms']:.2f} | "
                     f"<= {c['target_ms']:g} | {'ok' if c['meets'] else 'MISSES'} |")
    extra = []
    for section in SECTIONS:
        r = results.get(section, {})
        for key, value in r.items():
            if isinstance(value, dict) and "median" in value and not any(
                    c["section"] == section and c["key"] == key for c in targets):
                extra.append(f"| {section}: {key} (median) | {value['median']:.2f} | {value['p95']:.2f} "
                             "| | |")
            elif isinstance(value, float) and _is_table_number(key):
                extra.append(f"| {section}: {key} | {value:.3g} | | | |")
    return "\n".join(lines + extra)


def _is_table_number(key: str) -> bool:
    """The plain numbers worth a table row: ratios, rates, map memory and floor size."""
    return ("_vs_" in key or key.startswith("steps_per") or "amortised" in key or key.endswith("_mib")
            or key.startswith("footprint"))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="upen-bench", description=__doc__.split("\n")[0])
    p.add_argument("--only", choices=(*SECTIONS, "all"), default="all")
    p.add_argument("--out", default="runs/bench.json", help="JSON output file")
    p.add_argument("--config", default="bench", help="YAML file or a packaged config name")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--repeats", type=int, default=50, help="repeats per micro-benchmark")
    p.add_argument("--scenes", type=int, default=5, help="scenes generated for the scene-generation timing")
    p.add_argument("--warm-steps", type=int, default=100,
                   help="steps driven before timing mapping / planning")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    sections = SECTIONS if args.only == "all" else (args.only,)
    load_before = os.getloadavg()
    try:
        config = load_config(args.config, args.overrides)
        results, weights = run_benchmark(config, sections, args.repeats, args.scenes, args.warm_steps)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    targets = checks(results)
    import torch

    data = {
        "command": f"{COMMAND} {shlex.join(argv)}",
        "sections": list(sections),
        "weights": weights,
        "host": {"cpus": os.cpu_count(), "loadavg_before": load_before, "loadavg_after": os.getloadavg(),
                 "torch_threads": torch.get_num_threads(), "python": platform.python_version()},
        "config": config.model_dump(mode="json"),
        "results": results,
        "targets": targets,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(json_safe(data), indent=2, allow_nan=False))
    print(format_benchmark(results, targets))
    print(f"weights: {weights}; load average {load_before[0]:.1f} -> {os.getloadavg()[0]:.1f} on "
          f"{os.cpu_count()} cores; written {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
