"""`upen-eval` (`python -m upen_pipeline.cli.eval`): the paper's Tables I-IV on the embedded `test` split.

    upen-eval --out runs/eval            # make eval
    upen-eval --out runs/eval-noisy --noisy
    upen-eval --out runs/eval-quick --quick    # smoke size (tests, CI)
    upen-eval --out runs/eval --overwrite      # start afresh: the old suite moves to runs/eval.old-N/

One run directory per (task, method, setting) under --out; running the same command again resumes.
Writes OUT/report.md, OUT/report.json, OUT/figures/*.png and OUT/suite.json (each run's `upen-run`
command line among them). Exit status 1 if a run failed, 2 on bad input, 130 when interrupted.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from upen_pipeline.eval.run_dir import move_aside
from upen_pipeline.eval.suite import SIZES, build_report, execute, make_plan, save_plan

COMMAND = "python -m upen_pipeline.cli.eval"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="upen-eval", description=__doc__.split("\n")[0])
    p.add_argument("--out", default="runs/eval", help="suite directory (one run directory per method inside)")
    p.add_argument("--noisy", action="store_true",
                   help="the noisy setting: Table I with odometry / slam poses")
    p.add_argument("--quick", action="store_true", help="smoke size: one short episode per run")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--backend", choices=("serial", "process", "ray"), default=None)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--overwrite", action="store_true",
                   help="move an existing suite directory aside to OUT.old-N/ and start afresh (a suite "
                        "of other settings or scenes is otherwise refused run by run)")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    out = Path(args.out)
    # The recorded command resumes the suite: without --overwrite, which would move the results aside.
    command = f"{COMMAND} {shlex.join(a for a in argv if a != '--overwrite')}"
    try:
        if args.overwrite:
            move_aside(out)
        out.mkdir(parents=True, exist_ok=True)
        plan = make_plan(SIZES["quick" if args.quick else "full"], out, args.noisy, args.seed, args.backend,
                         args.workers)
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    save_plan(plan, command)
    try:
        execute(plan)
    except KeyboardInterrupt:
        save_plan(plan, command)
        print("interrupted: finished episodes are kept; run the same command again to resume",
              file=sys.stderr)
        return 130
    save_plan(plan, command)
    md, _ = build_report(out)
    print(md.read_text())
    print(f"report: {md} (+ .json, figures/)", file=sys.stderr)
    return 0 if all(s.status == "ok" or s.skip for s in plan.runs) else 1


if __name__ == "__main__":
    sys.exit(main())
