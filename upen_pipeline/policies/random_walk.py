"""A random-walk reference for exploration: a short-term goal 2 m away in a random direction."""

from __future__ import annotations

import numpy as np

from upen_pipeline.policies.plan import Plan
from upen_pipeline.policies.policy import Policy


class RandomWalk(Policy):
    name = "random walk"

    def __init__(self, distance: float = 2.0):
        self.distance = distance

    def plan(self, view, pose, goal, seed) -> Plan:
        angle = np.random.default_rng(seed).uniform(-np.pi, np.pi)
        stg = pose[:2] + self.distance * np.array([np.cos(angle), np.sin(angle)])
        return Plan(stg=stg, path=np.array([pose[:2], stg]), reason="random walk")
