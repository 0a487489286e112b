"""Several candidate paths per planning call: reseeded solves to a goal, branches of one tree, or paths
to goals spread on a ring around the start (for planners that grow no single tree).

Determinism: OMPL's global RNG is seeded from `seed` at the start of every call and solves are
bounded by iterations, so the same seed on the same space gives identical paths (unless the
time cap cuts a solve short, or the planner is PRM / PRMstar, which only accept a time limit);
`time_cuts.py` counts the solves time decided.

Budget: every function takes an optional `deadline` (a `time.perf_counter()` value) shared by all
its solves: no solve starts after it, and each gets at most its share of the time left (what is
left / the solves still to run), so a planner that always spends its whole time limit (PRM,
PRMstar) cannot make a planning call run past the deadline either.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from numbers import Real

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from scipy.spatial.distance import directed_hausdorff

from .paths import path_length, point_at_distance, resample
from .registry import make_planner, planner_info, seed_ompl
from .space import GridPlanningSpace
from .time_cuts import count_time_cuts, solve_bounded
from .traits import python_objective_settings, use_objective

ObjectiveFactory = Callable[[ob.SpaceInformation], ob.OptimizationObjective]
PlannerParams = Mapping[str, object]


@dataclass(frozen=True)
class Candidate:
    """A planned path (N, 2) of world (x, y) from the (snapped) start."""

    path: np.ndarray
    length: float
    exact: bool  # reached the goal within tolerance (False: the planner's closest approach)


def check_deadline(deadline: float | None) -> None:
    """A deadline is None or a finite `time.perf_counter()` value (one-line ValueError otherwise)."""
    if deadline is not None and not (isinstance(deadline, Real) and math.isfinite(deadline)):
        raise ValueError(f"deadline must be a finite time.perf_counter() value or None, got {deadline!r}")


def solve_time(time_limit: float, deadline: float | None, solves_left: int = 1) -> float:
    """Seconds the next solve may take: `time_limit`, cut to its share of the time left before
    `deadline` among `solves_left` solves; 0.0 when the deadline has passed (start no solve)."""
    if deadline is None:
        return float(time_limit)
    left = deadline - time.perf_counter()
    return min(float(time_limit), left / max(1, solves_left)) if left > 0 else 0.0


def share_of_deadline(deadline: float | None, parts_left: int) -> float | None:
    """The deadline of the next of `parts_left` equal parts of the time left (None: no deadline)."""
    if deadline is None:
        return None
    now = time.perf_counter()
    return now + max(0.0, deadline - now) / max(1, parts_left)


def _to_xy(path: og.PathGeometric) -> np.ndarray:
    return np.array([[s[0], s[1]] for s in path.getStates()], dtype=np.float64).reshape(-1, 2)


def _snap(space: GridPlanningSpace, xy, name: str, snap_radius: float | None) -> np.ndarray | None:
    space.require_inside(xy, name)
    radius = space.robot_radius + 2 * space.resolution if snap_radius is None else float(snap_radius)
    return space.nearest_valid(xy, radius)


def paths_to_goal(
    space: GridPlanningSpace,
    start_xy,
    goal_xy,
    k: int = 10,
    planner: str = "RRT",
    seed: int = 0,
    max_iterations: int = 20000,
    time_limit: float = 1.0,
    objective_factory: ObjectiveFactory | None = None,
    goal_tolerance: float = 0.1,
    simplify: bool = False,
    range_m: float | None = None,
    goal_bias: float | None = None,
    snap_radius: float | None = None,
    allow_approximate: bool = False,
    planner_settings: dict | None = None,
    params: PlannerParams | None = None,
    deadline: float | None = None,
    first_solution: bool = False,
) -> list[Candidate]:
    """Up to `k` paths from start to goal, one per independent seeded solve.

    Start and goal are snapped to the nearest valid state within `snap_radius` (default
    robot_radius + 2 cells); `goal_tolerance` is measured from the snapped goal and every path
    starts at the snapped start. Returns [] when either cannot be snapped or the goal is not
    reachable; only exact solutions are returned unless `allow_approximate`. `time_limit` caps
    each solve in seconds. `objective_factory(si)` builds the objective for every solve; planners
    that cannot use it plan without it (warned once per planner name). `planner_settings` go to
    make_planner (e.g. {"KNearest": False} makes RRTstar's Python-objective calls ~50x fewer), then
    `params`, OMPL parameters by their declared names ({"range": 0.4}), override everything.
    `deadline` (perf_counter s): no solve starts after it, solve i gets at most (time left) / (k - i).
    `first_solution`: an optimising planner (RRT*, BIT*, ...) stops at its first path instead of refining
    it for its whole iteration budget (the objective's cost threshold is set to infinity).
    """
    check_deadline(deadline)
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    if goal_tolerance < 0:
        raise ValueError(f"goal_tolerance must be >= 0 m, got {goal_tolerance}")
    planner_info(planner)  # resolve a new name before seeding: resolving builds a planner (draws a seed)
    start = _snap(space, start_xy, "start_xy", snap_radius)
    goal = _snap(space, goal_xy, "goal_xy", snap_radius)
    with_objective = objective_factory is not None and use_objective(planner)
    if start is None or goal is None:
        return []
    if not allow_approximate and not space.maybe_connected(start, goal, goal_tolerance):
        return []

    settings = {**(python_objective_settings(planner) if with_objective else {}), **(planner_settings or {})}
    setup = _Solve(planner, max_iterations, float(goal_tolerance), range_m, goal_bias, settings, params,
                   objective_factory if with_objective else None, simplify, allow_approximate, first_solution)
    seed_ompl(seed)
    out: list[Candidate] = []
    for i in range(k):
        limit = solve_time(time_limit, deadline, k - i)
        if limit <= 0:  # the planning call's budget is spent: what was found so far is the answer
            count_time_cuts(k - i)
            break
        found = setup.run(space, start, goal, limit)
        if found is not None:
            out.append(found)
    return out


@dataclass(frozen=True)
class _Solve:
    """One seeded start-to-goal solve, as `paths_to_goal` configures it."""

    planner: str
    max_iterations: int
    goal_tolerance: float
    range_m: float | None
    goal_bias: float | None
    settings: dict
    params: PlannerParams | None
    objective_factory: ObjectiveFactory | None
    simplify: bool
    allow_approximate: bool
    first_solution: bool = False

    def run(self, space: GridPlanningSpace, start, goal, limit: float) -> Candidate | None:
        si = space.si
        pdef = ob.ProblemDefinition(si)
        pdef.setStartAndGoalStates(space.state(*start), space.state(*goal), self.goal_tolerance)
        objective = self.objective_factory(si) if self.objective_factory is not None else None
        if self.first_solution:
            # Any path satisfies an infinite threshold: optimising planners return their first one.
            objective = objective if objective is not None else ob.PathLengthOptimizationObjective(si)
            objective.setCostThreshold(ob.Cost(float("inf")))
        if objective is not None:
            pdef.setOptimizationObjective(objective)  # must precede planner.setup()
        solver = make_planner(self.planner, si, range_m=self.range_m, goal_bias=self.goal_bias,
                              params=self.params, **self.settings)
        solver.setProblemDefinition(pdef)
        solver.setup()
        solve_bounded(solver, self.planner, self.max_iterations, limit)
        exact = pdef.hasExactSolution()
        if not (exact or (self.allow_approximate and pdef.hasApproximateSolution())):
            return None
        path = og.PathGeometric(pdef.getSolutionPath())
        if self.simplify:
            og.PathSimplifier(si, pdef.getGoal(), objective).simplifyMax(path)
        xy = _to_xy(path)
        return Candidate(path=xy, length=path_length(xy), exact=bool(exact))


# ---------------------------------------------------------------------------------- branches
def _read_tree(planner: ob.Planner, si: ob.SpaceInformation, name: str):
    """Vertices (n, 2), parent index (-1 at the root) and root index of a planner's tree."""
    data = ob.PlannerData(si)
    planner.getPlannerData(data)
    n = data.numVertices()
    if n == 0 or data.numStartVertices() != 1:
        raise ValueError(f"planner {name} does not grow a single tree from the start")
    root = data.getStartIndex(0)
    xy = np.empty((n, 2))
    parent = np.full(n, -1, dtype=np.int64)
    for v in range(n):
        s = data.getVertex(v).getState()
        xy[v] = s[0], s[1]
        incoming = data.getIncomingEdges(v)
        if v != root:
            if len(incoming) != 1:
                raise ValueError(f"planner {name} does not grow a single tree from the start")
            parent[v] = incoming[0]
    return xy, parent, root


def _cost_to_root(xy: np.ndarray, parent: np.ndarray) -> np.ndarray:
    """Path length from the root to every vertex (pointer doubling: O(n log depth), vectorised)."""
    has_parent = parent >= 0
    cost = np.zeros(len(xy))
    cost[has_parent] = np.hypot(*(xy[has_parent] - xy[parent[has_parent]]).T)
    ancestor = parent.copy()
    for _ in range(int(np.ceil(np.log2(len(xy) + 1))) + 1):
        up = ancestor >= 0
        if not up.any():
            return cost
        cost[up] += cost[ancestor[up]]  # right-hand sides read the old arrays: a simultaneous jump
        ancestor[up] = ancestor[ancestor[up]]
    raise ValueError("planner data is not a tree (it has a cycle)")


def _chain(v: int, parent: np.ndarray, xy: np.ndarray) -> np.ndarray:
    chain = [v]
    while parent[chain[-1]] >= 0:
        chain.append(int(parent[chain[-1]]))
    return xy[chain[::-1]]


def _last_valid_point(space: GridPlanningSpace, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The point nearest to b on the accepted motion a -> b that is itself a valid state.

    Points between OMPL's motion samples touch only free cells but need not pass the state
    check; stepping back from b by quarter cells reaches one (a itself is valid).
    """
    n = max(1, int(np.ceil(np.hypot(*(b - a)) / (0.25 * space.resolution))))
    t = np.linspace(1.0, 0.0, n + 1)[:, None]
    points = a + t * (b - a)
    return points[int(np.argmax(space.is_valid(points)))]


def _farthest_points(points: np.ndarray, seed_point: np.ndarray, k: int, min_separation: float) -> list[int]:
    """Greedy farthest-point selection, seeded with `seed_point` so ends near it come last."""
    nearest = np.hypot(*(points - seed_point).T)
    chosen: list[int] = []
    while len(chosen) < k:
        i = int(np.argmax(nearest))
        if nearest[i] <= min_separation:
            break
        chosen.append(i)
        nearest = np.minimum(nearest, np.hypot(*(points - points[i]).T))
    return chosen


def exploration_branches(
    space: GridPlanningSpace,
    start_xy,
    k: int = 10,
    max_length: float = 2.5,
    seed: int = 0,
    iterations: int = 2000,
    planner: str = "RRT",
    range_m: float | None = None,
    time_limit: float = 1.0,
    snap_radius: float | None = None,
    objective_factory: ObjectiveFactory | None = None,
    params: PlannerParams | None = None,
    deadline: float | None = None,
) -> list[np.ndarray]:
    """Up to `k` goal-free candidate paths of length <= `max_length` m from the agent.

    Grows one tree (RRT by default, step `range_m`, default max_length / 10) for `iterations`
    iterations inside the disk of radius `max_length` around the (snapped) start, with a goal
    that is never satisfied. Every root-to-leaf branch is cut at `max_length`; the k branches
    whose end points are farthest apart (and from the start) are returned, each starting at the
    snapped start. [] when the start cannot be snapped or the tree never leaves it. `params` (OMPL
    parameters by name) override the range and the zero goal bias. A planner that grows no single tree
    is a ValueError (`traits.grows_tree`; `ring_goal_branches` serves those). The one solve stops at
    `deadline` (perf_counter s) at the latest; past it, no tree is grown ([]).
    """
    check_deadline(deadline)
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    if not max_length > 0:
        raise ValueError(f"max_length must be > 0 m, got {max_length}")
    planner_info(planner)  # resolve a new name before seeding: resolving builds a planner (draws a seed)
    start = _snap(space, start_xy, "start_xy", snap_radius)
    with_objective = objective_factory is not None and use_objective(planner)
    limit = solve_time(time_limit, deadline)
    if start is None:
        return []
    if limit <= 0:
        count_time_cuts()
        return []

    low = (max(space.low[0], start[0] - max_length), max(space.low[1], start[1] - max_length))
    high = (min(space.high[0], start[0] + max_length), min(space.high[1], start[1] + max_length))
    _, si, _ = space.make_space_information(low, high, disk_center=start, disk_radius=max_length)

    seed_ompl(seed)
    pdef = ob.ProblemDefinition(si)
    # A negative goal threshold is never satisfied: the tree just keeps growing.
    pdef.setStartAndGoalStates(space.state(*start, si=si), space.state(*start, si=si), -1.0)
    if with_objective:
        pdef.setOptimizationObjective(objective_factory(si))
    settings = python_objective_settings(planner) if with_objective else {}
    tree = make_planner(planner, si, range_m=range_m or max_length / 10, goal_bias=0.0, params=params,
                        **settings)
    tree.setProblemDefinition(pdef)
    tree.setup()
    solve_bounded(tree, planner, iterations, limit)
    if pdef.hasExactSolution():  # bidirectional / batch planners "reach" the goal state regardless
        raise ValueError(
            f"planner {planner} does not grow a single tree from the start (it ignores the never-satisfied "
            "goal); ring_goal_branches serves such planners"
        )

    return _branches_of_tree(space, *_read_tree(tree, si, planner), k, max_length)


def _branches_of_tree(space: GridPlanningSpace, xy: np.ndarray, parent: np.ndarray, root: int, k: int,
                      max_length: float) -> list[np.ndarray]:
    """The k branches of a tree (vertices `xy`, `parent` indices) whose ends lie farthest apart: one
    candidate per edge crossing `max_length` (cut on it) and per leaf that stays inside."""
    cost = _cost_to_root(xy, parent)
    has_parent = parent >= 0
    is_leaf = np.ones(len(xy), dtype=bool)
    is_leaf[parent[has_parent]] = False
    p_cost = np.where(has_parent, cost[np.maximum(parent, 0)], 0.0)
    crossing = np.flatnonzero(has_parent & (p_cost < max_length) & (cost >= max_length))
    inside_leaves = np.flatnonzero(is_leaf & has_parent & (cost < max_length))
    t = (max_length - p_cost[crossing]) / np.maximum(cost[crossing] - p_cost[crossing], 1e-12)
    cut = xy[parent[crossing]] + t[:, None] * (xy[crossing] - xy[parent[crossing]])
    ends = np.concatenate([cut, xy[inside_leaves]])
    if len(ends) == 0:
        return []
    branches = []
    for i in _farthest_points(ends, xy[root], k, min_separation=0.5 * space.resolution):
        if i < len(crossing):
            stem = _chain(int(parent[int(crossing[i])]), parent, xy)
            branches.append(np.vstack([stem, _last_valid_point(space, stem[-1], ends[i])]))
        else:
            branches.append(_chain(int(inside_leaves[i - len(crossing)]), parent, xy))
    return branches


def _first_metres(path: np.ndarray, length: float) -> np.ndarray:
    """The first `length` metres of a polyline."""
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    return np.vstack([path[s < length], point_at_distance(path, length)])


def _ring_goals(space: GridPlanningSpace, start: np.ndarray, k: int, max_length: float, inner: float,
                rng: np.random.Generator) -> list[np.ndarray]:
    """Up to k valid goals drawn in the ring [inner, 1] x max_length around `start`, greedily kept at
    least max_length / 3 apart (8 k draws)."""
    angles = rng.uniform(-np.pi, np.pi, 8 * k)
    radii = max_length * rng.uniform(inner, 1.0, angles.size)
    goals = start + radii[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    goals = goals[(goals >= space.low).all(axis=1) & (goals <= space.high).all(axis=1)]
    goals = goals[space.is_valid(goals)] if len(goals) else goals
    chosen: list[np.ndarray] = []
    for g in goals:
        if all(np.hypot(*(g - c)) > max_length / 3 for c in chosen):
            chosen.append(g)
        if len(chosen) == k:
            break
    return chosen


def ring_goal_branches(
    space: GridPlanningSpace,
    start_xy,
    k: int = 10,
    max_length: float = 2.5,
    seed: int = 0,
    planner: str = "RRT",
    max_iterations: int = 20000,
    time_limit: float = 1.0,
    params: PlannerParams | None = None,
    inner: float = 0.6,
    objective_factory: ObjectiveFactory | None = None,
    deadline: float | None = None,
) -> list[np.ndarray]:
    """Up to `k` goal-free candidate paths of length <= `max_length` m, for any planner.

    Draws goals in the ring [inner, 1] x max_length around the start (numpy RNG of `seed`), keeps
    up to k valid ones at least max_length / 3 apart, and plans one path to each (`paths_to_goal`,
    seed + i for the i-th goal, `objective_factory` for each solve), cut at `max_length`.
    Unreachable goals give no path. With a `deadline` (perf_counter s) each goal's solve gets at most
    its share of the time left; no solve starts after it.
    """
    check_deadline(deadline)
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    if not max_length > 0:
        raise ValueError(f"max_length must be > 0 m, got {max_length}")
    if not 0.0 <= inner <= 1.0:
        raise ValueError(f"inner must be in [0, 1] (a share of max_length), got {inner}")
    start = space.require_inside(start_xy, "start_xy")
    branches = []
    goals = _ring_goals(space, start, k, max_length, inner, np.random.default_rng(seed))
    for i, goal in enumerate(goals):
        if deadline is not None and time.perf_counter() >= deadline:
            count_time_cuts(len(goals) - i)
            break
        found = paths_to_goal(space, start, goal, k=1, planner=planner, seed=seed + i,
                              max_iterations=max_iterations, time_limit=time_limit, params=params,
                              objective_factory=objective_factory,
                              deadline=share_of_deadline(deadline, len(goals) - i))
        if found:
            path = found[0].path
            branches.append(_first_metres(path, max_length) if path_length(path) > max_length else path)
    return branches


# ---------------------------------------------------------------------------------- diversity
def pairwise_hausdorff(paths, spacing: float = 0.05) -> np.ndarray:
    """(K, K) symmetric Hausdorff distances (m) between paths resampled every `spacing` m."""
    pts = [resample(p, spacing) for p in paths]
    d = np.zeros((len(pts), len(pts)))
    for i in range(len(pts)):
        for j in range(i + 1, len(pts)):
            d[i, j] = d[j, i] = max(
                directed_hausdorff(pts[i], pts[j])[0], directed_hausdorff(pts[j], pts[i])[0]
            )
    return d


def path_diversity(paths, spacing: float = 0.05) -> float:
    """Mean pairwise Hausdorff distance (m) between paths; 0 for fewer than two paths."""
    paths = [p.path if isinstance(p, Candidate) else p for p in paths]
    if len(paths) < 2:
        return 0.0
    d = pairwise_hausdorff(paths, spacing)
    return float(d[np.triu_indices(len(paths), 1)].mean())
