"""UPEN's path-selection objectives (paper section III-B, III-C) over OMPL candidate paths.

Exploration: candidates are goal-free branches of bounded length from the agent; the chosen one has
the highest MEAN epistemic uncertainty (variance across ensemble members) over the floor the camera
sees while driving it (`path_view.py`, `branch_score` "view"), or over the cells it passes through
("path": paper Eq. 1; the authors' code sums it, which favours long branches). "gain" sums the
variance over the floor in view instead (an information gain in m^2: large uncertain areas over
small very uncertain ones). The camera never sees the floor it stands on, so Eq. 1 scores a branch
by cells driving it cannot reveal.

Point-goal: candidates are independent solves to the goal; for each candidate and member i,
p_i = max P_i(occupied) over the path's cells; with mu, sigma over members and d the path length
divided by `length_norm`, the chosen path minimises mu - a1 * sigma + a2 * d. The variants are
configuration only: upen-occ (a1 = a2 = 0) and upen-greedy (a1 = 0).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from planners import (
    GridPlanningSpace,
    candidate_source,
    check_planner,
    deterministic,
    exploration_branches,
    information_objective,
    objective_support,
    path_cells,
    path_length,
    paths_to_goal,
    point_at_distance,
    ring_goal_branches,
    risk_length_objective,
    share_of_deadline,
)
from upen_pipeline.camera import nearest_floor_seen
from upen_pipeline.geometry import GridSpec
from upen_pipeline.policies.path_view import PathView
from upen_pipeline.policies.plan import Plan
from upen_pipeline.policies.policy import Policy
from upen_pipeline.policies.progress import UnreachablePlaces
from upen_pipeline.policies.uncertain_places import still_uncertain, uncertainty_peaks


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
    replan_budget: float = 1.0  # s one `plan` call may spend in the planner, all its candidates together
    objective: str = "length"  # "ensemble": optimising planners minimise a cost built from the maps
    explore_far: bool = True  # nothing uncertain within a branch: paths to the most uncertain places
    scores: str = "uncertainty"  # "random": random path scores (the upen-random ablation)
    planner_params: dict = field(default_factory=dict)  # OMPL parameters by name, set after range, goal bias
    candidates_from: str = "auto"  # exploration candidates: "tree", "goals" or "auto" (tree where it grows)
    variance_of: str = "free"  # exploration's uncertainty map: variance of P(free) or of P(occupied)
    view_near_m: float = 1.25  # the floor nearer than this is out of the camera's view
    view_far_m: float = 3.0  # the floor farther than this is not mapped
    view_hfov_deg: float = 90.0
    # Local branches scored over the cells they pass ("path", paper Eq. 1) or over the cells the
    # camera sees of the floor while driving them ("view", `path_view.py`; "gain": the sum there, m^2).
    branch_score: str = "view"

    @classmethod
    def from_config(cls, config, **overrides) -> UpenParams:
        """The weights and planner settings of `config`.

        `overrides` are a method's own (upen-occ: a1 = a2 = 0). A planner that cannot be made as
        configured (name, OMPL parameters, candidates_from) is a one-line ValueError here.
        """
        p, policy, s = config.planner, config.policy, config.sensor
        check_planner(p.name, p.params, p.candidates_from)
        values = {
            "a1": policy.a1, "a2": policy.a2, "candidates": p.candidates, "planner": p.name,
            "branch_length": policy.branch_length, "stg_distance": policy.stg_distance,
            "min_uncertainty": policy.min_uncertainty, "range_m": p.step_cells * config.mapping.resolution,
            "goal_bias": p.goal_bias, "max_iterations": p.max_iterations, "time_limit": p.time_limit,
            "replan_budget": p.replan_budget, "objective": resolve_objective(p.objective, p.name),
            "explore_far": policy.explore_far, "variance_of": policy.explore_variance_of,
            "planner_params": dict(p.params), "candidates_from": p.candidates_from,
            "view_near_m": nearest_floor_seen(s.width, s.height, s.hfov_deg, s.camera_height),
            "view_far_m": config.mapping.proj_max_depth, "view_hfov_deg": s.hfov_deg,
            "branch_score": policy.branch_score,
        }
        return cls(**{**values, **overrides})

    def deadline(self) -> float:
        """The `time.perf_counter()` time by which a planning call that starts now must be done."""
        return time.perf_counter() + self.replan_budget


def resolve_objective(setting: str, planner: str) -> str:
    """"ensemble" or "length": what `planner.objective` means for this planner ("auto": the
    ensemble's cost where the planner optimises one)."""
    if setting == "auto":
        return "ensemble" if objective_support(planner) else "length"
    return setting


def grid_space(view, occupancy, unknown, robot_radius: float, occupied_threshold: float) -> GridPlanningSpace:
    """The OMPL space over the view's window: occupancy above the threshold is invalid, unknown is free;
    observed obstacles and bumps are invalid whatever `occupancy` and `unknown` say (every planner's
    space is made here)."""
    spec = view.spec
    occupancy, unknown = view.known_blocked(occupancy, unknown)
    return GridPlanningSpace(occupancy, spec.origin_xy, spec.resolution, robot_radius,
                             occupied_threshold=occupied_threshold, unknown=unknown, unknown_is_free=True)


START_SNAP_M = 1.0


def planning_pose(space: GridPlanningSpace, pose) -> np.ndarray | None:
    """The pose plans start from: the agent's, or at the nearest valid place within START_SNAP_M when
    the inflation margin and its own bump marks cover where it stands (wedged among furniture, every
    planner would otherwise refuse the start, and the agent would get no plan at all)."""
    start = space.nearest_valid(np.asarray(pose[:2], dtype=float), START_SNAP_M)
    return None if start is None else np.array([start[0], start[1], pose[2]])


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


def _random_scores(n: int, seed: int) -> list[float]:
    """Scores of the upen-random ablation: positive, so they pass every gate, and in random order."""
    return list(np.random.default_rng(seed).uniform(1e-3, 1.0, n))


class _UpenPolicy(Policy):
    def __init__(self, params: UpenParams, robot_radius: float, occupied_threshold: float = 0.5):
        self.params, self.robot_radius, self.occupied_threshold = params, robot_radius, occupied_threshold
        self.unreachable = UnreachablePlaces()

    def reset(self) -> None:
        self.unreachable.clear()

    def mark_unreachable(self, xy) -> None:
        """Candidates whose short-term goal lies near `xy` are left out from now on (this episode)."""
        self.unreachable.add(xy)

    def _reachable(self, candidates: list, stgs: list[np.ndarray]) -> list:
        """The candidates (paths, or anything that goes with them) whose short-term goal is not near a
        place the agent got stuck at."""
        if not self.unreachable or not candidates:
            return candidates
        keep = self.unreachable.allows(np.array(stgs))
        return [c for c, ok in zip(candidates, keep, strict=True) if ok]

    def _space(self, view, occupancy, unknown) -> GridPlanningSpace:
        return grid_space(view, occupancy, unknown, self.robot_radius, self.occupied_threshold)

    def stats(self) -> dict:
        """Which objective the planner minimised (never silently length when the ensemble was asked)."""
        p = self.params
        out = {"planner_objective": p.objective, "planner_deterministic": deterministic(p.planner)}
        if p.objective == "ensemble" and not objective_support(p.planner):
            out["planner_objective"] = f"length ({p.planner} cannot take an objective)"
        return out

    def _objective(self, build, cost_map: np.ndarray, spec: GridSpec):
        """The factory of the OMPL objective over `cost_map`, when the ensemble drives the planner."""
        if self.params.objective != "ensemble":
            return None
        return lambda si: build(si, cost_map, spec.origin_xy, spec.resolution)


FAR_REGION_M = 0.5  # a far place stays worth going to while this near it something is still uncertain
LOOKED_AT_M = 1.0  # a place this near one the agent has looked at is not a far place again


class UpenExplore(_UpenPolicy):
    """Paper Eq. 1: the goal-free branch of highest mean ensemble variance (over the floor it lets the
    camera see, or over its own cells: `params.branch_score`).

    When no branch is informative, the agent goes to look at a far uncertain place, and keeps going
    there at later replans (unless a branch is informative again) until it is in view, nothing near
    it is uncertain any more, or it got stuck on the way. Choosing the far place anew at every replan
    made the agent swing between two rooms: the regions' masses change as the map grows, and on
    `test:16` the agent went back and forth between two places for 400 of its 1000 steps.

    A place is looked at, not driven onto: the camera never sees the floor nearer than `view_near_m`
    (1.25 m), so the short-term goal stops that much before the place, and places nearer than that are
    not chosen (standing on an uncertain pocket beside furniture shows nothing of it). A place looked
    at is not chosen again: what stays uncertain after a look (floor behind and under furniture) drew
    the agent back to the same pockets of one room for 600 of 1000 steps on `test:1`, while the
    members agreed the hall beyond its door was free.

    Candidates are branches of one tree grown from the agent (`candidates_from` "tree") or paths to
    goals spread on a ring around it ("goals"), as `params.candidates_from` says ("auto": tree for the
    planners that grow one); asking a tree of a planner that grows none is a ValueError here.
    """

    name = "upen exploration"

    def __init__(self, params: UpenParams, robot_radius: float, occupied_threshold: float = 0.5):
        super().__init__(params, robot_radius, occupied_threshold)
        self.candidates_from = candidate_source(params.planner, params.candidates_from)
        self.far_goal: np.ndarray | None = None  # the far place the agent is on its way to
        self.looked_at = UnreachablePlaces(LOOKED_AT_M)  # far places the agent has been in view of
        self.view = PathView(params.view_near_m, params.view_far_m, params.view_hfov_deg)  # branch_score view

    def reset(self) -> None:
        super().reset()
        self.far_goal = None
        self.looked_at.clear()

    def mark_unreachable(self, xy) -> None:
        """Also gives up the far place: the agent got stuck on its way there."""
        super().mark_unreachable(xy)
        self.far_goal = None

    def stats(self) -> dict:
        """The objective, where the candidates came from and whether the planner is reproducible."""
        return {**super().stats(), "candidates_from": self.candidates_from}

    def plan(self, view, pose, goal, seed) -> Plan | None:
        if not view.predicts:
            return None
        deadline = self.params.deadline()
        space = self._space(view, view.blocked(view.mean[1]), view.unknown)
        variance = view.informative_variance(self.params.variance_of)
        pose = planning_pose(space, pose)
        return None if pose is None else self.explore(space, variance, pose, seed, view.spec, deadline)

    def explore(self, space: GridPlanningSpace, variance, pose, seed: int, spec: GridSpec,
                deadline: float | None = None) -> Plan | None:
        """The best candidate; every solve of the call ends by `deadline` (perf_counter s; None: none)."""
        p = self.params
        objective = self._objective(information_objective, variance, spec)
        if self.candidates_from == "tree":
            branches = exploration_branches(space, pose[:2], k=p.candidates, max_length=p.branch_length,
                                            seed=seed, planner=p.planner, objective_factory=objective,
                                            params=p.planner_params, deadline=deadline)
        else:
            branches = ring_goal_branches(space, pose[:2], k=p.candidates, max_length=p.branch_length,
                                          seed=seed, planner=p.planner, max_iterations=p.max_iterations,
                                          time_limit=p.time_limit, params=p.planner_params,
                                          objective_factory=objective, deadline=deadline)
        branches = self._reachable(branches, [b[-1] for b in branches])
        scores = self._scores(variance, branches, space, spec, seed)
        if branches and max(scores) > p.min_uncertainty:
            best = int(np.argmax(scores))
            return Plan(stg=branches[best][-1], path=branches[best], candidates=branches, scores=scores,
                        reason="max mean uncertainty")
        if not p.explore_far:
            return None
        # The agent has seen everything within reach of a branch (its depth reaches 3 m, a branch
        # 2.5 m): look farther, with paths to the most uncertain places, scored the same way.
        return self._uncertain_places(space, variance, pose, seed, spec, deadline)

    def _scores(self, variance, paths, space: GridPlanningSpace, spec: GridSpec, seed: int) -> list[float]:
        p = self.params
        if p.scores == "random":  # what the objective adds: the same candidates, ranked at random
            return _random_scores(len(paths), seed)
        if p.branch_score == "view":
            return self.view.means(variance, paths, space.blocked, spec)
        if p.branch_score == "gain":  # the variance the view takes in, in m^2 (expected information gain)
            return [s * spec.cell_area for s in self.view.sums(variance, paths, space.blocked, spec)]
        return [mean_along(variance, b, spec) for b in paths]

    def _far_scores(self, masses: list[float], paths, seed: int) -> list[float]:
        """How much uncertainty a far place holds per metre of the way there (its region's variance
        mass / (path length + 1 m)). The mean along the path, the local branches' score, would favour
        short paths into small pockets beside furniture over the large uncertain region beyond a door."""
        if self.params.scores == "random":
            return _random_scores(len(paths), seed)
        return [m / (path_length(path) + 1.0) for m, path in zip(masses, paths, strict=True)]

    def _viewpoint(self, path: np.ndarray) -> np.ndarray:
        """The short-term goal on the way to a far place: `stg_distance` along the path, but never
        nearer to the place than the camera sees the floor."""
        p = self.params
        return point_at_distance(path, min(p.stg_distance, max(path_length(path) - p.view_near_m, p.range_m)))

    def _kept_far_goal(self, space: GridPlanningSpace, variance, pose, seed: int, spec: GridSpec,
                       deadline: float | None) -> Plan | None:
        """The way to the far place chosen before, while it is still worth going to; else None."""
        p, goal = self.params, self.far_goal
        self.far_goal = None
        if goal is None:
            return None
        if np.hypot(*(goal - pose[:2])) < p.view_near_m + p.range_m:
            self.looked_at.add(goal)  # in view now: the next replan chooses anew
            return None
        if not still_uncertain(variance, spec, goal, FAR_REGION_M, 0.0):
            return None
        found = paths_to_goal(space, pose[:2], goal, k=1, planner=p.planner, seed=seed,
                              max_iterations=p.max_iterations, time_limit=p.time_limit, range_m=p.range_m,
                              params=p.planner_params, first_solution=True, deadline=deadline)
        if not found:
            return None
        self.far_goal = goal
        path = found[0].path
        return Plan(stg=self._viewpoint(path), path=path, candidates=[path],
                    scores=[mean_along(variance, path, spec)], reason="max mean uncertainty (far, kept)")

    def _uncertain_places(self, space: GridPlanningSpace, variance, pose, seed: int,
                          spec: GridSpec, deadline: float | None) -> Plan | None:
        p = self.params
        kept = self._kept_far_goal(space, variance, pose, seed, spec, deadline)
        if kept is not None:
            return kept
        # Far places are the most uncertain ones there are, however little: `min_uncertainty` decides
        # whether a local branch is informative, not whether anything is left to learn (with the branch
        # threshold here too the agent fell back to frontiers: 73 instead of 116 m^2 on test:16, T = 1000).
        # A region whose most uncertain place is in the blind zone, or has been in view (the look left it
        # uncertain), stays out: going there shows nothing new. (Masking only the blind zone, so that the
        # rest of such a region still counted, kept the agent circling one room's pockets on `test:1`.)
        peaks = uncertainty_peaks(variance, spec, 3 * p.candidates, 0.0, space)
        goals = [(goal, mass) for goal, mass in peaks
                 if np.hypot(*(goal - pose[:2])) >= p.view_near_m and self.looked_at.allows(goal)]
        goals = goals[:p.candidates]
        paths, masses = [], []
        for i, (goal, mass) in enumerate(goals):
            # A far path is the way to a place its score already chose among the others: an optimising
            # planner takes its first path there rather than refining each of up to 10 for its whole
            # budget (RRTstar: 340 -> ~90 ms a far replan).
            found = paths_to_goal(space, pose[:2], goal, k=1, planner=p.planner, seed=seed + i,
                                  max_iterations=p.max_iterations, time_limit=p.time_limit, range_m=p.range_m,
                                  params=p.planner_params, first_solution=True,
                                  deadline=share_of_deadline(deadline, len(goals) - i))
            if found:
                paths.append(found[0].path)
                masses.append(mass)
        # Not where the agent got stuck, as for the local branches.
        kept = self._reachable(list(zip(paths, masses, strict=True)), [self._viewpoint(q) for q in paths])
        if not kept:
            return None
        paths, masses = [q for q, _ in kept], [m for _, m in kept]
        scores = self._far_scores(masses, paths, seed)
        best = int(np.argmax(scores))
        if not scores[best] > 0.0:
            return None  # nothing uncertain anywhere reachable: the caller falls back to frontiers
        self.far_goal = paths[best][-1]
        return Plan(stg=self._viewpoint(paths[best]), path=paths[best], candidates=paths,
                    scores=scores, reason="max mean uncertainty (far)")


class UpenPointNav(_UpenPolicy):
    """Paper section III-C: the candidate path of lowest mu - a1 * sigma + a2 * d."""

    name = "upen point-goal"

    def __init__(self, params: UpenParams, robot_radius: float, occupied_threshold: float = 0.5):
        super().__init__(params, robot_radius, occupied_threshold)
        self.reset()

    def plan(self, view, pose, goal, seed) -> Plan | None:
        if not view.predicts:
            return None
        deadline = self.params.deadline()
        members = view.beliefs[:, 1]
        occupancy = view.blocked(view.mean[1])
        space = self._space(view, occupancy, view.unknown)
        pose = planning_pose(space, pose)
        if pose is None:
            return None
        return self.choose(space, members, pose, goal, seed, view.spec,
                           objective_factory=self._objective(risk_length_objective, occupancy, view.spec),
                           deadline=deadline)

    def reset(self) -> None:
        super().reset()
        self.replans, self.sigma_decisive = 0, 0

    def stats(self) -> dict:
        return {**super().stats(), "ucb_replans": self.replans, "sigma_decisive": self.sigma_decisive}

    def choose(self, space: GridPlanningSpace, members: np.ndarray, pose, goal, seed: int, spec: GridSpec,
               objective_factory=None, deadline: float | None = None) -> Plan | None:
        """The best of the candidate paths to `goal` on `space`; `members` (N, h, w) P(occupied) on `spec`;
        every solve ends by `deadline` (perf_counter s; None: unbounded)."""
        p = self.params
        paths = paths_to_goal(space, pose[:2], goal, k=p.candidates, planner=p.planner, seed=seed,
                              max_iterations=p.max_iterations, time_limit=p.time_limit, range_m=p.range_m,
                              goal_bias=p.goal_bias, objective_factory=objective_factory,
                              params=p.planner_params, deadline=deadline)
        paths = [c.path for c in paths]
        # The goal is never dropped: when every candidate leads to where the agent got stuck, all stay.
        paths = self._reachable(paths, [point_at_distance(q, p.stg_distance) for q in paths]) or paths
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
