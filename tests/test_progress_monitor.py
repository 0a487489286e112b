"""The progress monitor, unreachable goals, bumps that block every planner, and FBE that never idles.

Maps are hand-built: known free squares written into the agent's observed map through its fusion,
with unknown around them (frontiers) or the ensemble's maps filled with a hand-made prediction.
"""

import numpy as np
import pytest

from planners import GridPlanningSpace, point_at_distance
from upen_pipeline.actions import Action
from upen_pipeline.agent import StepTimer
from upen_pipeline.config import Config
from upen_pipeline.eval.episode import floor_in_reach, longest_stall, longest_stall_span
from upen_pipeline.geometry import GridSpec
from upen_pipeline.map_classes import FREE, OCCUPIED
from upen_pipeline.mapping.mapper import Mapper
from upen_pipeline.mapping.view import MapView
from upen_pipeline.policies.frontier import FrontierPolicy
from upen_pipeline.policies.navigator import Navigator
from upen_pipeline.policies.progress import GoalPursuit, ProgressConfig, ProgressMonitor, UnreachablePlaces
from upen_pipeline.policies.registry import make_policy
from upen_pipeline.policies.rescue import CoverageRescue, OpeningFrontiers, RescueConfig
from upen_pipeline.policies.upen import UpenExplore, UpenParams, UpenPointNav, grid_space
from upen_pipeline.sim.geodesic import navigable_components, navigable_mask

SMALL = ProgressConfig(window=10, min_motion_m=0.5, min_area_m2=0.5, max_bumps=3)


def feed(monitor, positions, areas, bumps=None) -> list[int]:
    """The steps (1-based) at which the monitor reports a stall."""
    bumps = bumps if bumps is not None else [False] * len(positions)
    return [t + 1 for t, (p, a, b) in enumerate(zip(positions, areas, bumps, strict=True))
            if monitor.update(p, a, b)]


# -- the monitor ---------------------------------------------------------------------------------
def test_oscillating_in_known_space_is_a_stall_once_per_window():
    monitor = ProgressMonitor(SMALL)
    positions = [(0.25 * (t % 2), 0.0) for t in range(30)]  # back and forth, one step each way
    assert feed(monitor, positions, [10.0] * 30) == [11, 22]  # a full window, then a fresh one
    assert monitor.stalls == 2
    monitor.reset()
    assert monitor.stalls == 0


def test_moving_on_or_seeing_more_is_progress():
    straight = [(0.25 * t, 0.0) for t in range(40)]
    assert feed(ProgressMonitor(SMALL), straight, [5.0] * 40) == []  # driving through known rooms
    in_place = [(0.0, 0.0)] * 40
    assert feed(ProgressMonitor(SMALL), in_place, [0.1 * t for t in range(40)]) == []  # a look-around
    # Turning in place while nothing new comes into view is a stall.
    assert feed(ProgressMonitor(SMALL), in_place, [0.01 * t for t in range(40)]) == [11, 22, 33]


def test_repeated_bumps_are_a_stall_before_the_window_is_full():
    monitor = ProgressMonitor(SMALL)
    positions = [(0.25 * t, 0.0) for t in range(6)]
    bumps = [False, True, False, True, True, False]  # the third bump within the window
    assert feed(monitor, positions, [float(t) for t in range(6)], bumps) == [5]


def test_window_zero_turns_the_monitor_off_and_bad_settings_are_refused():
    off = ProgressMonitor(ProgressConfig(0, 0.5, 0.5, 3))
    assert feed(off, [(0.0, 0.0)] * 50, [0.0] * 50, [True] * 50) == []
    with pytest.raises(ValueError, match="progress monitor"):
        ProgressMonitor(ProgressConfig(-1, 0.5, 0.5, 3))
    assert ProgressConfig.from_policy(Config().policy) == ProgressConfig(40, 0.5, 0.5, 6)


def test_unreachable_places_allow_only_points_farther_than_the_radius():
    places = UnreachablePlaces(0.5)
    assert places.allows(np.array([[0.0, 0.0]])).all()
    places.add([1.0, 1.0])
    assert places.allows(np.array([[1.0, 1.6], [1.0, 1.4], [0.0, 0.0]])).tolist() == [True, False, True]
    places.clear()
    assert len(places) == 0


