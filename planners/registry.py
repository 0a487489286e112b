"""Planners by name: OMPL's own, registered ones, entry points and ``package.module:Class`` paths.

A planner name (the pipeline's ``planner.name``) is one of

* an OMPL geometric planner: ``RRT``, ``RRTstar``, ``BITstar``, ... (`PLANNERS`);
* a name given to ``register(name, factory)``, or published by a package in the
  ``upen_pipeline.planners`` entry-point group (``name = "package.module:factory"``);
* a path ``package.module:Class`` (or ``package.module:factory``), imported when first used.

A factory is an ``ompl.base.Planner`` subclass or any callable ``f(si) -> ompl.base.Planner``. What a
planner can do (take an objective, grow one tree, run reproducibly) follows the OMPL planner it is or
derives from, which `planner_info` finds once per name by building one on a throwaway space
(see `traits`). Building a planner draws a seed from OMPL's global RNG, so resolve a new name before
`seed_ompl` (the candidate generators do), never between seeding and solving.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib.metadata import entry_points

from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from .params import apply_params

ou.setLogLevel(ou.LOG_NONE)  # OMPL defaults to LOG_DEBUG; planning must be silent

PlannerFactory = Callable[[ob.SpaceInformation], ob.Planner]
ENTRY_POINT_GROUP = "upen_pipeline.planners"

PLANNERS: dict[str, type] = {
    name: cls
    for name, cls in sorted(vars(og).items())
    if isinstance(cls, type) and issubclass(cls, ob.Planner)
}
_REGISTERED: dict[str, PlannerFactory] = {}
_MULTITHREADED = frozenset({"PRM", "PRMstar"})  # OMPL's own specs of its planners (tests check them)


@dataclass(frozen=True)
class PlannerInfo:
    """What a planner name resolves to."""

    name: str
    factory: PlannerFactory
    ompl_planner: str | None  # the OMPL planner it is or derives from (None: it derives from none)
    multithreaded: bool  # OMPL's planner spec: it solves in worker threads


_INFO: dict[str, PlannerInfo] = {}  # resolved once per name; `register` forgets a replaced one


def register(name: str, factory: PlannerFactory) -> PlannerFactory:
    """Make `factory` (a Planner subclass or ``f(si) -> Planner``) available as ``planner.name=name``.

    Registering a name again replaces it; OMPL's own names cannot be replaced.
    """
    if not isinstance(name, str) or not name or ":" in name:
        raise ValueError(f"planner name {name!r} must be a non-empty string without ':'")
    if name in PLANNERS:
        raise ValueError(f"planner name '{name}' is OMPL's own planner; register yours under another name")
    _check_factory(factory, f"planner '{name}'")
    _REGISTERED[name] = factory
    _INFO.pop(name, None)
    return factory


def planner_names() -> list[str]:
    """Every registered name, OMPL's and the registered ones (entry points included), sorted."""
    _load_entry_points()
    return sorted({*PLANNERS, *_REGISTERED})


def planner_info(name: str) -> PlannerInfo:
    """The factory of planner `name` and the OMPL planner it derives from, or a one-line ValueError."""
    if name in PLANNERS:  # known without building one: OMPL's seeds stay untouched
        return PlannerInfo(name, PLANNERS[name], name, name in _MULTITHREADED)
    info = _INFO.get(name)
    if info is None:
        info = _INFO[name] = _describe(name, _factory(name))
    return info


def probe_planner(name: str, params: Mapping[str, object] | None = None) -> None:
    """Build planner `name` with `params` on a throwaway space: every error a real run would meet in
    making it (unknown name, unknown or bad parameter) is raised here, before any planning."""
    info = planner_info(name)
    if not params:
        return  # resolving the name was the whole check
    planner = _build(name, info.factory, _probe_space_information())
    apply_params(planner, params or {}, planner_name=name)
    _settle(planner)


def make_planner(
    name: str,
    si: ob.SpaceInformation,
    range_m: float | None = None,
    goal_bias: float | None = None,
    params: Mapping[str, object] | None = None,
    **settings,
) -> ob.Planner:
    """A new planner `name` on `si`; range / goal bias are set when the planner has them.

    Extra keyword settings call the planner's own setters, e.g. ``KNearest=False`` calls
    ``setKNearest(False)`` (an unknown setting is a ValueError listing the planner's setters). Then
    `params`, OMPL parameters by their declared names (``{"range": 0.4, "rewire_factor": 1.5}``),
    are set last: they win over everything the caller chose.
    """
    planner = _build(name, planner_info(name).factory, si)
    if range_m is not None and hasattr(planner, "setRange"):
        if not range_m > 0:
            raise ValueError(f"range_m must be > 0 m, got {range_m}")
        planner.setRange(float(range_m))
    if goal_bias is not None and hasattr(planner, "setGoalBias"):
        if not 0.0 <= goal_bias <= 1.0:
            raise ValueError(f"goal_bias must be in [0, 1], got {goal_bias}")
        planner.setGoalBias(float(goal_bias))
    for key, value in settings.items():
        setter = getattr(planner, f"set{key}", None)
        if setter is None:
            known = sorted(a[3:] for a in dir(planner) if a.startswith("set") and len(a) > 3)
            raise ValueError(f"planner {name} has no setting {key!r}; settings: {', '.join(known)}")
        setter(value)
    apply_params(planner, params or {}, planner_name=name)
    return planner


