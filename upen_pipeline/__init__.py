"""UPEN as a classical-robotics pipeline: embedded simulator, mapping, OMPL planning, evaluation.

Importing the package registers the simulator with Gymnasium (`UPEN/Explore-v0`, `UPEN/PointNav-v0`);
registration only records where the environment lives, so torch and Open3D load on the first
`gymnasium.make`, not here.
"""

from __future__ import annotations

# id -> (task, step budget): T = 500, the paper's first snapshot and `eval.steps`' default.
GYM_ENVS = {"UPEN/Explore-v0": ("explore", 500), "UPEN/PointNav-v0": ("pointnav", 500)}


def register_envs() -> None:
    """Register the Gymnasium ids once (a second call does nothing); also the `gymnasium.envs` plugin hook."""
    # From the registration module: a plugin hook runs while `gymnasium` itself is still importing.
    from gymnasium.envs.registration import register, registry

    for env_id, (task, steps) in GYM_ENVS.items():
        if env_id not in registry:
            register(id=env_id, entry_point="upen_pipeline.sim.env:UpenEnv", kwargs={"task": task},
                     max_episode_steps=steps)


register_envs()
