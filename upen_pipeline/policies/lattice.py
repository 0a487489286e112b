"""Threading a narrow passage with the robot's own actions: a search over its action lattice.

The controller walks a distance field downhill and turns in steps of 10 degrees, which is enough where
there is room. A passage a little wider than the robot leaves its centre a band narrower than one
forward step (0.48 m between a cabinet and a wall for a robot 0.36 m wide: a band of 12 cm, with
forward moves of 25 cm), and a heading that the field gives rarely lands the robot in it: it drives
into the cabinet's corner, and the corner is on the map. Here the robot's moves themselves are
searched, best first: a turn by any number of steps, then one forward move, whose sweep keeps the
robot's radius from every obstacle on the map; the sequence that ends lowest on the field wins.
Where the map puts the robot nearer than its radius to an obstacle (the map a few cm off, in such a
passage), a move may keep the room the robot has but never go nearer: with the radius required from
the first sample on, no move at all was clear, and the bump marks closed the passage.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable

import numpy as np

from upen_pipeline.actions import Action

Points = Callable[[np.ndarray], np.ndarray]  # (k, 2) world points -> (k,) values

SWEEP_SAMPLE_M = 0.02  # a forward move's sweep is checked this often
KEY_M = 0.02  # states this near (and at the same heading) are one
STEP_COST_M = 0.02  # field metres one action is worth: of two ways as far, the shorter wins


def thread_passage(pose, clearance_m: Points, field_m: Points, turn_rad: float, step_m: float,
                   radius: float, gain_m: float, max_moves: int = 6, max_nodes: int = 3000,
                   tried: Callable[[float], bool] | None = None) -> list[Action] | None:
    """The actions (first action first) of the shortest turn-and-forward sequence from `pose` that ends
    at least `gain_m` lower on `field_m` (its target's distance field), every forward sweep at least
    `radius` from the obstacles (`clearance_m`); None when no sequence of up to `max_moves` forward
    moves gets there within `max_nodes` expanded states. `tried(yaw)`: first moves known to be blocked
    (the map let them through once already)."""
    turns = int(round(2 * np.pi / turn_rad))
    offsets = np.arange(turns)
    offsets = np.where(offsets > turns // 2, offsets - turns, offsets)  # -17..18 steps for 10 degrees
    samples = int(np.ceil(step_m / SWEEP_SAMPLE_M))
    along = np.arange(1, samples + 1) * (step_m / samples)
    start = float(field_m(np.asarray(pose[:2], dtype=float)[None])[0])
    if not np.isfinite(start):
        return None
    target = start - gain_m
    # heap of (priority, tie, x, y, yaw, moves, actions)
    heap = [(start, 0, float(pose[0]), float(pose[1]), float(pose[2]), 0, ())]
    seen, tie = set(), 1
    for _ in range(max_nodes):
        if not heap:
            return None
        _, _, x, y, yaw, moves, actions = heapq.heappop(heap)
        if moves >= max_moves:
            continue
        headings = yaw + offsets * turn_rad
        direction = np.stack([np.cos(headings), np.sin(headings)], axis=-1)  # (n, 2)
        sweep = np.array([x, y]) + direction[:, None, :] * along[None, :, None]  # (n, s, 2)
        here, *along_sweeps = clearance_m(np.vstack([[x, y], sweep.reshape(-1, 2)]))  # one map query
        # Where the map puts the robot nearer than its radius to an obstacle (the map is a few cm off
        # there: the robot stands where it is), a move may keep what room there is, never go nearer.
        floor = min(radius, float(here))
        clear = np.reshape(along_sweeps, (len(headings), -1)).min(axis=1) >= floor - 1e-9
        if moves == 0 and tried is not None:
            clear &= ~np.array([tried(h) for h in headings])
        ends = sweep[:, -1]
        values = field_m(ends)
        for i in np.flatnonzero(clear & np.isfinite(values)):
            heading_index = int(offsets[i] + round(yaw / turn_rad)) % turns
            key = (round(ends[i, 0] / KEY_M), round(ends[i, 1] / KEY_M), heading_index)
            if key in seen:
                continue
            seen.add(key)
            turn = Action.TURN_LEFT if offsets[i] > 0 else Action.TURN_RIGHT
            path = actions + (turn,) * abs(int(offsets[i])) + (Action.MOVE_FORWARD,)
            if values[i] <= target:
                return list(path)
            heapq.heappush(heap, (float(values[i]) + STEP_COST_M * len(path), tie, float(ends[i, 0]),
                                  float(ends[i, 1]), float(headings[i]), moves + 1, path))
            tie += 1
    return None
