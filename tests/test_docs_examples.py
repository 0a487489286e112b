"""The method example of docs/extending.md runs as written, so the docs cannot drift from the code."""

import json
import re
from pathlib import Path

from upen_pipeline.cli import run as run_cli
from upen_pipeline.policies import registry

DOC = Path(__file__).resolve().parent.parent / "docs" / "extending.md"


def test_the_new_method_example_registers_and_runs_from_the_cli(tmp_path):
    block = re.search(r"```python\n(.*?)```", DOC.read_text(), re.S).group(1)
    try:
        exec(compile(block, str(DOC), "exec"), {})  # the docs' own example
        out = tmp_path / "run"
        code = run_cli.main(["--task", "explore", "--method", "most-unknown", "--scenes", "test:0",
                             "--episodes", "1", "--steps", "30", "--out", str(out), "--set",
                             "sensor.width=64", "--set", "sensor.height=64", "--backend", "serial"])
        assert code == 0
        (result,) = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
        assert result["status"] == "ok" and result["plan_modes"] == {"most unknown": result["plans"]}
    finally:
        registry._METHODS.pop("most-unknown", None)
