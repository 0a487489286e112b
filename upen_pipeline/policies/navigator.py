"""When to plan, and turning plans into actions: the one place replanning is decided.

Every step the navigator replans when it has no plan, when the replanning period has passed, or
when the agent has reached its short-term goal; then the controller steers towards the goal. The
controller only reports; when it is stuck (STOP before the goal), the navigator decides: look around
if it has just planned, else give up the goal, replan, and try the chain's escape policy if the
controller cannot reach the new goal either. A progress monitor watches for the stalls the controller
does not report (oscillating between goals, pushing against what the map misses): then the
short-term goal is marked unreachable for the policy (never the final point goal) and the navigator
replans at once. When exploring reveals little for a while, the coverage rescue (`rescue.py`) hands
the replans to the observed map's frontiers for a while. Every plan reads the maps with the
controller's bumps blocking, like observed obstacles, whatever the prediction says.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import replace

import numpy as np

from planners import time_cuts
from upen_pipeline.actions import Action
from upen_pipeline.config import Config
from upen_pipeline.mapping.mapper import Mapper
from upen_pipeline.mapping.view import MapView, Window
from upen_pipeline.policies.controller import Controller, ControllerConfig
from upen_pipeline.policies.plan import Plan
from upen_pipeline.policies.policy import Policy
from upen_pipeline.policies.progress import UNREACHABLE_RADIUS_M, GoalPursuit, ProgressConfig, ProgressMonitor
from upen_pipeline.policies.rescue import CoverageRescue, RescueConfig
from upen_pipeline.policies.traversable import clearance_radius, tight_radius

REACHED_M = 0.25  # a short-term goal this close is reached: plan the next one
GIVE_UP_M = 0.3  # a goal its policy gives up on arrival (a frontier) is given up this close
JUST_PLANNED = 3  # steps after a plan in which being stuck means "look around", not "replan again"
RETRACE_M = 1.5  # how far a robot stalled twice in one place drives back along its trail
STALLED_AGAIN_M = 1.0  # a stall this near the last one is in the same place
NEAR_GOAL = 0.75  # of the success radius: where an agent that knows its pose stops
ESTIMATED_STOP_M = 0.05  # `policy.stop_within` "auto" with estimated poses


def stop_within(config: Config) -> float:
    """How near the goal (m, by the pose estimate) the agent stops: see `policy.stop_within`."""
    p = config.policy
    if p.stop_within != "auto":
        return float(p.stop_within)
    return NEAR_GOAL * p.success_radius if config.slam.mode == "gt" else ESTIMATED_STOP_M


class Navigator:
    def __init__(self, config: Config, task: str, policy: Policy, spec):
        self.config, self.task, self.policy = config, task, policy
        p = config.policy
        self.replan_every = p.replan_every_explore if task == "explore" else p.replan_every_pointnav
        self.controller = Controller(spec, ControllerConfig.for_robot(config.robot))
        self.stop_within = stop_within(config)
        self.monitor = ProgressMonitor(ProgressConfig.from_policy(p))
        self.pursuit = GoalPursuit(p.progress_goal_replans, p.progress_min_motion_m)
        rescue = RescueConfig.from_policy(p)
        if task != "explore":  # a point goal is found by going to it: never rescue
            rescue = replace(rescue, window=0)
        radius, resolution = config.robot.radius, config.mapping.resolution
        self.rescue = CoverageRescue(rescue, clearance_radius(radius, resolution),
                                     tight_radius(radius, resolution))
        self.reset()

    def reset(self, goal=None) -> None:
        self.policy.reset()
        self.controller.reset()
        self.monitor.reset()
        self.pursuit.reset()
        self.rescue.reset()
        self.goal = None if goal is None else np.asarray(goal, dtype=float)
        self.plan: Plan | None = None
        self.last_stg: np.ndarray | None = None  # the short-term goal of the last plan there was
        self.probes_seen = 0  # the controller's wedge probes already answered
        self.last_stall_xy: np.ndarray | None = None
        self.since_plan, self.plans_made, self.plan_failures = 0, 0, 0
        self.plan_ms: list[float] = []  # every planning call, the ones stuck control triggers included
        self.plan_modes: Counter = Counter()  # which mode (plan reason) decided each replan
        self.time_cuts_before = time_cuts()  # solves time decided before this episode (this process)

    def act(self, mapper: Mapper, pose: np.ndarray, timer) -> Action:
        t = time.perf_counter()
        rescue_starts = self.rescue.update(mapper.observed.observed_m2)
        if self._stalled(mapper, pose):
            self._recover(mapper, pose)
            t = timer.add("planning", t)
        elif rescue_starts and not self.controller.retracing:
            self._replan(mapper, pose)
            t = timer.add("planning", t)
        elif not self.controller.retracing:  # a stall's plan waits until the robot is back out
            if (self.plan is not None and self.plan.give_up is not None
                    and self._near(self.plan.stg, pose, GIVE_UP_M)):
                self.plan.give_up()
                self.plan = None
            if (self.plan is None or self.since_plan >= self.replan_every
                    or self._near(self.plan.stg, pose, REACHED_M)):
                self._replan(mapper, pose)
                t = timer.add("planning", t)
        action = self._control(mapper, pose)
        self._notice_wedge()
        timer.add("control", t)
        self.since_plan += 1
        return action

    def _notice_wedge(self) -> None:
        """The controller has started feeling its way out of a wedge: the goal that led the robot there
        is unreachable in practice (unless it is the final goal). Left choosable, it drew the robot back
        into the same spot beside a table as soon as it got out (`test:17`: 250 steps)."""
        if self.controller.probes == self.probes_seen:
            return
        self.probes_seen = self.controller.probes
        if self.last_stg is not None:
            self._give_up(self.last_stg)

    def _give_up(self, stg) -> None:
        """Tell the policies a short-term goal is unreachable in practice, unless it is the final goal
        (which is never dropped)."""
        if not self._is_final_goal(stg):
            self.policy.mark_unreachable(stg)
            self.rescue.policy.mark_unreachable(stg)

    def stats(self) -> dict:
        """What decided this episode's plans: replans per mode, and the policies' own counters."""
        return {"plan_modes": dict(sorted(self.plan_modes.items())), "stalls_detected": self.monitor.stalls,
                "goals_not_approached": self.pursuit.given_up,
                "rescues": self.rescue.rescues, "rescue_revealed_m2": self.rescue.revealed_m2,
                "wedge_probes": self.controller.probes, "retraces": self.controller.retraces,
                "retraces_given_up": self.controller.retraces_given_up,
                "lattice_threads": self.controller.threads, "lattice_rethreads": self.controller.rethreads,
                "final_approaches": self.controller.approaches,
                "lateral_drift_m": self.controller.drift.rms,  # widens the room the controller keeps
                "time_cut_solves": time_cuts() - self.time_cuts_before,  # > 0: not exactly reproducible
                **self.policy.stats()}

    @staticmethod
    def _near(xy, pose, distance: float) -> bool:
        return bool(np.hypot(*(xy - pose[:2])) < distance)

    def _seed(self) -> int:
        return int(self.config.seed * 100_003 + self.plans_made)

    def _stalled(self, mapper: Mapper, pose) -> bool:
        """This step completes a window without progress (see `ProgressMonitor`)."""
        return self.monitor.update(pose[:2], mapper.observed.observed_m2, self.controller.last_blocked)

    def _recover(self, mapper: Mapper, pose) -> None:
        """A stall: the short-term goal is unreachable in practice. The policy is told (so that it does
        not choose it again) unless it is the final goal, which is never dropped; the replan that
        follows reads the maps as they are now, with what blocked the robot blocking. Stalled again
        where it stalled last, the robot first drives back along its trail: there the map may close
        every way out (a corner behind a bin), and the way it came is the one it knows is open.
        (Retracing at every stall also undid benign ones, such as a look around that saw little: 12 of
        20 episodes covered less.)"""
        if self.last_stall_xy is not None and self._near(self.last_stall_xy, pose, STALLED_AGAIN_M):
            self.controller.retrace(RETRACE_M)
        self.last_stall_xy = np.asarray(pose[:2], dtype=float).copy()
        if self.plan is not None:
            self._give_up(self.plan.stg)
        self._replan(mapper, pose, trigger="progress")

    def _replan(self, mapper: Mapper, pose, trigger: str = "") -> None:
        """Plan now; `trigger` (e.g. "progress") prefixes the mode recorded when not the usual schedule.
        A plan for the goal the robot has been failing to get nearer (`GoalPursuit`) gives that goal up
        and plans once more; only the plan kept counts as a replan."""
        self.plans_made += 1  # first: the seed of this replan's planning calls
        plan, mode = self._plan(mapper, pose, trigger)
        if self._pursued_in_vain(plan, pose):
            self._give_up(plan.stg)
            plan, mode = self._plan(mapper, pose, f"{trigger}, no approach" if trigger else "no approach")
            self._pursued_in_vain(plan, pose)  # the pursuit of the new goal starts here
        self.plan, self.since_plan = plan, 0
        if plan is not None:
            self.last_stg = plan.stg
        self.plan_modes[mode] += 1
        if plan is None or getattr(plan.source, "last_resort", False):
            self.plan_failures += 1  # no planner found a path (a straight line to the goal is no plan)

    def _plan(self, mapper: Mapper, pose, trigger: str) -> tuple[Plan | None, str]:
        """The rescue's plan while it is active, else the policy's; with the mode it is recorded as."""
        plan = None
        if self.rescue.active:
            plan = self.plan_with(self.rescue.policy, mapper, pose)
            if plan is None:
                self.rescue.stop()
            else:
                trigger = f"rescue{', ' + trigger if trigger else ''}"
        if plan is None:
            plan = self.plan_with(self.policy, mapper, pose)
        reason = plan.reason if plan is not None else "no plan"
        return plan, f"{trigger}: {reason}" if trigger else reason

    def _pursued_in_vain(self, plan: Plan | None, pose) -> bool:
        """Records that `plan` was chosen; True when its goal is one the robot keeps failing to get
        nearer (`GoalPursuit`). The final goal is never given up."""
        return plan is not None and not self._is_final_goal(plan.stg) and self.pursuit.chosen(plan.stg, pose)

    def _is_final_goal(self, stg) -> bool:
        return self.goal is not None and bool(np.hypot(*(stg - self.goal)) < UNREACHABLE_RADIUS_M)

    def plan_with(self, policy: Policy, mapper: Mapper, pose) -> Plan | None:
        """One planning call of `policy` on the planning window around the agent (and the goal)."""
        t = time.perf_counter()
        try:
            view = self._view(mapper, mapper.planning_window(pose, self.goal))
            return policy.plan(view, pose, self.goal, self._seed())
        finally:
            self.plan_ms.append((time.perf_counter() - t) * 1e3)

    def _view(self, mapper: Mapper, window: Window) -> MapView:
        """The maps a policy plans on: the controller's bumps block there as they do for the controller."""
        return MapView(mapper, window, bumps=self.controller.bumps)

    def _control(self, mapper: Mapper, pose) -> Action:
        goal_distance = np.hypot(*(self.goal - pose[:2])) if self.goal is not None else np.inf
        if goal_distance <= self.stop_within:
            return Action.STOP
        if goal_distance <= NEAR_GOAL * self.config.policy.success_radius or self.controller.approaching:
            # Where a robot that knows its pose would stop: with an estimated pose, the few moves that
            # end nearest the goal first (the estimate's error adds to the stopping distance).
            return self.controller.approach(mapper.occupied, pose, self.goal, self.stop_within) or Action.STOP
        back = self.controller.retrace_step(pose)
        if back is not None:
            return back
        if self.plan is None:  # look around until something can be planned, or feel for a way out
            return self.controller.unwedge(mapper.occupied, pose) or Action.TURN_LEFT
        target = self.goal if goal_distance < self.config.policy.stg_distance else self.plan.stg
        bounds = mapper.planning_window(pose, self.goal)
        out = self.controller.act(mapper.occupied, pose, target, bounds, self.plan.margin_m)
        if out.action != Action.STOP:
            return out.action
        if self.since_plan < JUST_PLANNED:
            # Just replanned and still stuck: look around (new views change the map) instead of
            # replanning at every step, which costs a full planning call each time.
            return Action.TURN_LEFT
        return self._unstick(mapper, pose, bounds)

    def _unstick(self, mapper: Mapper, pose, bounds) -> Action:
        """The controller reached (or cannot reach) the goal: never STOP an episode here; replan now."""
        if self.plan.give_up is not None:
            # Unreachable, or reached yet still a frontier (cells under and beside the robot are
            # never in view): either way, going there again would not reveal anything.
            self.plan.give_up()
        self._replan(mapper, pose)
        if self.plan is None:
            return Action.TURN_LEFT
        out = self.controller.act(mapper.occupied, pose, self.plan.stg, bounds, self.plan.margin_m)
        escape = self.policy.escape
        if out.action == Action.STOP and escape is not None and self.plan.source is not escape:
            # The controller cannot reach what the planner chose (the belief can call a cell free
            # that the observations the controller follows call occupied): try the escape policy.
            plan = escape.plan(self._view(mapper, bounds), pose, self.goal, self._seed())
            if plan is not None:
                plan.source = escape
                self.plan, self.last_stg = plan, plan.stg
                self.plan_modes[f"escape: {plan.reason}"] += 1
                out = self.controller.act(mapper.occupied, pose, self.plan.stg, bounds, self.plan.margin_m)
        return Action.TURN_LEFT if out.action == Action.STOP else out.action