def test_a_goal_chosen_again_and_again_without_getting_nearer_is_given_up():
    pursuit = GoalPursuit(max_misses=2, min_approach_m=0.5)
    goal = (3.0, 0.0)
    # Swinging about 1.8-2.2 m from it: chosen at three replans, given up at the third.
    assert [pursuit.chosen(goal, p) for p in [(1.0, 0.0), (1.2, 0.0), (0.8, 0.0)]] == [False, False, True]
    assert pursuit.given_up == 1 and pursuit.goal is None
    # Getting 0.5 m nearer at each replan is pursuit, however many replans it takes.
    assert not any(pursuit.chosen(goal, (0.6 * k, 0.0)) for k in range(5))
    # A frontier cell 0.4 m along counts as the same goal; 1 m away it is a new one.
    pursuit.reset()
    assert [pursuit.chosen(g, (0.0, 0.0)) for g in [goal, (3.0, 0.4), (3.0, 1.4), (3.0, 1.0)]] == [
        False, False, False, False]
    assert pursuit.chosen((3.0, 1.2), (0.0, 0.0))  # the third choice of (3, 1.4) or so
    off = GoalPursuit(max_misses=0, min_approach_m=0.5)
    assert not any(off.chosen(goal, (1.0, 0.0)) for _ in range(10))


def test_longest_stall_is_the_longest_run_growing_less_than_half_a_square_metre():
    #        step: 0   1   2    3    4    5    6    7    8
    covered = [0.0, 3.0, 3.1, 3.2, 3.3, 3.45, 6.0, 6.1, 9.0]
    assert longest_stall(covered) == 4  # steps 2-5 add 0.45 m^2 (from 3.0 to 3.45)
    assert longest_stall([0.0, 1.0, 2.0, 3.0]) == 0
    assert longest_stall([0.0] * 11) == 10
    assert longest_stall([0.0, 5.0, 4.8, 5.1]) == 2  # a rebuilt map's dip is not growth
    assert longest_stall_span(covered) == (4, 5)  # the stall ends at step 5, with 3.45 m^2 covered
    assert longest_stall_span([0.0]) == (0, 0)


def test_floor_in_reach_ends_the_sensor_range_beyond_a_gap_narrower_than_the_robot():
    # A 2 m room, a gap of 0.1 m in its east wall, and behind it a corridor 6 m long and 1 m wide.
    free = np.zeros((60, 200), dtype=bool)
    free[10:50, 10:50] = True  # the room (cells of 0.05 m)
    free[28:30, 50:52] = True  # the gap: two cells
    free[20:40, 52:172] = True  # the corridor, x from 2.6 to 8.6 m
    labels, _ = navigable_components(navigable_mask(np.where(free, FREE, OCCUPIED), 0.05))
    start_area = labels == labels[30, 30]
    assert not start_area[30, 100]  # the robot cannot drive into the corridor
    in_reach = floor_in_reach(free, start_area, 0.05, 3.0)
    assert in_reach[10:50, 10:50].all()  # the room
    corridor = in_reach[20:40, 52:172]
    assert corridor[:, :50].any(axis=0).all()  # seen through the gap: its first 2.5 m
    assert not corridor[:, 70:].any()  # beyond 3 m of free path from the room: never in view
    assert in_reach.sum() < free.sum()  # 8-connected free floor counts all of the corridor


# -- UPEN: goals the agent got stuck at are not chosen again --------------------------------------
RES = 0.05
SPEC = GridSpec((0.0, 0.0), RES, (120, 120))  # 6 m x 6 m


def open_space():
    return GridPlanningSpace(np.full(SPEC.shape, 0.05, np.float32), SPEC.origin_xy, RES, 0.18,
                             unknown=None, unknown_is_free=True)


def test_upen_exploration_leaves_out_branches_ending_near_an_unreachable_goal():
    variance = np.zeros(SPEC.shape, np.float32)
    variance[:, 80:] = 0.2  # most uncertain east of x = 4 m
    variance[:30, :] = 0.1  # less so south of y = 1.5 m
    policy = UpenExplore(UpenParams(candidates=10, branch_length=2.5), 0.18)
    pose = np.array([3.0, 3.0, 0.0])
    first = policy.explore(open_space(), variance, pose, 3, SPEC)
    policy.mark_unreachable(first.stg)
    again = policy.explore(open_space(), variance, pose, 3, SPEC)
    assert again is not None and np.linalg.norm(again.stg - first.stg) >= 0.5
    assert all(np.linalg.norm(c[-1] - first.stg) >= 0.5 for c in again.candidates)
    policy.reset()  # a new episode forgets
    assert np.allclose(policy.explore(open_space(), variance, pose, 3, SPEC).stg, first.stg)


