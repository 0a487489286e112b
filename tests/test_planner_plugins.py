"""Planners from outside the product: dotted paths, `register`, entry points, OMPL parameters, the
candidate generator and the determinism flag, through the library and the command line."""

import json
import sys
import textwrap

import numpy as np
import pytest
from ompl import geometric as og

import planners
from planners import registry
from upen_pipeline.cli import run as run_cli
from upen_pipeline.config import Config
from upen_pipeline.eval.summary import decisions
from upen_pipeline.geometry import GridSpec
from upen_pipeline.policies.upen import UpenExplore, UpenParams

PLUGIN = '''
from ompl import geometric as og

RANGES = []  # the range of every solve: what the planner really ran with


class MyRRT(og.RRT):
    def solve(self, *args):
        RANGES.append(self.getRange())
        return super().solve(*args)


class MyPRM(og.PRM):
    pass


class NotAPlanner:
    pass


NOT_CALLABLE = 3


def make_rrt(si):
    return og.RRT(si)


def make_nothing(si):
    return "a string"
'''
ENTRY_POINTS = "[upen_pipeline.planners]\nplugin-rrt = tests_plugin:make_rrt\n"
PLUGIN_NAMES = ("tests_plugin:MyRRT", "tests_plugin:MyPRM", "plugin-rrt")

RES = 0.05
SPEC = GridSpec((0.0, 0.0), RES, (120, 120))  # 6 m x 6 m, free


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    """`tests_plugin` importable from tmp_path, published as a distribution with one entry point."""
    (tmp_path / "tests_plugin.py").write_text(textwrap.dedent(PLUGIN))
    dist = tmp_path / "tests_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: tests-plugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(ENTRY_POINTS)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "tests_plugin", raising=False)
    yield tmp_path
    for name in PLUGIN_NAMES:  # the next test's fresh module must not meet this one's resolution
        registry._INFO.pop(name, None)
        registry._REGISTERED.pop(name, None)


def run(out, *sets, steps=30):
    args = ["--task", "explore", "--method", "upen", "--scenes", "test:0", "--episodes", "1",
            "--steps", str(steps), "--out", str(out), "--set", "sensor.width=64", "--set", "sensor.height=64"]
    for s in sets:
        args += ["--set", s]
    return run_cli.main(args)


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err, err
    return err


# ---------------------------------------------------------------------------------- command line
def test_a_planner_class_by_dotted_path_runs_with_its_params_from_the_cli(tmp_path, plugin):
    out = tmp_path / "run"
    assert run(out, "planner.name=tests_plugin:MyRRT", "planner.params.range=0.4") == 0
    import tests_plugin

    assert tests_plugin.RANGES and set(tests_plugin.RANGES) == {0.4}  # the user's range beat max_length / 10
    (result,) = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert result["status"] == "ok" and result["planner"] == "tests_plugin:MyRRT"
    replans = {m: n for m, n in result["plan_modes"].items() if not m.startswith("escape")}
    assert sum(replans.values()) == result["plans"] >= 1  # every replan accounted for
    assert result["candidates_from"] == "tree" and result["planner_deterministic"] is True  # it is an RRT
    summary = json.loads((out / "summary.json").read_text())
    assert summary["candidates_from"] == ["tree"] and summary["planner_deterministic"] is True


def test_goal_candidates_with_rrt_run_and_are_reported(tmp_path):
    out = tmp_path / "run"
    assert run(out, "planner.candidates_from=goals") == 0
    (result,) = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert result["status"] == "ok" and result["candidates_from"] == "goals"
    assert json.loads((out / "summary.json").read_text())["candidates_from"] == ["goals"]


@pytest.mark.parametrize(("sets", "expected"), [
    (["planner.params.colour=1"], "planner.params: planner RRT has no parameter 'colour'; "
                                  "its parameters: goal_bias, intermediate_states, range"),
    (["planner.params.range=abc"], "planner.params.range: 'abc' is not a valid float"),
    (["planner.params.range=-1"], "planner.params.range must be > 0, got -1.0"),
    (["planner.params.intermediate_states=maybe"], "intermediate_states: 'maybe' is not a valid bool"),
    (["planner.name=BITstar", "planner.candidates_from=tree"],
     "planner.candidates_from=tree: planner BITstar does not grow one tree"),
    (["planner.name=nope"], "unknown planner.name 'nope'; valid: AORRTC, BFMT, BITstar"),
    (["planner.name=no_such_module:X"], "cannot import 'no_such_module'"),
])
def test_a_bad_planner_setting_is_one_error_line_before_any_episode(tmp_path, capsys, sets, expected):
    assert run(tmp_path / "run", *sets) == 2
    line = one_error_line(capsys)
    assert expected in line
    assert not (tmp_path / "run" / "episodes.jsonl").exists()


# ---------------------------------------------------------------------------------- resolution
@pytest.mark.parametrize(("name", "expected"), [
    ("tests_plugin:NotAPlanner", "NotAPlanner is not an ompl.base.Planner subclass"),
    ("tests_plugin:NOT_CALLABLE", "is a int, neither an ompl.base.Planner subclass nor a factory"),
    ("tests_plugin:make_nothing", "its factory returned str, not an ompl.base.Planner"),
    ("tests_plugin:Missing", "'tests_plugin' has no 'Missing'"),
])
def test_objects_that_are_not_planners_are_rejected_with_the_valid_names(plugin, name, expected):
    with pytest.raises(ValueError) as err:
        planners.check_planner(name)
    message = str(err.value)
    assert expected in message and f"planner.name '{name}'" in message and "\n" not in message
    assert ", ".join(planners.planner_names()) in message


