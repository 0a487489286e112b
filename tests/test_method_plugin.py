"""A method added from outside the product runs from the command line: one policy + one register."""

import json

import numpy as np
import pytest

from upen_pipeline.cli import run as run_cli
from upen_pipeline.policies import registry
from upen_pipeline.policies.plan import Plan
from upen_pipeline.policies.policy import Chain, Policy
from upen_pipeline.policies.registry import Method, get_method, method_names, register


class AlwaysEast(Policy):
    """Head one metre east of wherever the agent is: trivial, and easy to recognise in the results."""

    name = "always east"

    def __init__(self):
        self.calls = 0

    def plan(self, view, pose, goal, seed):
        self.calls += 1
        stg = pose[:2] + np.array([1.0, 0.0])
        return Plan(stg=stg, path=np.array([pose[:2], stg]), reason="east")

    def stats(self):
        return {"east_calls": self.calls}


@pytest.fixture
def always_east():
    register(Method("always-east", {"explore": lambda config, method: Chain([AlwaysEast()])}, label="East"))
    yield
    registry._METHODS.pop("always-east")  # keep the other tests' method lists as shipped


def test_a_method_registered_from_a_test_runs_from_the_cli(tmp_path, always_east):
    assert "always-east" in method_names("explore") and "always-east" not in method_names("pointnav")
    assert get_method("always-east").label == "East"
    out = tmp_path / "run"
    code = run_cli.main([
        "--task", "explore", "--method", "always-east", "--scenes", "test:0", "--episodes", "1",
        "--steps", "40", "--out", str(out), "--set", "sensor.width=64", "--set", "sensor.height=64",
    ])
    assert code == 0
    (result,) = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert result["status"] == "ok" and result["method"] == "always-east"
    assert result["plan_modes"].get("east", 0) >= 1 and result["east_calls"] >= 1


def test_an_unknown_method_is_a_one_line_error(capsys):
    code = run_cli.main(
        ["--task", "explore", "--set", "policy.method=nope", "--episodes", "1", "--steps", "5"]
    )
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "unknown policy.method 'nope'" in err and "upen" in err
