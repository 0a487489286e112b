"""Local controller: follow a geodesic path to the short-term goal with the discrete action set.

Every step it solves a fast-marching distance field from the target over the current traversable
map (in a window around the agent and the target, so it stays cheap; marched slower near obstacles,
the more so the farther its forward moves land beside their heading: `lateral_drift.py`), walks that
field downhill to a waypoint a short way ahead, and turns until the waypoint is within half a turn
step of the heading, else moves forward. Forward moves that do not move the agent mark a bump in
front of it, so the next field routes around what the map did not show; blocked by what the map
shows where the field leads on, it first searches its own moves for the way through (`lattice`: a
passage barely wider than the robot; the moves are checked against where they should have taken
the robot, and searched anew from where they did: actuation noise); repeated bumps trigger a
backing-off turn. When the map and the bumps leave the robot no way out of where it stands, it
feels for one (`probe`): it turns to the most open heading it has not yet tried from there and moves
forward. Asked to (`retrace`), it drives back along its own trail, the one way known to be open.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from upen_pipeline.actions import Action
from upen_pipeline.geometry import GridSpec, compose, wrap_angle
from upen_pipeline.policies.bump_marks import BumpMarks
from upen_pipeline.policies.lateral_drift import LateralDrift
from upen_pipeline.policies.lattice import thread_passage
from upen_pipeline.policies.probe import RAY_M, BlockedMoves, next_heading
from upen_pipeline.policies.trail import Trail
from upen_pipeline.policies.traversable import (
    clearance_radius,
    clearance_speed,
    free_space,
    geodesic_distance,
    obstacle_distance,
)

THREAD_MOVES, THREAD_GAIN_M = 6, 1.0  # lattice search: forward moves at most, field metres to gain
OFF_COURSE_M = 0.02  # a searched move that lands farther than this from where it should, or turned
# farther than half a turn step from it, was not the move searched: search again from there
APPROACH_MOVES, APPROACHES = 2, 3  # final approach: forward moves at most; approaches per episode
WEDGED_M = 0.4  # a robot whose free region (bumps included) reaches no farther than this is wedged

_NEIGHBOURS = np.array([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)])


@dataclass
class ControllerConfig:
    turn_rad: float = np.deg2rad(10.0)
    forward_step: float = 0.25
    reach_tolerance: float = 0.15
    lookahead_cells: int = 8
    window_margin: float = 2.0
    stuck_motion: float = 0.03
    bump_radius: float = 0.08
    robot_radius: float = 0.18
    bump_lifetime: int = 150
    # The field is marched slower within this distance (m) beyond the robot radius of an obstacle, so
    # paths keep that much room where there is room (a path on the inflation boundary grazes walls).
    comfort_margin: float = 0.15
    # Under actuation noise paths keep this many times the RMS sideways offset of the robot's own
    # forward moves more (`lateral_drift.py`). Under the paper's noise (exact poses, UPEN, 500 steps)
    # a fixed 0.15 m left 23 collisions per episode, 0.25 m 16, this margin (0.31 m there) 13.
    drift_margin: float = 2.0

    @classmethod
    def for_robot(cls, robot) -> ControllerConfig:
        """The controller of a robot with `RobotConfig` `robot` (its turn, step and radius)."""
        return cls(
            turn_rad=np.deg2rad(robot.turn_deg), forward_step=robot.forward_step, robot_radius=robot.radius
        )


@dataclass
class ControlOutput:
    action: Action
    reached: bool
    reachable: bool
    waypoint: np.ndarray | None = None


class Controller:
    def __init__(self, spec: GridSpec, config: ControllerConfig | None = None):
        self.spec = spec
        self.config = config or ControllerConfig()
        self.bump_marks = BumpMarks(spec, self.config.bump_radius, self.config.bump_lifetime)
        self.steps, self.escapes = 0, 0
        self.last_action: Action | None = None
        self.last_pose: np.ndarray | None = None
        self.consecutive_bumps = 0
        self.last_blocked = False  # whether the last forward move was blocked (the progress monitor reads it)
        self._escape: list[Action] = []  # actions to take before the field again, last first
        self.blocked_moves = BlockedMoves(self.config.bump_lifetime)
        self.probes = 0  # headings tried to get out of a wedge
        self.trail = Trail()
        self.drift = LateralDrift()
        self._way_back: list[np.ndarray] = []  # trail places still to drive back to, next last
        self.retraces = 0
        self.retraces_given_up = 0  # retraces that a blocked move ended early
        self.threads = 0  # blocked moves after which the action lattice found the way through
        self.rethreads = 0  # searches again on the way, after a move that landed off its course
        self._approach: list[Action] = []  # the final approach's actions still to take, next last
        self.approaches = 0
        self._field: tuple[np.ndarray, np.ndarray] | None = None  # the last field and its window origin
        self._explained_bump: np.ndarray | None = None  # where a bump the map explains would be marked
        self._course: np.ndarray | None = None  # where a searched move sequence should have the robot now
        self._thread_goal = 0.0  # the field value (m) the sequence under way must reach
        self.usual_margin = clearance_radius(self.config.robot_radius, spec.resolution)
        self.margin_m = self.usual_margin  # what obstacles are inflated by for the target being driven to

    def reset(self) -> None:
        self.bump_marks.clear()
        self.steps, self.escapes, self.probes, self.retraces, self.retraces_given_up = 0, 0, 0, 0, 0
        self.threads = self.rethreads = self.approaches = 0
        self._approach = []
        self.blocked_moves.clear()
        self.trail.clear()
        self.drift.clear()
        self._way_back = []
        self.last_action, self.last_pose, self.consecutive_bumps, self._escape = None, None, 0, []
        self.last_blocked, self._explained_bump, self._course = False, None, None

    def notice_motion(self, pose: np.ndarray, occupied: np.ndarray | None = None) -> bool:
        """Called each step with the new pose estimate (and the obstacle map the last action was chosen
        on: a bump that what it shows explains marks nothing new, see `_explained`).

        Returns True when the last forward move was blocked.
        """
        blocked = False
        self.steps += 1
        self._settle_bump()
        moved = np.inf if self.last_pose is None else float(np.hypot(*(pose[:2] - self.last_pose[:2])))
        self._extend_trail(pose, moved)
        if self.last_action == Action.MOVE_FORWARD and self.last_pose is not None:
            if moved < self.config.stuck_motion:
                blocked = True
                # What stopped the robot touched its body: it lies about one radius ahead.
                ahead = self.last_pose[:2] + (self.config.robot_radius + self.config.bump_radius) * np.array(
                    [np.cos(self.last_pose[2]), np.sin(self.last_pose[2])]
                )
                if occupied is not None and self._explained(occupied, self.last_pose):
                    self._explained_bump = ahead  # marked unless `act` finds the way past it
                else:
                    self.bump_marks.mark(ahead, self.steps)
                self.blocked_moves.add(self.steps, self.last_pose)
                self._escape = []  # a probe's forward move was blocked: the next probe tries another way
                self._course, self._approach = None, []
                # The trail is not the way it was (actuation noise, or the reverse of a slide along an
                # obstacle, which no move makes): give it up.
                self.retraces_given_up += int(bool(self._way_back))
                self._way_back = []
            elif not self._jumped(moved):
                self.drift.add(self.last_pose, pose)
        self.last_blocked = blocked
        self.consecutive_bumps = self.consecutive_bumps + 1 if blocked else 0
        if self.consecutive_bumps >= 3:
            # Wedged: turn away by ~90 degrees before trusting the field again.
            self.escapes += 1
            side = Action.TURN_LEFT if self.escapes % 2 else Action.TURN_RIGHT  # alternate sides
            self._escape = [side] * round(np.pi / 2 / self.config.turn_rad)
            self.consecutive_bumps = 0
        self.last_pose = np.asarray(pose, dtype=float).copy()
        return blocked

    @property
    def comfort_margin_m(self) -> float:
        """The room (m) beyond the robot radius its paths keep where there is room: the usual margin,
        widened by the sideways scatter of its own forward moves."""
        return self.config.comfort_margin + self.config.drift_margin * self.drift.rms

    def _settle_bump(self) -> None:
        """Mark the explained bump that no search got past."""
        if self._explained_bump is not None:
            self.bump_marks.mark(self._explained_bump, self.steps)
            self._explained_bump = None

    def _explained(self, occupied: np.ndarray, pose) -> bool:
        """Whether an obstacle on the map touches the front half of the robot at `pose`: then it is
        what blocked the move, and a bump mark (a guess, a square dead ahead) may only close the gap
        beside it; in a passage barely wider than the robot, the marks closed the one way out. Such a
        bump is marked only when the lattice finds no way past it."""
        res, r = self.spec.resolution, self.config.robot_radius
        rows, cols, a = self._window(pose, r + 3 * res)
        cells = np.argwhere(occupied[rows, cols])
        if not len(cells):
            return False
        dy, dx = ((cells - a) * res).T
        near = np.hypot(dx, dy) <= r + 1.5 * res
        return bool(np.any(near & (dx * np.cos(pose[2]) + dy * np.sin(pose[2]) > 0)))

    def _extend_trail(self, pose, moved: float) -> None:
        """Add where the robot stands after a move of `moved` m (inf: the first pose); a pose jump (a
        correction of the estimate, not a move) starts a new trail, since the old one lies in the
        estimate's former frame."""
        if self._jumped(moved):
            self.trail.clear()
        if moved >= self.config.stuck_motion or not self.trail.places:
            self.trail.add(pose)

    def _jumped(self, moved: float) -> bool:
        """Whether the estimate moved farther than a step can take the robot: a correction, not a move."""
        return bool(np.isfinite(moved) and moved > 1.5 * self.config.forward_step)

    @property
    def retracing(self) -> bool:
        return bool(self._way_back)

    def retrace(self, distance_m: float) -> None:
        """Drive back `distance_m` along the trail, from the next `retrace_step` on."""
        self._way_back = self.trail.way_back(distance_m)[::-1]
        self._escape = []
        self.retraces += int(bool(self._way_back))

    def retrace_step(self, pose) -> Action | None:
        """The next action back along the trail: turn to face the place before, or drive to it; None
        when not retracing (or back where the retrace ends)."""
        reach = self.config.forward_step / 2
        while self._way_back and np.hypot(*(self._way_back[-1] - pose[:2])) < reach:
            self._way_back.pop()
        if not self._way_back:
            return None
        target = self._way_back[-1]
        bearing = wrap_angle(np.arctan2(target[1] - pose[1], target[0] - pose[0]) - pose[2])
        if abs(bearing) > self.config.turn_rad / 2:
            action = Action.TURN_LEFT if bearing > 0 else Action.TURN_RIGHT
        else:
            action = Action.MOVE_FORWARD
        return self._emit(action, pose, reached=False, reachable=True).action

    @property
    def bumps(self) -> np.ndarray:
        """(H, W) cells where recent forward moves were blocked (`bump_marks`: they expire)."""
        return self.bump_marks.mask(self.steps)

    def act(self, occupied: np.ndarray, pose: np.ndarray, target_xy: np.ndarray,
            bounds: tuple[slice, slice] | None = None, margin_m: float | None = None) -> ControlOutput:
        """One action towards `target_xy`; `occupied` (H, W) bool is the current obstacle map.

        `bounds`: the widest window worth searching (default the whole map); beyond the part of the map
        the agent knows everything is free, so a box around that part finds every way round there is.
        `margin_m`: the inflation radius the target's plan was made with (None: the usual one); the
        field, the wedge test and the lattice search all keep it."""
        cfg = self.config
        self._keep_margin(margin_m)
        if self._course is not None:
            action = self._follow_thread(occupied, pose)
            if action is not None:
                return self._emit(action, pose, reached=False, reachable=True)
        if self._escape:
            return self._emit(self._escape.pop(), pose, reached=False, reachable=True)
        target_xy = np.asarray(target_xy, dtype=float)
        if np.hypot(*(target_xy - pose[:2])) <= cfg.reach_tolerance:
            return ControlOutput(Action.STOP, reached=True, reachable=True)
        waypoint = self.waypoint(occupied, pose, target_xy, bounds)
        if self._explained_bump is not None:
            # Blocked by what the map shows, where the field leads on: a passage too narrow for the
            # field's headings? Search the robot's own moves; failing that, mark the bump as ever.
            actions = self._thread(occupied, pose) if waypoint is not None else None
            if actions:
                self._explained_bump = None
                self.threads += 1
                self._escape, self._course = actions[::-1], np.asarray(pose, dtype=float).copy()
                return self._emit(self._follow_thread(occupied, pose), pose, reached=False, reachable=True)
            self._settle_bump()
            waypoint = self.waypoint(occupied, pose, target_xy, bounds)
        if waypoint is None:
            action = self.unwedge(occupied, pose, self.margin_m)
            if action is not None:
                return ControlOutput(action, reached=False, reachable=True)
            return ControlOutput(Action.STOP, reached=False, reachable=False)
        bearing = wrap_angle(np.arctan2(waypoint[1] - pose[1], waypoint[0] - pose[0]) - pose[2])
        if abs(bearing) > cfg.turn_rad / 2:
            action = Action.TURN_LEFT if bearing > 0 else Action.TURN_RIGHT
        else:
            action = Action.MOVE_FORWARD
        out = self._emit(action, pose, reached=False, reachable=True)
        out.waypoint = waypoint
        return out

    def _emit(self, action: Action, pose, reached: bool, reachable: bool) -> ControlOutput:
        self.last_action = action
        return ControlOutput(action, reached=reached, reachable=reachable)

    def _keep_margin(self, margin_m: float | None) -> None:
        """Inflate by `margin_m` (None: the usual margin) until told otherwise."""
        self.margin_m = self.usual_margin if margin_m is None else float(margin_m)

    def unwedge(self, occupied: np.ndarray, pose, margin_m: float | None = None) -> Action | None:
        """The next action feeling for a way out when the robot is wedged (or one under way); else None.
        Also for a robot without a goal: wedged, no planner finds a valid place to start from.
        `margin_m`: as for `act`."""
        self._keep_margin(margin_m)
        if not self._escape:
            if not self.wedged(occupied, pose):
                return None
            self._escape = self._probe(occupied, pose)
        return self._emit(self._escape.pop(), pose, reached=False, reachable=True).action

    def _window(self, pose, half_m: float) -> tuple[slice, slice, np.ndarray]:
        """A square window of the map `half_m` around the robot, and the robot's cell in it."""
        rc, half = self.spec.world_to_cell(pose[:2]), int(np.ceil(half_m / self.spec.resolution))
        lo, hi = np.maximum(rc - half, 0), np.minimum(rc + half + 1, self.spec.shape)
        return slice(lo[0], hi[0]), slice(lo[1], hi[1]), rc - lo

    def wedged(self, occupied: np.ndarray, pose) -> bool:
        """Whether the map and the bumps leave the robot no way farther than WEDGED_M from where it is."""
        res = self.spec.resolution
        rows, cols, a = self._window(pose, 2 * WEDGED_M)
        blocked = occupied[rows, cols] | self.bump_marks.mask(self.steps, rows, cols)
        free = free_space(blocked, self.margin_m / res, [a])
        labels, _ = ndimage.label(free)
        cells = np.argwhere(labels == labels[a[0], a[1]])
        return bool(np.hypot(*(cells - a).T).max() * res < WEDGED_M)

    def _probe(self, occupied: np.ndarray, pose) -> list[Action]:
        """Turn to the heading to try, then two forward moves (the escape list, last action first)."""
        cfg, spec = self.config, self.spec
        rows, cols, _ = self._window(pose, RAY_M + 2 * cfg.robot_radius)
        # Clearance (m) to the faces of what the observations show; the bumps are what failed.
        clearance = (obstacle_distance(occupied[rows, cols]) - 0.5) * spec.resolution
        origin = np.array([rows.start, cols.start])

        def clearance_m(points):
            return _cell_values(clearance, origin, spec, points)

        heading = next_heading(pose, clearance_m, self.blocked_moves, self.steps, cfg.robot_radius,
                               spec.resolution)
        self.probes += 1
        turns = int(round(wrap_angle(heading - pose[2]) / cfg.turn_rad))
        side = Action.TURN_LEFT if turns > 0 else Action.TURN_RIGHT
        return [Action.MOVE_FORWARD] * 2 + [side] * abs(turns)

    @property
    def approaching(self) -> bool:
        return bool(self._approach)

    def approach(self, occupied: np.ndarray, pose, goal, within: float) -> Action | None:
        """The next action of the final approach to `goal`: the turns and at most APPROACH_MOVES forward
        moves (sweeps clear of the map's obstacles) that end within `within` of it. None when no such
        moves exist, or after APPROACHES approaches this episode (actuation noise moves the robot
        elsewhere each time)."""
        if not self._approach:
            if self.approaches >= APPROACHES:
                return None
            self.approaches += 1
            cfg, goal = self.config, np.asarray(goal, dtype=float)
            distance = float(np.hypot(*(goal - pose[:2])))
            clearance = self._clearance(occupied, pose, APPROACH_MOVES) or _open_space

            def distance_m(points):
                return np.hypot(*(points - goal).T)

            actions = thread_passage(pose, clearance, distance_m, cfg.turn_rad, cfg.forward_step,
                                     cfg.robot_radius, gain_m=distance - within, max_moves=APPROACH_MOVES)
            if not actions:
                return None
            self._approach = actions[::-1]
        return self._emit(self._approach.pop(), pose, reached=False, reachable=True).action

    def _clearance(self, occupied: np.ndarray, pose, moves: int):
        """Clearance (m, bilinear) to the faces of the map's obstacles and the bumps around `pose`, as a
        function of world points, within reach of `moves` forward moves; None when nothing is there."""
        cfg, spec = self.config, self.spec
        rows, cols, _ = self._window(pose, moves * cfg.forward_step + 2 * cfg.robot_radius)
        blocked = occupied[rows, cols] | self.bump_marks.mask(self.steps, rows, cols)
        if not blocked.any():
            return None
        face = (obstacle_distance(blocked) - 0.5) * spec.resolution  # m from each cell centre to a face
        origin = np.array([rows.start, cols.start])

        def clearance_m(points):
            rc = spec.world_to_continuous(points) - origin - 0.5  # fractional cell-centre coordinates
            return ndimage.map_coordinates(face, rc.T, order=1, mode="constant", cval=0.0)

        return clearance_m

    def _follow_thread(self, occupied: np.ndarray, pose) -> Action | None:
        """The next searched move; searched anew from `pose` when the moves so far did not land where
        they should have. None when the sequence is done or no longer finds a way."""
        cfg = self.config
        off = (np.hypot(*(pose[:2] - self._course[:2])) > OFF_COURSE_M
               or abs(wrap_angle(pose[2] - self._course[2])) > cfg.turn_rad / 2)
        if off:
            self.rethreads += 1
            self._escape = (self._thread(occupied, pose, self._thread_goal) or [])[::-1]
            self._course = np.asarray(pose, dtype=float).copy()
        if not self._escape:
            self._course = None
            return None
        action = self._escape.pop()
        self._course = _after(self._course, action, cfg)
        return action

    def _thread(self, occupied: np.ndarray, pose, goal_m: float | None = None) -> list[Action] | None:
        """The robot's own moves through the way the last field leads (`lattice.thread_passage`), on the
        map's obstacles and the bumps, or None; down to the field value `goal_m` (default THREAD_GAIN_M
        below the robot's), which is kept for searching again on the way."""
        cfg, spec = self.config, self.spec
        clearance_m = self._clearance(occupied, pose, THREAD_MOVES)
        if self._field is None or clearance_m is None:
            return None
        distance, lo = self._field

        def field_m(points):
            return _cell_values(distance, lo, spec, points)

        here = float(field_m(np.asarray(pose[:2], dtype=float)[None])[0])
        self._thread_goal = here - THREAD_GAIN_M if goal_m is None else goal_m
        if not here > self._thread_goal:
            return None  # already as far as the sequence was to take the robot
        # The clearance is to the faces (half a cell nearer than the cells' centres): the robot radius
        # the margin stands for.
        return thread_passage(pose, clearance_m, field_m, cfg.turn_rad, cfg.forward_step,
                              self.margin_m - spec.resolution / 2, gain_m=here - self._thread_goal,
                              max_moves=THREAD_MOVES,
                              tried=lambda yaw: self.blocked_moves.tried(self.steps, pose[:2], yaw))

    def waypoint(self, occupied: np.ndarray, pose: np.ndarray, target_xy: np.ndarray,
                 bounds: tuple[slice, slice] | None = None) -> np.ndarray | None:
        """The point `lookahead_cells` down the geodesic field from the agent, or None if unreachable.

        Obstacles (the map's and the recent bumps) are inflated by the robot radius only inside the
        window the field needs.
        """
        spec, cfg = self.spec, self.config
        agent_rc, target_rc = spec.world_to_cell(pose[:2]), spec.world_to_cell(target_xy)
        box_lo, box_hi = np.zeros(2, dtype=int), np.array(spec.shape)
        if bounds is not None:
            box_lo = np.minimum([bounds[0].start, bounds[1].start], np.minimum(agent_rc, target_rc))
            box_hi = np.maximum([bounds[0].stop, bounds[1].stop], np.maximum(agent_rc, target_rc) + 1)
            box_lo, box_hi = np.maximum(box_lo, 0), np.minimum(box_hi, spec.shape)
        # A small window is enough almost always; widen it when the way round leaves the window.
        for margin_m in (cfg.window_margin, 3 * cfg.window_margin, np.inf):
            margin = int(min(margin_m / spec.resolution, max(spec.shape)))
            lo = np.maximum(np.minimum(agent_rc, target_rc) - margin, box_lo)
            hi = np.minimum(np.maximum(agent_rc, target_rc) + margin + 1, box_hi)
            a, t = agent_rc - lo, target_rc - lo
            if not (0 <= t[0] < hi[0] - lo[0] and 0 <= t[1] < hi[1] - lo[1]):
                return None
            rows, cols = slice(lo[0], hi[0]), slice(lo[1], hi[1])
            blocked = occupied[rows, cols] | self.bump_marks.mask(self.steps, rows, cols)
            clearance = obstacle_distance(blocked)
            radius = self.margin_m / spec.resolution
            window = free_space(blocked, radius, [a, t], distance=clearance)
            speed = clearance_speed(clearance, radius, self.comfort_margin_m / spec.resolution)
            distance = _geodesic_field(window, t, spec.resolution, speed)
            if np.isfinite(distance[a[0], a[1]]):
                self._field = (distance, lo)
                break
            if np.all(lo == box_lo) and np.all(hi == box_hi):
                return None
        else:
            return None
        cell = a.copy()
        for _ in range(cfg.lookahead_cells):
            nxt = cell + _NEIGHBOURS
            ok = ((nxt[:, 0] >= 0) & (nxt[:, 0] < window.shape[0])
                  & (nxt[:, 1] >= 0) & (nxt[:, 1] < window.shape[1]))
            nxt = nxt[ok]
            values = distance[nxt[:, 0], nxt[:, 1]]
            best = int(np.argmin(values))
            if not values[best] < distance[cell[0], cell[1]]:
                break
            cell = nxt[best]
        if np.array_equal(cell, t):
            return target_xy
        return spec.cell_to_world(cell + lo)