def seed_ompl(seed: int) -> None:
    """Seed OMPL's global RNG (affects planners created afterwards).

    OMPL ignores seed 0, so `seed` s is passed as s + 1.
    """
    if not 0 <= int(seed) < 2**32 - 1:
        raise ValueError(f"seed must be an integer in [0, 2**32 - 1), got {seed}")
    ou.RNG.setSeed(int(seed) + 1)


# ---------------------------------------------------------------------------------- resolution
def _describe(name: str, factory: PlannerFactory) -> PlannerInfo:
    """Build one on a throwaway space: the OMPL planner in its class's ancestry and OMPL's spec."""
    probe = _build(name, factory, _probe_space_information())
    base = next((c.__name__ for c in type(probe).__mro__ if PLANNERS.get(c.__name__) is c), None)
    specs = dict(line.split(":", 1) for line in probe.printProperties().splitlines() if ":" in line)
    _settle(probe)
    return PlannerInfo(name, factory, base, specs.get("Multithreaded", "").strip() == "Yes")


def _valid_names() -> str:
    return f"valid: {', '.join(planner_names())}, or package.module:Class"


def _factory(name: str) -> PlannerFactory:
    if not isinstance(name, str):
        raise ValueError(f"planner.name must be a string, got {name!r}")  # noqa: TRY004
    if name in PLANNERS:
        return PLANNERS[name]
    if ":" in name:
        return _import(name)
    if name not in _REGISTERED:
        _load_entry_points()
    if name not in _REGISTERED:
        raise ValueError(f"unknown planner.name '{name}'; {_valid_names()}")
    return _REGISTERED[name]


def _import(path: str) -> PlannerFactory:
    """The object `package.module:attribute` names, checked to be a planner class or factory."""
    module_name, _, attribute = path.partition(":")
    try:
        target = importlib.import_module(module_name)
    except Exception as e:  # noqa: BLE001 -- any failure to import is the user's path, said in one line
        raise ValueError(f"planner.name '{path}': cannot import '{module_name}' ({_first_line(e)}); "
                         f"{_valid_names()}") from None
    for part in attribute.split("."):
        if not part or not hasattr(target, part):
            raise ValueError(f"planner.name '{path}': '{module_name}' has no '{attribute}'; {_valid_names()}")
        target = getattr(target, part)
    _check_factory(target, f"planner.name '{path}'")
    return target


def _check_factory(factory, what: str) -> None:
    if isinstance(factory, type) and not issubclass(factory, ob.Planner):
        raise ValueError(f"{what}: {factory.__qualname__} is not an ompl.base.Planner subclass; "
                         f"{_valid_names()}")
    if not callable(factory):
        raise ValueError(f"{what} is a {type(factory).__name__}, neither an ompl.base.Planner subclass nor "
                         f"a factory f(si) -> Planner; {_valid_names()}")


def _load_entry_points() -> None:
    for entry in entry_points(group=ENTRY_POINT_GROUP):
        if entry.name in _REGISTERED or entry.name in PLANNERS:
            continue
        try:
            factory = entry.load()
        except Exception as e:  # noqa: BLE001 -- a broken plugin is named, in one line
            raise ValueError(f"planner entry point '{entry.name}' ({entry.value}) cannot be loaded: "
                             f"{_first_line(e)}") from None
        register(entry.name, factory)


def _first_line(error: Exception) -> str:
    text = str(error).strip()
    return f"{type(error).__name__}: {text.splitlines()[0]}" if text else type(error).__name__


def _build(name: str, factory: PlannerFactory, si: ob.SpaceInformation) -> ob.Planner:
    try:
        planner = factory(si)
    except Exception as e:  # noqa: BLE001 -- not a planner factory after all; the cause stays chained
        raise ValueError(f"planner.name '{name}': calling it with a SpaceInformation failed "
                         f"({_first_line(e)}); {_valid_names()}") from e
    if not isinstance(planner, ob.Planner):
        raise ValueError(f"planner.name '{name}': its factory returned {type(planner).__name__}, not an "
                         f"ompl.base.Planner; {_valid_names()}")
    return planner


def _probe_space_information() -> ob.SpaceInformation:
    """A set-up unit square, free everywhere: enough to build and set up any geometric planner."""
    space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    bounds.setLow(0.0)
    bounds.setHigh(1.0)
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)
    si.setStateValidityChecker(lambda state: True)
    si.setup()
    return si


def _settle(planner: ob.Planner) -> None:
    """Set a probe up before it is dropped: OMPL 2.0.1's AORRTC crashes when destroyed un-set-up."""
    planner.setProblemDefinition(ob.ProblemDefinition(planner.getSpaceInformation()))
    planner.setup()
