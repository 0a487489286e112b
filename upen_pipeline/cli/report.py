"""`upen-report` (`python -m upen_pipeline.cli.report`): rebuild tables from stored runs, side by side.

    upen-report runs/eval                     # a suite: its Tables I-IV again
    upen-report runs/a runs/b --out cmp       # runs: one row per run directory
    upen-report runs/a runs/b --out cmp --plot  # ... and cmp-curves.png: metric vs step, a line per run

Run directories of one task are also paired episode by episode against the first one given
(`eval/paired.py`): the change of each metric with its own interval, how many episodes came out
higher, identical and lower, and the episodes that changed most.

A directory with suite.json (from `upen-eval`) gets its paper tables rebuilt in place (report.md /
.json); run directories (config.yaml + episodes.jsonl) are compared side by side, printed, and with
--out written as .md and .json; --plot adds PREFIX-curves.png (coverage and map accuracy for
exploration, success and SPL for point-goal, against the step: mean over episodes, 95% CI band).
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from upen_pipeline.eval import paired, plots, report, report_files
from upen_pipeline.eval.suite import build_report

COMMAND = "python -m upen_pipeline.cli.report"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="upen-report", description=__doc__.split("\n")[0])
    p.add_argument("dirs", nargs="+", metavar="RUN_DIR", help="run directories and / or suite directories")
    p.add_argument("--out", default=None, help="comparison output path without suffix (default: print only)")
    p.add_argument("--plot", action="store_true",
                   help="also draw the runs' metric-vs-step curves side by side to PREFIX-curves.png")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    if args.plot and not args.out:
        print("error: --plot needs --out PREFIX (the figure goes to PREFIX-curves.png)", file=sys.stderr)
        return 2
    runs = []
    try:
        for d in map(Path, args.dirs):
            if (d / "suite.json").is_file():
                md, _ = build_report(d)
                print(md.read_text())
            else:
                runs.append(report.load_run(d))
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not runs:
        return 0
    tables = report.comparison_tables(runs) + paired.paired_tables(runs)
    for t in tables:
        print(t.markdown())
    if args.out:
        try:
            command = f"{COMMAND} {shlex.join(argv)}"
            md, js = report_files.write_report(args.out, "Runs compared", tables, runs, command)
        except OSError as e:
            print(f"error: --out '{args.out}' cannot be written: {e.strerror or e}", file=sys.stderr)
            return 2
        print(f"written {md} and {js}", file=sys.stderr)
    if args.plot:
        return _plot(runs, args.out)
    return 0


def run_labels(runs: list[report.Run]) -> list[str]:
    """Each run's directory name, or its whole path where two runs share a name."""
    names = [r.path.name for r in runs]
    return [n if names.count(n) == 1 else str(r.path) for n, r in zip(names, runs, strict=True)]


def curves_of(runs: list[report.Run]) -> tuple[dict, dict]:
    """{task: {label: ok episode results}} and {label: step budget} for `plots.curves_figure`."""
    by_task: dict[str, dict] = {}
    horizons: dict[str, int] = {}
    for label, r in zip(run_labels(runs), runs, strict=True):
        by_task.setdefault(r.task, {})[label] = r.ok
        horizons[label] = int(r.config["eval"]["steps"])
    return by_task, horizons


def _plot(runs: list[report.Run], prefix: str) -> int:
    fig = plots.curves_figure(*curves_of(runs))
    if fig is None:
        print("error: --plot: none of the runs has per-step curves or finished episodes", file=sys.stderr)
        return 2
    path = Path(f"{prefix}-curves.png")
    try:
        plots.save_figure(fig, path)
    except OSError as e:
        print(f"error: --out '{prefix}': '{path}' cannot be written: {e.strerror or e}", file=sys.stderr)
        return 2
    print(f"written {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