def _after(pose: np.ndarray, action: Action, config: ControllerConfig) -> np.ndarray:
    """Where `action` takes a robot at `pose` when the wheels do exactly what is commanded."""
    forward = config.forward_step if action == Action.MOVE_FORWARD else 0.0
    turn = {Action.TURN_LEFT: config.turn_rad, Action.TURN_RIGHT: -config.turn_rad}.get(action, 0.0)
    return compose(pose, (forward, 0.0, turn))


def _open_space(points) -> np.ndarray:
    """The clearance where nothing is near."""
    return np.full(len(points), np.inf)


def _cell_values(values: np.ndarray, origin, spec: GridSpec, points) -> np.ndarray:
    """`values` of a map window whose first cell is `origin`, at the cells of world `points` (k, 2);
    inf outside the window."""
    rc = spec.world_to_cell(points) - origin
    inside = np.all((rc >= 0) & (rc < values.shape), axis=1)
    out = np.full(len(points), np.inf)
    out[inside] = values[rc[inside, 0], rc[inside, 1]]
    return out


def _geodesic_field(traversable: np.ndarray, target_rc, resolution: float, speed=None) -> np.ndarray:
    """Distance (m; travel time with `speed`) to the target for walking its field downhill: cell
    centres half a cell farther than fast marching says, the target itself 0; inf where unreachable."""
    out = geodesic_distance(traversable, target_rc, resolution, speed)
    reachable = np.isfinite(out)
    if reachable.any():
        out[reachable] += resolution / 2
        out[target_rc[0], target_rc[1]] = 0.0
    return out