def test_traits_follow_the_ompl_planner_a_plugin_derives_from(plugin):
    assert planners.planner_info("tests_plugin:MyRRT").ompl_planner == "RRT"
    assert planners.grows_tree("tests_plugin:MyRRT") and planners.deterministic("tests_plugin:MyRRT")
    assert not planners.objective_support("tests_plugin:MyRRT")
    # PRM's roadmap thread: stopped by time, not iterations, so never reproducible; no single tree either
    assert not planners.deterministic("tests_plugin:MyPRM") and not planners.grows_tree("tests_plugin:MyPRM")
    assert planners.candidate_source("tests_plugin:MyPRM") == "goals"


def test_a_plugin_planner_is_as_reproducible_as_the_ompl_planner_it_extends(plugin):
    space = planners.GridPlanningSpace(np.full(SPEC.shape, 0.05), SPEC.origin_xy, RES, 0.18)
    # The first call resolves (builds) the plugin: that must not shift OMPL's seeds.
    mine = [planners.paths_to_goal(space, (1.0, 1.0), (5.0, 5.0), k=3, seed=3, planner="tests_plugin:MyRRT")
            for _ in range(2)]
    rrt = planners.paths_to_goal(space, (1.0, 1.0), (5.0, 5.0), k=3, seed=3, planner="RRT")
    for paths in mine:
        assert len(paths) == 3
        assert all(np.array_equal(a.path, b.path) for a, b in zip(paths, rrt, strict=True))


def test_ompls_own_planners_are_known_without_building_one():
    for name, cls in registry.PLANNERS.items():  # what a probe finds is what the registry assumes
        assert registry._describe(name, cls) == registry.planner_info(name), name


@pytest.fixture
def free_si():
    return planners.GridPlanningSpace(np.zeros((40, 40)), (0.0, 0.0), RES, 0.1).si


def test_register_adds_a_planner_by_name(free_si):
    def factory(si):
        return og.RRTstar(si)

    try:
        assert planners.register("my-star", factory) is factory
        assert "my-star" in planners.planner_names()
        planner = planners.make_planner("my-star", free_si, range_m=0.25, params={"range": 0.3})
        assert planner.getRange() == pytest.approx(0.3)  # user params are applied after the pipeline's range
        assert planners.objective_support("my-star") and planners.grows_tree("my-star")
        with pytest.raises(ValueError, match="OMPL's own planner"):
            planners.register("RRT", factory)
        with pytest.raises(ValueError, match="without ':'"):
            planners.register("a:b", factory)
        with pytest.raises(ValueError, match="is a str, neither"):
            planners.register("text", "RRT")
    finally:
        registry._REGISTERED.pop("my-star", None)
        registry._INFO.pop("my-star", None)
    with pytest.raises(ValueError, match="unknown planner.name 'my-star'"):
        planners.planner_info("my-star")


def test_an_entry_point_adds_a_planner_by_name(plugin):
    assert "plugin-rrt" in planners.planner_names()
    assert planners.planner_info("plugin-rrt").ompl_planner == "RRT"
    planners.check_planner("plugin-rrt", {"goal_bias": 0.5}, "tree")


# ---------------------------------------------------------------------------------- candidates, determinism
def test_tree_of_a_planner_without_one_is_an_error_when_the_policy_is_made():
    with pytest.raises(ValueError, match="candidates_from=tree: planner BITstar does not grow one tree"):
        UpenExplore(UpenParams(planner="BITstar", candidates_from="tree"), 0.18)
    assert UpenExplore(UpenParams(planner="BITstar"), 0.18).candidates_from == "goals"  # auto
    assert UpenExplore(UpenParams(planner="RRTstar"), 0.18).candidates_from == "tree"


def test_goal_candidates_are_the_ring_goal_generator():
    space = planners.GridPlanningSpace(np.full(SPEC.shape, 0.05), SPEC.origin_xy, RES, 0.18)
    variance = np.zeros(SPEC.shape, np.float32)
    variance[:, 80:] = 0.2
    policy = UpenExplore(UpenParams(candidates=6, candidates_from="goals"), 0.18)
    plan = policy.explore(space, variance, np.array([3.0, 3.0, 0.0]), 4, SPEC)
    ring = planners.ring_goal_branches(space, (3.0, 3.0), k=6, max_length=2.5, seed=4, planner="RRT",
                                       max_iterations=2500, time_limit=0.5)
    assert len(plan.candidates) == len(ring) >= 4
    assert all(np.array_equal(a, b) for a, b in zip(plan.candidates, ring, strict=True))
    assert policy.stats() == {"planner_objective": "length", "candidates_from": "goals",
                              "planner_deterministic": True}


def test_prm_family_is_flagged_non_deterministic_in_stats_and_summary():
    assert not planners.deterministic("PRM") and not planners.deterministic("PRMstar")
    assert planners.deterministic("RRT") and planners.deterministic("BITstar")
    assert UpenExplore(UpenParams(planner="PRM"), 0.18).stats()["planner_deterministic"] is False
    results = [{"planner_deterministic": True, "candidates_from": "goals"},
               {"planner_deterministic": False, "candidates_from": "goals"}]
    assert decisions(results)["planner_deterministic"] is False
    assert decisions(results)["candidates_from"] == ["goals"]
    assert "planner_deterministic" not in decisions([{}])  # nothing reported, nothing claimed


def test_defaults_keep_the_shipped_behaviour():
    planner = Config().planner
    assert planner.name == "RRT" and planner.params == {} and planner.candidates_from == "auto"
    assert UpenParams.from_config(Config()).candidates_from == "auto"
    assert UpenExplore(UpenParams.from_config(Config()), 0.18).candidates_from == "tree"