def test_upen_point_goal_never_drops_the_goal():
    members = np.full((4, *SPEC.shape), 0.05, np.float32)
    policy = UpenPointNav(UpenParams(candidates=4), 0.18)
    pose, goal = np.array([1.0, 3.0, 0.0]), np.array([5.0, 3.0])
    first = policy.choose(open_space(), members, pose, goal, 1, SPEC)
    for candidate in first.candidates:  # every way there marked unreachable
        policy.mark_unreachable(point_at_distance(candidate, policy.params.stg_distance))
    again = policy.choose(open_space(), members, pose, goal, 1, SPEC)
    assert again is not None and np.allclose(again.path[-1], goal, atol=0.1)


# -- hand-built agent maps -------------------------------------------------------------------------
def small_config(*extra) -> Config:
    from upen_pipeline.config import load_config

    return load_config("explore", ["mapping.global_shape=[200,200]", *extra])


def write_classes(mapper: Mapper, classes: np.ndarray) -> None:
    """Fuse a hand-built (H, W) class map into the mapper as confident observations (0 stays unseen)."""
    probs = np.full((3, *classes.shape), 0.01, np.float32)
    for k in (OCCUPIED, FREE):
        probs[k][classes == k] = 0.98
    seen = classes > 0
    mapper.observed.fuse_window(slice(0, classes.shape[0]), slice(0, classes.shape[1]), probs, seen)
    mapper.occupied[:] = mapper.observed.classes() == OCCUPIED  # as the mapper does after each frame


def free_square(mapper: Mapper, half_m: float, write: bool = True) -> np.ndarray:
    """A known free square around the origin (the agent's start); unknown everywhere else."""
    classes = np.zeros(mapper.spec.shape, np.uint8)
    r0, c0 = mapper.spec.world_to_cell([-half_m, -half_m])
    r1, c1 = mapper.spec.world_to_cell([half_m, half_m])
    classes[r0:r1, c0:c1] = FREE
    if write:
        write_classes(mapper, classes)
    return classes


def whole(mapper: Mapper):
    return slice(0, mapper.spec.shape[0]), slice(0, mapper.spec.shape[1])


def test_fbe_forgets_its_blacklist_every_time_only_blacklisted_frontiers_remain():
    mapper = Mapper(small_config())
    free_square(mapper, 1.0)
    policy, pose = FrontierPolicy(), np.zeros(3)
    view = mapper.view(whole(mapper))
    for _ in range(120):  # every frontier given up, again and again
        plan = policy.plan(view, pose, None, 0)
        assert plan is not None  # a reachable frontier exists: never idle
        policy.mark_unreachable(plan.stg)
    assert policy.stats()["frontier_blacklist_resets"] >= 2


def test_fbe_on_the_fused_map_falls_back_to_the_observed_frontiers(two_rooms):
    config = small_config()
    mapper = Mapper(config, two_rooms.ensemble(config))
    free_square(mapper, 0.5)
    crop = config.mapping.crop_shape
    occupied_everywhere = np.zeros((4, 3, *crop), np.float32)
    occupied_everywhere[:, OCCUPIED] = 1.0  # the prediction walls the known square in: no fused frontier
    mapper.maps.update(occupied_everywhere, np.zeros(3))
    view = mapper.view(whole(mapper))
    policy = FrontierPolicy(on_belief=True)
    classes = np.where(view.void, np.uint8(OCCUPIED), view.belief_classes())
    assert policy.nearest(classes, view.occupied, np.zeros(3), view.spec) is None
    plan = policy.plan(view, np.zeros(3), None, 0)
    assert plan is not None and np.abs(plan.stg).max() == pytest.approx(0.5, abs=0.1)  # the square's edge


def test_bumps_and_observed_obstacles_block_every_planner_whatever_the_prediction(two_rooms):
    config = small_config()
    mapper = Mapper(config, two_rooms.ensemble(config))
    classes = free_square(mapper, 1.0, write=False)
    wall_rc = mapper.spec.world_to_cell([0.5, 0.0])
    classes[wall_rc[0] - 2:wall_rc[0] + 3, wall_rc[1]] = OCCUPIED  # an observed obstacle at (0.5, 0)
    write_classes(mapper, classes)
    all_free = np.zeros((4, 3, *config.mapping.crop_shape), np.float32)
    all_free[:, FREE] = 1.0  # the prediction says free everywhere, the obstacle too
    mapper.maps.update(all_free, np.zeros(3))
    bumps = np.zeros(mapper.spec.shape, bool)
    for x in (-0.5, 1.5):  # a bump on observed free floor, one on an unobserved (predicted free) cell
        r, c = mapper.spec.world_to_cell([x, 0.0])
        bumps[r - 1:r + 2, c - 1:c + 2] = True
    view = MapView(mapper, whole(mapper), bumps=bumps)
    r, c = mapper.spec.world_to_cell([1.5, 0.0])
    assert view.unobserved[r, c] and not view.unknown[r, c]  # never seen, predicted free
    spaces = {
        "upen": grid_space(view, view.blocked(view.mean[1]), view.unknown, 0.18, 0.5),
        "direct": grid_space(view, view.observed_probabilities()[1], view.unobserved, 0.18, 0.5),
        "unknown is free": grid_space(view, np.zeros(view.occupied.shape, np.float32),
                                      np.ones(view.occupied.shape, bool), 0.18, 0.5),
    }
    for name, space in spaces.items():
        for xy in ([0.5, 0.0], [-0.5, 0.0], [1.5, 0.0]):
            assert not space.is_valid(np.array(xy)), (name, xy)
        assert space.is_valid(np.array([-0.5, 0.7])), name  # free floor away from both stays free
    # Without the bumps the bumped floor is free again: they are what blocks it.
    assert grid_space(mapper.view(whole(mapper)), view.observed_probabilities()[1], view.unobserved,
                      0.18, 0.5).is_valid(np.array([-0.5, 0.0]))
    r, c = mapper.spec.world_to_cell([-0.5, 0.0])
    assert view.occupied[r, c] and not mapper.occupied[r, c]  # the frontier search's obstacles too


# -- the navigator -------------------------------------------------------------------------------
def stuck_navigator(task: str, method: str, goal=None, steps: int = 41, *settings):
    """A navigator whose robot never moves and whose map never grows, acted `steps` times."""
    config = small_config(f"policy.method={method}", *settings)
    mapper = Mapper(config)
    free_square(mapper, 2.0)
    navigator = Navigator(config, task, make_policy(config, task), mapper.spec)
    navigator.reset(goal)
    timer, pose, stgs = StepTimer(), np.zeros(3), []
    for _ in range(steps):
        navigator.act(mapper, pose, timer)
        stgs.append(None if navigator.plan is None else navigator.plan.stg.copy())
    return navigator, stgs


def test_a_stuck_explorer_gives_up_its_goal_and_replans_at_once():
    navigator, stgs = stuck_navigator("explore", "fbe-observed", steps=40)
    assert navigator.stats()["stalls_detected"] == 0
    navigator, stgs = stuck_navigator("explore", "fbe-observed", steps=41)
    stats = navigator.stats()
    assert stats["stalls_detected"] == 1
    assert stats["plan_modes"].get("progress: frontier") == 1
    frontier = navigator.policy.escape  # the chain's frontier search (also its escape)
    assert len(frontier.blacklist) >= 1 and not frontier.blacklist.allows(stgs[-2][None])[0]
    assert np.linalg.norm(stgs[-1] - stgs[-2]) >= 0.5  # a new goal, far from the one given up


def test_a_goal_the_robot_never_gets_nearer_is_given_up_at_its_third_choice():
    # The window monitor off, so that only the pursuit can notice; replans every 30 steps.
    navigator, stgs = stuck_navigator("explore", "fbe-observed", None, 62, "policy.progress_window=0")
    assert navigator.stats()["goals_not_approached"] == 1
    assert navigator.stats()["plan_modes"] == {"frontier": 2, "no approach: frontier": 1}
    assert np.allclose(stgs[0], stgs[59]) and np.linalg.norm(stgs[61] - stgs[0]) >= 0.5
    frontier = navigator.policy.escape
    assert not frontier.blacklist.allows(stgs[0][None])[0]
    navigator, _ = stuck_navigator("explore", "fbe-observed", None, 62, "policy.progress_window=0",
                                   "policy.progress_goal_replans=0")
    assert navigator.stats()["goals_not_approached"] == 0


@pytest.mark.parametrize("goal, marked", [((1.0, 0.0), 0), ((3.5, 0.0), 1)])
def test_a_stuck_point_goal_agent_keeps_its_goal_and_replans(goal, marked):
    no_pursuit = "policy.progress_goal_replans=0"  # the window monitor alone
    navigator, stgs = stuck_navigator("pointnav", "upen", np.array(goal), 41, no_pursuit)
    assert navigator.stats()["stalls_detected"] == 1
    assert any(k.startswith("progress: ") for k in navigator.stats()["plan_modes"])
    assert np.allclose(navigator.goal, goal) and navigator.plan is not None
    upen = navigator.policy.policies[0]
    assert len(upen.unreachable) == marked  # the final goal itself is never marked
    if marked:
        assert upen.unreachable.allows(np.array([goal]))[0]


def fbe_navigator():
    """A fresh frontier-exploring navigator and a mapper that has seen a free 4 m square."""
    config = small_config("policy.method=fbe-observed")
    mapper = Mapper(config)
    free_square(mapper, 2.0)
    return mapper, Navigator(config, "explore", make_policy(config, "explore"), mapper.spec)


def test_the_navigator_plans_with_the_controllers_bumps():
    mapper, navigator = fbe_navigator()
    controller = navigator.controller
    pose = np.array([0.0, 0.0, 0.0])
    controller.last_action, controller.last_pose = Action.MOVE_FORWARD, pose.copy()  # it did not move
    assert controller.notice_motion(pose) and controller.last_blocked
    view = navigator._view(mapper, whole(mapper))
    ahead = mapper.spec.world_to_cell([0.26, 0.0])
    assert view.occupied[ahead[0], ahead[1]] and not mapper.occupied[ahead[0], ahead[1]]


def test_a_wedge_marks_the_goal_that_led_the_robot_there_unreachable():
    mapper, navigator = fbe_navigator()
    pose, timer = np.zeros(3), StepTimer()
    navigator.act(mapper, pose, timer)
    stg = navigator.plan.stg.copy()
    for angle in np.linspace(0.0, 2 * np.pi, 16, endpoint=False):  # bumps all round: wedged
        navigator.controller.bump_marks.mark(0.3 * np.array([np.cos(angle), np.sin(angle)]),
                                           navigator.controller.steps)
    navigator.act(mapper, pose, timer)
    assert navigator.controller.probes == 1 and navigator.stats()["wedge_probes"] == 1
    frontier = navigator.policy.escape  # the chain's frontier search (also its escape)
    assert not frontier.blacklist.allows(stg[None])[0]


def test_a_second_stall_in_the_same_place_sends_the_robot_back_along_its_trail():
    mapper, navigator = fbe_navigator()
    for x in np.arange(-1.5, 0.01, 0.25):  # it drove along +x to the origin, then got stuck there
        navigator.controller.notice_motion(np.array([x, 0.0, 0.0]))
    pose, timer, actions, retraces = np.zeros(3), StepTimer(), [], {}
    while navigator.stats()["stalls_detected"] < 2 and len(actions) < 200:
        actions.append(navigator.act(mapper, pose, timer))
        retraces[navigator.stats()["stalls_detected"]] = navigator.stats()["retraces"]
    assert retraces == {0: 0, 1: 0, 2: 1}  # the first stall only gives the goal up
    assert navigator.controller.retracing
    assert actions[-1] in (Action.TURN_LEFT, Action.TURN_RIGHT)  # turning round to drive back
    np.testing.assert_allclose(navigator.controller._way_back[-1], (-0.25, 0.0))


# -- the coverage rescue ---------------------------------------------------------------------------
def test_the_rescue_starts_after_a_window_without_new_map_and_ends_once_the_map_has_grown():
    rescue = CoverageRescue(RescueConfig(window=10, min_area_m2=0.5, area_m2=2.0), 0.18, 0.13)
    starts = [t + 1 for t in range(15) if rescue.update(5.0)]
    assert starts == [11] and rescue.active and rescue.rescues == 1  # moving about is no progress here
    for area in (5.5, 6.5, 6.9):
        rescue.update(area)
        assert rescue.active
    assert rescue.revealed_m2 == pytest.approx(1.9)  # while it runs, what it has found so far
    rescue.update(7.0)  # 2 m^2 more than when it started
    assert not rescue.active and rescue.revealed_m2 == pytest.approx(2.0)
    rescue.update(9.0)  # what the method's own policy finds is not the rescue's
    assert rescue.revealed_m2 == pytest.approx(2.0)
    rescue.reset()
    assert not rescue.active and rescue.rescues == 0 and rescue.revealed_m2 == 0.0


def test_by_default_a_robot_that_crawls_round_known_rooms_is_rescued_one_that_explores_is_not():
    """Specks of new map (1 m^2 in a 150-step window) are no exploring; 3 m^2 in one is."""
    rescue_config = RescueConfig.from_policy(Config().policy)
    assert rescue_config.window == 150

    def first_rescue(m2_per_window: float) -> int | None:
        rescue = CoverageRescue(rescue_config, 0.18, 0.13)
        steps = range(1, 400)
        return next((t for t in steps if rescue.update(10.0 + m2_per_window * t / 150)), None)

    assert first_rescue(1.0) == 151
    assert first_rescue(3.0) is None


def test_frontiers_a_rescue_gave_up_stay_given_up_until_the_map_has_grown():
    rescue = CoverageRescue(RescueConfig(window=10, min_area_m2=0.5, area_m2=2.0), 0.18, 0.13)

    def given_up() -> tuple[int, int]:
        return len(rescue.policy.usual.blacklist), len(rescue.policy.tight.blacklist)

    starts = [t + 1 for t in range(11) if rescue.update(5.0)]
    assert starts == [11]
    rescue.policy.mark_unreachable(np.array([1.0, 2.0]))
    starts = [t + 12 for t in range(22) if rescue.update(5.4)]  # handed back, then a second rescue
    assert starts == [33] and rescue.rescues == 2
    assert given_up() == (1, 1)  # 0.4 m^2 of new map: the same frontier would fail again
    rescue.update(8.0)  # 3 m^2 more: this rescue ends, the next one looks afresh
    assert not rescue.active
    assert any(rescue.update(8.0) for _ in range(20))  # stops at the third rescue's start
    assert rescue.rescues == 3 and given_up() == (0, 0)


def test_a_rescue_that_reveals_nothing_for_a_window_hands_back():
    rescue = CoverageRescue(RescueConfig(window=10, min_area_m2=0.5, area_m2=2.0), 0.18, 0.13)
    starts = [t + 1 for t in range(25) if rescue.update(5.0)]
    assert starts == [11] and not rescue.active  # the second silent window ended it
    assert rescue.revealed_m2 == 0.0
    assert not any(CoverageRescue(RescueConfig(0, 0.5, 2.0), 0.18, 0.13).update(5.0) for _ in range(50))


def test_the_rescue_goes_to_the_observed_frontier_that_the_prediction_hides(two_rooms):
    """FBE on the fused map goes to the edge of what the prediction calls free; when that reveals
    nothing for a window, the rescue's replans go to the observed map's own frontier instead."""
    config = small_config("policy.method=fbe", "policy.progress_window=0", "policy.rescue_window=20")
    mapper = Mapper(config, two_rooms.ensemble(config))
    free_square(mapper, 1.0)
    all_free = np.zeros((4, 3, *config.mapping.crop_shape), np.float32)
    all_free[:, FREE] = 1.0  # a confident prediction of free floor 4 m around
    mapper.maps.update(all_free, np.zeros(3))
    navigator = Navigator(config, "explore", make_policy(config, "explore"), mapper.spec)
    navigator.reset()
    pose, timer = np.zeros(3), StepTimer()
    navigator.act(mapper, pose, timer)
    assert np.abs(navigator.plan.stg).max() > 3.0  # the prediction's edge
    for _ in range(20):  # the map does not grow
        navigator.act(mapper, pose, timer)
    assert navigator.stats()["rescues"] == 1
    assert navigator.stats()["plan_modes"].get("rescue: frontier") == 1
    assert np.abs(navigator.plan.stg).max() == pytest.approx(1.0, abs=0.1)  # the observed square's edge
    free_square(mapper, 1.5)  # the map grows by more than 2 m^2: the method decides again
    navigator.act(mapper, pose, timer)
    navigator.since_plan = navigator.replan_every
    navigator.act(mapper, pose, timer)
    assert not navigator.rescue.active and navigator.stats()["plan_modes"].get("frontier", 0) >= 2
    assert navigator.stats()["rescue_revealed_m2"] == pytest.approx(9.0 - 4.0, abs=0.3)  # 3 m square, was 2 m


def test_the_rescue_prefers_a_frontier_onto_the_unknown_rest_over_a_pocket_behind_furniture():
    mapper = Mapper(small_config())
    classes = free_square(mapper, 3.0, write=False)
    r, c = mapper.spec.world_to_cell([1.8, 0.0])
    classes[r - 12:r + 12, c - 12:c + 12] = OCCUPIED  # a cabinet 1.8 m ahead, its inside never seen
    classes[r - 10:r + 10, c - 12:c + 10] = 0  # nor its near side: a frontier onto 1 m^2 of unknown
    write_classes(mapper, classes)
    view, pose = mapper.view(whole(mapper)), np.zeros(3)
    nearest = FrontierPolicy().plan(view, pose, None, 0)
    assert np.hypot(*(nearest.stg - [1.2, 0.0])) < 0.3  # nearest-first: the pocket
    opening = OpeningFrontiers().plan(view, pose, None, 0)
    assert np.abs(opening.stg).max() == pytest.approx(3.0, abs=0.1)  # the square's edge


def test_the_rescue_does_not_go_back_to_a_frontier_it_gave_up_fbe_does():
    mapper = Mapper(small_config())
    free_square(mapper, 1.0)
    view, pose = mapper.view(whole(mapper)), np.zeros(3)
    fbe, rescue = FrontierPolicy(), OpeningFrontiers()
    given_up = []
    while (plan := rescue.plan(view, pose, None, 0)) is not None:  # the square's edge, bit by bit
        rescue.mark_unreachable(plan.stg)
        given_up.append(plan.stg)
        assert len(given_up) < 100
    assert len(given_up) >= 4  # it went round the edge, then ended: the method's policy decides
    for stg in given_up:
        fbe.mark_unreachable(stg)
    assert fbe.plan(view, pose, None, 0) is not None  # FBE forgets and goes on: it never idles
    rescue.reset()  # a new rescue: the map has grown since
    assert rescue.plan(view, pose, None, 0) is not None


@pytest.mark.parametrize("gap_m, through_gap", [(0.2, False), (0.6, True)])
def test_the_rescue_goes_to_a_frontier_only_where_the_robot_fits_into_the_unknown_beyond(
        gap_m, through_gap):
    """A wall 1.5 m ahead, seen through its gap onto the unknown wing behind it, with an unseen strip
    in front of it (a ragged wall cut from a scan). Through a gap narrower than the robot (0.36 m) the
    wing is not a way on: the rescue goes to the square's own edge, 3 m away; through a doorway
    it goes to the doorway."""
    mapper = Mapper(small_config())
    spec = mapper.spec
    classes = free_square(mapper, 3.0, write=False)

    def rows(y0, y1):
        return slice(spec.world_to_cell([0.0, y0])[0], spec.world_to_cell([0.0, y1])[0])

    def cols(x0, x1=None):
        stop = None if x1 is None else spec.world_to_cell([x1, 0.0])[1]
        return slice(spec.world_to_cell([x0, 0.0])[1], stop)

    wall = rows(-3.0, 3.0)
    classes[wall, cols(1.5, 1.6)] = 0  # the unseen strip in front of the wall
    classes[wall, cols(1.6, 1.9)] = OCCUPIED
    classes[rows(-gap_m / 2, gap_m / 2), cols(1.6, 1.9)] = 0  # the gap
    classes[:, cols(1.9)] = 0  # the wing behind the wall
    write_classes(mapper, classes)
    view, pose = mapper.view(whole(mapper)), np.zeros(3)
    goal = OpeningFrontiers().plan(view, pose, None, 0).stg
    if through_gap:
        assert np.hypot(*(goal - [1.45, 0.0])) < 0.2
    else:
        assert np.hypot(*goal) > 2.8  # the square's edge, not the strip
