"""Record or compare the per-episode results of a fixed set of runs (every method, both tasks).

    python tools/behaviour_fingerprint.py record runs/fingerprint.json
    python tools/behaviour_fingerprint.py compare runs/fingerprint.json

A refactor that must not change behaviour keeps these results identical: timing fields
(wall time, per-stage milliseconds, file paths of figures) are left out, everything else must match
exactly. The runs go through the `run` command line, the interface users depend on, so the
fingerprint holds across any internal restructuring.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

TIMING = {"wall_time_s", "ms_per_step", "stage_ms", "figure", "video", "traceback"}
EXPLORE = {"methods": ("upen", "fbe", "random"), "episodes": 6, "steps": 150}
POINTNAV = {"methods": ("upen", "upen-occ", "upen-greedy", "direct"), "episodes": 8, "steps": 250}


def _strip(result: dict) -> dict:
    return {k: v for k, v in sorted(result.items()) if k not in TIMING}


def run_all(out: Path, extra: list[str]) -> dict:
    results = {}
    for task, plan in (("explore", EXPLORE), ("pointnav", POINTNAV)):
        for method in plan["methods"]:
            run_dir = out / f"{task}-{method}"
            cmd = [sys.executable, "-m", "upen_pipeline.cli.run", "--task", task, "--method", method,
                   "--scenes", "test", "--episodes", str(plan["episodes"]), "--steps", str(plan["steps"]),
                   "--seed", "0", "--out", str(run_dir), "--set", "eval.backend=process", *extra]
            print("$", " ".join(cmd[1:]), flush=True)
            subprocess.run(cmd, check=False, stdout=subprocess.DEVNULL)
            lines = (run_dir / "episodes.jsonl").read_text().splitlines()
            episodes = sorted((json.loads(line) for line in lines), key=lambda r: r["key"])
            results[f"{task}/{method}"] = [_strip(r) for r in episodes]
    return results


def first_difference(a, b, path: str = "", added: set | None = None) -> str | None:
    """The first place where `b` differs from the stored `a`; keys only `b` has are new measurements
    (they change no behaviour) and are collected in `added` instead."""
    if type(a) is not type(b):
        return f"{path}: {a!r} != {b!r}"
    if isinstance(a, dict):
        return _first_dict_difference(a, b, path, added)
    if isinstance(a, list):
        return _first_list_difference(a, b, path, added)
    return None if a == b else f"{path}: {a!r} != {b!r}"


def _first_dict_difference(a: dict, b: dict, path: str, added: set | None) -> str | None:
    for k in sorted(set(a) | set(b)):
        if k not in b:
            return f"{path}.{k}: missing now"
        if k not in a:
            if added is not None:
                added.add(k)
            continue
        d = first_difference(a[k], b[k], f"{path}.{k}", added)
        if d:
            return d
    return None


def _first_list_difference(a: list, b: list, path: str, added: set | None) -> str | None:
    if len(a) != len(b):
        return f"{path}: {len(a)} != {len(b)} items"
    for i, (x, y) in enumerate(zip(a, b, strict=True)):
        d = first_difference(x, y, f"{path}[{i}]", added)
        if d:
            return d
    return None


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("mode", choices=("record", "compare"))
    p.add_argument("file", type=Path)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = p.parse_args(argv)
    extra = [x for o in args.overrides for x in ("--set", o)]
    with tempfile.TemporaryDirectory() as tmp:
        results = run_all(Path(tmp), extra)
    if args.mode == "record":
        args.file.parent.mkdir(parents=True, exist_ok=True)
        args.file.write_text(json.dumps(results, indent=1, sort_keys=True))
        print(f"recorded {sum(map(len, results.values()))} episodes in {args.file}")
        return 0
    stored = json.loads(args.file.read_text())
    added: set = set()
    diff = first_difference(stored, results, added=added)
    if diff:
        print(f"behaviour changed: {diff}")
        return 1
    new_fields = f" (new fields: {sorted(added)})" if added else ""
    print(f"identical: {sum(map(len, results.values()))} episodes{new_fields}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
