"""Report files: the tables as PATH.md and PATH.json, with each run's command, config and errors."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

from upen_pipeline.config import Config
from upen_pipeline.eval.report import Run, Table
from upen_pipeline.eval.run_dir import flatten_config
from upen_pipeline.eval.summary import MIN_EPISODES_FOR_CI


def config_changes(config: dict) -> dict:
    """Dotted keys of `config` that differ from the built-in defaults (what makes this run this run)."""
    default = flatten_config(Config().model_dump(mode="json"))
    return {k: v for k, v in flatten_config(config).items() if default.get(k) != v}


def provenance(runs: Sequence[Run]) -> list[dict]:
    return [{"dir": str(r.path), "command": r.command, "config_file": str(r.path / "config.yaml"),
             "config": r.config, "changed": config_changes(r.config), "episodes": len(r.results),
             "ok": len(r.ok), "errors": r.errors} for r in runs]


def provenance_markdown(runs: Sequence[Run]) -> str:
    lines = ["### Runs (command and config of each)", ""]
    for r in runs:
        changed = ", ".join(f"{k}={v}" for k, v in config_changes(r.config).items() if k != "eval.out")
        lines.append(f"- `{r.path}` — {len(r.ok)}/{len(r.results)} episodes ok")
        lines.append(f"  - command: `{r.command or '(not recorded: run unfinished)'}`")
        lines.append(f"  - config: `{r.path / 'config.yaml'}` "
                     f"(differs from defaults in: {changed or 'nothing'})")
        for e in r.errors[:3]:
            lines.append(f"  - error: {e}")
        if len(r.errors) > 3:
            lines.append(f"  - ... and {len(r.errors) - 3} more errors (see episodes.jsonl)")
    return "\n".join(lines) + "\n"


CI_NOTE = ("Mean ± 95% confidence interval (Student t) over episodes; [low, high] where the metric's range "
           f"(e.g. 0-100 %, areas >= 0) clips the interval; with fewer than {MIN_EPISODES_FOR_CI} episodes "
           "the mean and their number (n = 2).")


def write_report(path: str | Path, title: str, tables: Sequence[Table], runs: Sequence[Run],
                 command: str = "", extra: dict | None = None, figures: Sequence[str | Path] = (),
                 notes: Sequence[str] = ()) -> tuple[Path, Path]:
    """Write PATH.md and PATH.json (tables, figures, notes such as runs not run, each run's command and
    config)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    md = [f"# {title}", ""]
    if command:
        md += [f"Produced by: `{command}`", ""]
    md += [CI_NOTE, ""]
    for t in tables:
        md += [t.markdown(), ""]
    for f in figures:
        rel = Path(f).relative_to(path.parent) if Path(f).is_relative_to(path.parent) else Path(f)
        md.append(f"![{rel.stem}]({rel})")
    if figures:
        md.append("")
    if notes:
        md += ["### Not run / errors", ""] + [f"- {n}" for n in notes] + [""]
    md.append(provenance_markdown(runs))
    md_path, json_path = path.with_suffix(".md"), path.with_suffix(".json")
    md_path.write_text("\n".join(md))
    data = {"title": title, "command": command, "tables": [t.to_dict() for t in tables],
            "figures": [str(f) for f in figures], "notes": list(notes), "runs": provenance(runs),
            **(extra or {})}
    json_path.write_text(json.dumps(json_safe(data), indent=2, allow_nan=False))
    return md_path, json_path


def json_safe(obj):
    """NaN / inf -> None and paths -> str, recursively: strict JSON that any reader accepts."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj
