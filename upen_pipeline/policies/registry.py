"""Every method, defined once: its name, the tasks it solves, whether it needs the predictor, its
parameters and the chain of policies it plans with. Config validation, the command line, the
benchmark and the report's labels all read these definitions.

A new method is one module with its policy plus one `register(Method(...))` call, from this file or
from any package imported before the run (or named in the `upen_pipeline.methods` entry-point group).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from types import MappingProxyType

from upen_pipeline.config import Config
from upen_pipeline.policies.direct import DirectPolicy
from upen_pipeline.policies.frontier import FrontierPolicy
from upen_pipeline.policies.policy import Chain, Policy
from upen_pipeline.policies.random_walk import RandomWalk
from upen_pipeline.policies.straight import StraightToGoal
from upen_pipeline.policies.tight_passage import TightPassage
from upen_pipeline.policies.traversable import clearance_radius, tight_radius
from upen_pipeline.policies.upen import UpenExplore, UpenParams, UpenPointNav

TASKS = ("explore", "pointnav")
PolicyFactory = Callable[[Config, "Method"], Policy]


@dataclass(frozen=True)
class Method:
    """name: what `policy.method` says; build: task -> factory(config, method) of its policy chain;
    predictor: whether it reads the ensemble's maps; params: overrides of the UPEN weights."""

    name: str
    build: Mapping[str, PolicyFactory]
    predictor: bool = False
    params: Mapping[str, object] = field(default_factory=dict)
    label: str = ""
    summary: str = ""

    @property
    def tasks(self) -> tuple[str, ...]:
        return tuple(t for t in TASKS if t in self.build)

    def upen_params(self, config: Config) -> UpenParams:
        return UpenParams.from_config(config, **self.params)


_METHODS: dict[str, Method] = {}
METHODS = MappingProxyType(_METHODS)  # read-only view; add with `register`


def register(method: Method) -> Method:
    unknown = set(method.build) - set(TASKS)
    if unknown:
        raise ValueError(
            f"method '{method.name}': unknown task(s) {sorted(unknown)}; valid: {', '.join(TASKS)}"
        )
    _METHODS[method.name] = method
    return method


def _load_entry_points() -> None:
    for entry in entry_points(group="upen_pipeline.methods"):
        if entry.name not in _METHODS:
            register(entry.load())


def method_names(task: str | None = None) -> list[str]:
    _load_entry_points()
    return [name for name, m in _METHODS.items() if task is None or task in m.build]


def get_method(name: str, task: str | None = None) -> Method:
    """The method called `name` (that solves `task`), or a one-line error listing the valid ones."""
    if name not in _METHODS:
        _load_entry_points()
    if name not in _METHODS:
        raise ValueError(f"unknown policy.method '{name}'; valid: {', '.join(method_names())}")
    method = _METHODS[name]
    if task is not None and task not in method.build:
        other = "exploration" if "explore" in method.build else "point-goal"
        raise ValueError(f"policy.method '{name}' is an {other} method; for {task} choose one of "
                         f"{', '.join(method_names(task))}")
    return method


def make_policy(config: Config, task: str) -> Policy:
    method = get_method(config.policy.method, task)
    return method.build[task](config, method)


# -- the product's methods -------------------------------------------------------------------------
def _radius(config: Config) -> float:
    """What every planning policy inflates obstacles by (the controller's rule)."""
    return clearance_radius(config.robot.radius, config.mapping.resolution)


def _tight_radius(config: Config) -> float:
    """The least inflation, for the passages the usual one closes (`tight_passage.py`)."""
    return tight_radius(config.robot.radius, config.mapping.resolution)


def _explore_with(first: Callable[[Config, Method], Policy] | None, frontiers_on_belief: bool = False):
    """An exploration chain: `first` (if any), then frontiers (of the fused map when
    `frontiers_on_belief`, else of the observed map; with the least margin after none was reachable a
    few times in a row); frontiers are also the escape when the controller cannot reach the goal
    another policy chose."""

    def build(config: Config, method: Method) -> Policy:
        frontier = FrontierPolicy(_radius(config), on_belief=frontiers_on_belief)
        tight = FrontierPolicy(_tight_radius(config), on_belief=frontiers_on_belief)
        head = [first(config, method)] if first is not None else []
        return Chain([*head, TightPassage(frontier, tight, _tight_radius(config))], escape=frontier)

    return build


def _upen_explore(config: Config, method: Method) -> Policy:
    return UpenExplore(method.upen_params(config), _radius(config), config.planner.occupied_threshold)


def _random(config: Config, method: Method) -> Policy:
    return RandomWalk()


def _pointnav_with(first: Callable[[Config, Method], Policy] | None):
    """A point-goal chain: `first` (if any), the observed-map planner (with the least margin after it
    found no way a few times in a row: a passage the usual one closes), then straight to the goal."""

    def build(config: Config, method: Method) -> Policy:
        params = method.upen_params(config)
        threshold = config.planner.occupied_threshold
        direct = DirectPolicy(params, _radius(config), threshold)
        tight = DirectPolicy(params, _tight_radius(config), threshold)
        head = [first(config, method)] if first is not None else []
        return Chain([*head, TightPassage(direct, tight, _tight_radius(config)), StraightToGoal()])

    return build


def _upen_pointnav(config: Config, method: Method) -> Policy:
    return UpenPointNav(method.upen_params(config), _radius(config), config.planner.occupied_threshold)


# Baselines first, then the UPEN family: the order reports list methods in.
register(Method("random", {"explore": _explore_with(_random)}, label="Random walk",
                summary="a random-walk reference"))
register(Method("fbe-observed", {"explore": _explore_with(None)}, label="FBE (observed map)",
                summary="frontier-based exploration on the observed map only"))
register(Method("fbe", {"explore": _explore_with(None, frontiers_on_belief=True)}, predictor=True,
                label="FBE",
                summary="frontier-based exploration on the same predicted maps as UPEN "
                        "(the paper's baseline)"))
register(Method("direct", {"pointnav": _pointnav_with(None)}, label="Direct",
                summary="point-goal on the observed map, unknown = free"))
register(Method("upen-occ", {"pointnav": _pointnav_with(_upen_pointnav)}, predictor=True,
                params={"a1": 0.0, "a2": 0.0}, label="UPEN-Occ", summary="point-goal on occupancy alone"))
register(Method("upen-greedy", {"pointnav": _pointnav_with(_upen_pointnav)}, predictor=True,
                params={"a1": 0.0}, label="UPEN-Greedy", summary="point-goal without the sigma term"))
register(Method("upen-random", {"explore": _explore_with(_upen_explore)}, predictor=True,
                params={"scores": "random"}, label="UPEN-Random",
                summary="UPEN's exploration candidates ranked at random: what the objective adds"))
register(Method("upen", {"explore": _explore_with(_upen_explore), "pointnav": _pointnav_with(_upen_pointnav)},
                predictor=True, label="UPEN",
                summary="exploration: highest mean ensemble variance; "
                        "point-goal: lowest mu - a1*sigma + a2*d"))
