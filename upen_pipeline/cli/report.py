"""`upen-report` (`python -m upen_pipeline.cli.report`): rebuild tables from stored runs, side by side.

    upen-report runs/eval                     # a suite: its Tables I-IV again
    upen-report runs/a runs/b --out cmp       # runs: one row per run directory

A directory with suite.json (from `upen-eval`) gets its paper tables rebuilt in place (report.md /
.json); run directories (config.yaml + episodes.jsonl) are compared side by side, printed, and with
--out written as .md and .json.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from upen_pipeline.eval import report
from upen_pipeline.eval.suite import build_report

COMMAND = "python -m upen_pipeline.cli.report"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="upen-report", description=__doc__.split("\n")[0])
    p.add_argument("dirs", nargs="+", metavar="RUN_DIR", help="run directories and / or suite directories")
    p.add_argument("--out", default=None, help="comparison output path without suffix (default: print only)")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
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
    tables = report.comparison_tables(runs)
    for t in tables:
        print(t.markdown())
    if args.out:
        try:
            command = f"{COMMAND} {shlex.join(argv)}"
            md, js = report.write_report(args.out, "Runs compared", tables, runs, command)
        except OSError as e:
            print(f"error: --out '{args.out}' cannot be written: {e.strerror or e}", file=sys.stderr)
            return 2
        print(f"written {md} and {js}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
