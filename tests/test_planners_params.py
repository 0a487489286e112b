"""planners.params: OMPL parameters by their declared names, checked against what OMPL itself reports."""

import pytest

from planners import registry
from planners.params import _setter, apply_params, param_names, param_values

# Declared by OMPL 2.0.1 with setters that leave the value as it was (OMPL warns the first two no longer
# have any effect).
OMPL_NO_OPS = {("BITstar", "delay_rewiring_to_first_solution"), ("BITstar", "use_strict_queue_ordering"),
               ("BITstar", "use_just_in_time_sampling")}
# Declared, but OMPL 2.0.1's Python bindings have no setter for them.
UNSETTABLE = {("BFMT", "balanced"), ("BFMT", "optimality")}


def _other_value(text: str, kind: str):
    """A value of `kind` different from OMPL's printed `text` (bools print as 0 / 1), valid for any
    parameter of that kind."""
    if kind == "bool":
        return text == "0"
    return int(text) + 3 if kind == "int" else 0.375


@pytest.fixture(scope="module")
def si():
    return registry._probe_space_information()


@pytest.mark.parametrize("name", sorted(registry.PLANNERS))
def test_every_declared_parameter_sets_what_ompl_then_reports(si, name):
    planner = registry.make_planner(name, si)
    for param, text in param_values(planner).items():
        if (name, param) in UNSETTABLE:
            with pytest.raises(ValueError, match=f"params.{param}: OMPL's Python bindings have no setter"):
                apply_params(planner, {param: 1}, name)
            continue
        value = _other_value(text, _setter(planner, param)[1])
        apply_params(planner, {param: value}, name)
        if (name, param) not in OMPL_NO_OPS:
            assert float(param_values(planner)[param]) == pytest.approx(float(value)), param
    registry._settle(planner)


def test_names_come_from_ompls_declarations(si):
    rrt = registry.make_planner("RRT", si)
    assert param_names(rrt) == ["goal_bias", "intermediate_states", "range"]
    assert "rewire_factor" in param_names(registry.make_planner("RRTstar", si))


def test_values_are_read_as_ompl_reads_strings(si):
    star = registry.make_planner("RRTstar", si)
    apply_params(star, {"rewire_factor": "1.5", "use_k_nearest": "false", "number_sampling_attempts": 7,
                        "delay_collision_checking": True})
    assert star.getRewireFactor() == 1.5 and star.getKNearest() is False
    assert star.getNumSamplingAttempts() == 7 and star.getDelayCC() is True
    with pytest.raises(ValueError, match="number_sampling_attempts: '7.5' is not a valid int"):
        apply_params(star, {"number_sampling_attempts": 7.5})
    with pytest.raises(ValueError, match="rewire_factor: 'nan' is not a finite float"):
        apply_params(star, {"rewire_factor": float("nan")})
    with pytest.raises(ValueError, match=r"goal_bias must be in \[0, 1\], got 1.5"):
        apply_params(star, {"goal_bias": 1.5})


def test_user_params_win_over_the_pipelines_settings(si):
    rrt = registry.make_planner("RRT", si, range_m=0.25, goal_bias=0.2, params={"goal_bias": 0.6})
    assert rrt.getRange() == 0.25 and rrt.getGoalBias() == pytest.approx(0.6)
    star = registry.make_planner("RRTstar", si, KNearest=False, params={"use_k_nearest": True})
    assert star.getKNearest() is True


def test_an_unknown_parameter_lists_the_planners_own(si):
    with pytest.raises(ValueError) as err:
        registry.make_planner("PRMstar", si, params={"max_nearest_neighbors": 3})
    assert str(err.value) == "planner.params: planner PRMstar has no parameter 'max_nearest_neighbors'; " \
                             "its parameters: none"
