"""The README's Python API example runs as written (only its step count is cut), so it cannot drift."""

import re
from pathlib import Path

import numpy as np

from upen_pipeline.geometry import between

README = Path(__file__).parents[1] / "README.md"
STEPS = 4


def python_api_example() -> str:
    text = README.read_text()
    section = text.split("\n## Python API\n", 1)[1].split("\n## ", 1)[0]
    (block,) = re.findall(r"```python\n(.*?)```", section, flags=re.DOTALL)
    return block


def test_readme_python_api_example_runs():
    code = python_api_example()
    assert "import upen_pipeline" in code and "agent.act(obs)" in code
    assert code.count("range(500)") == 1
    namespace: dict = {}
    exec(compile(code.replace("range(500)", f"range({STEPS})"), str(README), "exec"), namespace)
    env, agent, obs = namespace["env"], namespace["agent"], namespace["obs"]
    assert agent.steps == STEPS and env.observation_space.contains(obs)
    truth = env.unwrapped.ground_truth()
    assert truth.steps == STEPS
    # No gt_pose was passed: the agent's poses came from the gps / compass observations, i.e. the truth.
    true = np.array([between(truth.start_pose, p) for p in truth.trajectory[:STEPS]])
    np.testing.assert_allclose(np.array(agent.trajectory), true, atol=1e-5)
    env.close()
