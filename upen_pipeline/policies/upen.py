"""UPEN's path-selection objectives (paper section III-B, III-C) over OMPL candidate paths.

Exploration: candidates are goal-free branches of bounded length from the agent; the chosen one has
the highest MEAN epistemic uncertainty (variance across ensemble members of P(occupied)) over the
cells it passes through (paper Eq. 1; the authors' code sums it, which favours long branches).

Point-goal: candidates are independent solves to the goal; for each candidate and member i,
p_i = max P_i(occupied) over the path's cells; with mu, sigma over members and d the path length
divided by `length_norm`, the chosen path minimises mu - a1 * sigma + a2 * d. The variants are
configuration only: upen-occ (a1 = a2 = 0) and upen-greedy (a1 = 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planners import (
    GridPlanningSpace,
    exploration_branches,
    information_objective,
    objective_support,
    path_cells,
    path_length,
    paths_to_goal,
    point_at_distance,
    risk_length_objective,
)
from upen_pipeline.geometry import GridSpec
from upen_pipeline.policies.plan import Plan
from upen_pipeline.policies.policy import Policy


@dataclass
class UpenParams:
    a1: float = 0.1
    a2: float = 0.5
    candidates: int = 10
    planner: str = "RRT"
    branch_length: float = 2.5
    stg_distance: float = 2.5
    min_uncertainty: float = 0.0  # below this best mean variance, exploration falls back to frontiers
    length_norm: float = 25.0  # the authors' "pseudo max length": 100 nodes of 0.25 m
    range_m: float = 0.25
    goal_bias: float = 0.2
    max_iterations: int = 2500
    time_limit: float = 0.5
    objective: str = "length"  # "ensemble": optimising planners minimise a cost built from the maps
    explore_far: bool = True  # nothing uncertain within a branch: paths to the most uncertain places
    scores: str = "uncertainty"  # "random": random path scores (the upen-random ablation)

    @classmethod
    def from_config(cls, config, **overrides) -> UpenParams:
        """The weights and planner settings of `config`.

        `overrides` are a method's own (upen-occ: a1 = a2 = 0).
        """
        p, policy = config.planner, config.policy
        values = {
            "a1": policy.a1, "a2": policy.a2, "candidates": p.candidates, "planner": p.name,
            "branch_length": policy.branch_length, "stg_distance": policy.stg_distance,
            "min_uncertainty": policy.min_uncertainty, "range_m": p.step_cells * config.mapping.resolution,
            "goal_bias": p.goal_bias, "max_iterations": p.max_iterations, "time_limit": p.time_limit,
            "objective": resolve_objective(p.objective, p.name), "explore_far": policy.explore_far,
        }
        return cls(**{**values, **overrides})


def resolve_objective(setting: str, planner: str) -> str:
    """"ensemble" or "length": what `planner.objective` means for this planner ("auto": the
    ensemble's cost where the planner optimises one)."""
    if setting == "auto":
        return "ensemble" if objective_support(planner) else "length"
    return setting


def grid_space(view, occupancy, unknown, robot_radius: float, occupied_threshold: float) -> GridPlanningSpace:
    """The OMPL space over the view's window: occupancy above the threshold is invalid, unknown is free."""
    spec = view.spec
    return GridPlanningSpace(occupancy, spec.origin_xy, spec.resolution, robot_radius,
                             occupied_threshold=occupied_threshold, unknown=unknown, unknown_is_free=True)


def mean_along(values: np.ndarray, path: np.ndarray, spec: GridSpec) -> float:
    cells = path_cells(path, spec.origin_xy, spec.resolution, spec.shape)
    return float(values[cells[:, 0], cells[:, 1]].mean()) if len(cells) else 0.0


def ucb_scores(member_occupancy: np.ndarray, paths: list[np.ndarray], spec: GridSpec, p: UpenParams):
    """mu - a1*sigma + a2*d per path (lower is better), with its parts for reporting."""
    scores, parts = [], []
    for path in paths:
        cells = path_cells(path, spec.origin_xy, spec.resolution, spec.shape)
        per_member = member_occupancy[:, cells[:, 0], cells[:, 1]].max(axis=1)
        mu = float(per_member.mean())
        sigma = float(per_member.std(ddof=1)) if len(per_member) > 1 else 0.0
        d = path_length(path) / p.length_norm
        scores.append(mu - p.a1 * sigma + p.a2 * d)
        parts.append((mu, sigma, d))
    return scores, parts


def uncertainty_peaks(variance: np.ndarray, spec: GridSpec, pose, k: int, floor: float,
                      space: GridPlanningSpace) -> list[np.ndarray]:
    """Up to k valid places of locally maximal uncertainty (one per uncertain region, largest first)."""
    from scipy import ndimage

    positive = variance[variance > 0]
    positive_median = float(np.quantile(positive, 0.5)) if positive.size else floor
    hot = variance > max(floor, positive_median)
    labels, n = ndimage.label(hot, structure=np.ones((3, 3)))
    if n == 0:
        return []
    sizes = ndimage.sum(hot, labels, index=np.arange(1, n + 1))
    peaks = ndimage.maximum_position(variance, labels, index=np.arange(1, n + 1))
    goals = []
    for i in np.argsort(-sizes, kind="stable"):
        xy = spec.cell_to_world(np.array(peaks[i]))
        snapped = space.nearest_valid(xy, 0.5)
        if snapped is not None:
            goals.append(snapped)
        if len(goals) == k:
            break
    return goals


def _cut(path: np.ndarray, length: float) -> np.ndarray:
    """The first `length` metres of a polyline."""
    steps = np.hypot(*np.diff(path, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(steps)])
    keep = path[s < length]
    return np.vstack([keep, point_at_distance(path, length)])


class _UpenPolicy(Policy):
    def __init__(self, params: UpenParams, robot_radius: float, occupied_threshold: float = 0.5):
        self.params, self.robot_radius, self.occupied_threshold = params, robot_radius, occupied_threshold

    def _space(self, view, occupancy, unknown) -> GridPlanningSpace:
        return grid_space(view, occupancy, unknown, self.robot_radius, self.occupied_threshold)

    def stats(self) -> dict:
        """Which objective the planner minimised (never silently length when the ensemble was asked)."""
        p = self.params
        if p.objective == "ensemble" and not objective_support(p.planner):
            return {"planner_objective": f"length ({p.planner} cannot take an objective)"}
        return {"planner_objective": p.objective}

    def _objective(self, build, cost_map: np.ndarray, spec: GridSpec):
        """The factory of the OMPL objective over `cost_map`, when the ensemble drives the planner."""
        if self.params.objective != "ensemble":
            return None
        return lambda si: build(si, cost_map, spec.origin_xy, spec.resolution)


class UpenExplore(_UpenPolicy):
    """Paper Eq. 1: the goal-free branch of highest mean ensemble variance."""

    name = "upen exploration"

    def plan(self, view, pose, goal, seed) -> Plan | None:
        if not view.predicts:
            return None
        space = self._space(view, view.blocked(view.mean[1]), view.unknown)
        return self.explore(space, view.informative_variance(), pose, seed, view.spec)

    def explore(self, space: GridPlanningSpace, variance, pose, seed: int, spec: GridSpec) -> Plan | None:
        p = self.params
        try:
            objective = self._objective(information_objective, variance, spec)
            branches = exploration_branches(space, pose[:2], k=p.candidates, max_length=p.branch_length,
                                            seed=seed, planner=p.planner, objective_factory=objective)
        except ValueError as e:
            if "does not grow a single tree" not in str(e):
                raise
            branches = self._ring_branches(space, pose, seed)
        scores = self._scores(variance, branches, spec, seed)
        if branches and max(scores) > p.min_uncertainty:
            best = int(np.argmax(scores))
            return Plan(stg=branches[best][-1], path=branches[best], candidates=branches, scores=scores,
                        reason="max mean uncertainty")
        if not p.explore_far:
            return None
        # The agent has seen everything within reach of a branch (its depth reaches 3 m, a branch
        # 2.5 m): look farther, with paths to the most uncertain places, scored the same way.
        return self._uncertain_places(space, variance, pose, seed, spec)

    def _scores(self, variance, paths, spec: GridSpec, seed: int) -> list[float]:
        if self.params.scores == "random":  # what the objective adds: the same candidates, ranked at random
            return list(np.random.default_rng(seed).uniform(1e-3, 1.0, len(paths)))
        return [mean_along(variance, b, spec) for b in paths]

    def _uncertain_places(self, space: GridPlanningSpace, variance, pose, seed: int,
                          spec: GridSpec) -> Plan | None:
        p = self.params
        goals = uncertainty_peaks(variance, spec, pose, p.candidates, p.min_uncertainty, space)
        paths = []
        for i, goal in enumerate(goals):
            found = paths_to_goal(space, pose[:2], goal, k=1, planner=p.planner, seed=seed + i,
                                  max_iterations=p.max_iterations, time_limit=p.time_limit, range_m=p.range_m)
            if found:
                paths.append(found[0].path)
        if not paths:
            return None
        scores = self._scores(variance, paths, spec, seed)
        best = int(np.argmax(scores))
        if not scores[best] > p.min_uncertainty:
            return None  # nothing uncertain anywhere reachable: the caller falls back to frontiers
        return Plan(stg=point_at_distance(paths[best], p.stg_distance), path=paths[best], candidates=paths,
                    scores=scores, reason="max mean uncertainty (far)")

    def _ring_branches(self, space: GridPlanningSpace, pose, seed: int) -> list[np.ndarray]:
        """Goal-free candidates for planners that do not grow one tree from the agent (bidirectional,
        batch): paths to spread-out valid goals in the ring [0.6, 1] x branch_length, cut at that length."""
        p = self.params
        rng = np.random.default_rng(seed)
        angles = rng.uniform(-np.pi, np.pi, 8 * p.candidates)
        radii = p.branch_length * rng.uniform(0.6, 1.0, angles.size)
        goals = pose[:2] + radii[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=1)
        inside = (goals >= space.low).all(axis=1) & (goals <= space.high).all(axis=1)
        goals = goals[inside]
        goals = goals[space.is_valid(goals)] if len(goals) else goals
        chosen: list[np.ndarray] = []
        for g in goals:  # greedy spread: keep goals at least a third of the ring apart
            if all(np.hypot(*(g - c)) > p.branch_length / 3 for c in chosen):
                chosen.append(g)
            if len(chosen) == p.candidates:
                break
        branches = []
        for i, goal in enumerate(chosen):
            found = paths_to_goal(space, pose[:2], goal, k=1, planner=p.planner, seed=seed + i,
                                  max_iterations=p.max_iterations, time_limit=p.time_limit)
            if found:
                path = found[0].path
                if path_length(path) > p.branch_length:
                    path = _cut(path, p.branch_length)
                branches.append(path)
        return branches


class UpenPointNav(_UpenPolicy):
    """Paper section III-C: the candidate path of lowest mu - a1 * sigma + a2 * d."""

    name = "upen point-goal"

    def __init__(self, params: UpenParams, robot_radius: float, occupied_threshold: float = 0.5):
        super().__init__(params, robot_radius, occupied_threshold)
        self.reset()

    def plan(self, view, pose, goal, seed) -> Plan | None:
        if not view.predicts:
            return None
        members = view.beliefs[:, 1]
        occupancy = view.blocked(view.mean[1])
        return self.choose(self._space(view, occupancy, view.unknown), members, pose, goal, seed, view.spec,
                           objective_factory=self._objective(risk_length_objective, occupancy, view.spec))

    def reset(self) -> None:
        self.replans, self.sigma_decisive = 0, 0

    def stats(self) -> dict:
        return {**super().stats(), "ucb_replans": self.replans, "sigma_decisive": self.sigma_decisive}

    def choose(self, space: GridPlanningSpace, members: np.ndarray, pose, goal, seed: int, spec: GridSpec,
               objective_factory=None) -> Plan | None:
        """The best of the candidate paths to `goal` on `space`; `members` (N, h, w) P(occupied) on `spec`."""
        p = self.params
        paths = paths_to_goal(space, pose[:2], goal, k=p.candidates, planner=p.planner, seed=seed,
                              max_iterations=p.max_iterations, time_limit=p.time_limit, range_m=p.range_m,
                              goal_bias=p.goal_bias, objective_factory=objective_factory)
        paths = [c.path for c in paths]
        if not paths:
            return None
        scores, parts = ucb_scores(members, paths, spec, p)
        best = int(np.argmin(scores))
        # Does the sigma term decide? The argmin of mu + a2*d alone, compared with the full score's.
        without_sigma = int(np.argmin([mu + p.a2 * d for mu, _, d in parts]))
        self.replans += 1
        self.sigma_decisive += int(without_sigma != best)
        stg = point_at_distance(paths[best], p.stg_distance)
        return Plan(stg=stg, path=paths[best], candidates=paths, scores=scores, reason="ucb")
