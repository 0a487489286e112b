"""The discrete action set shared by the simulator, the controller and the agent (habitat's ids)."""

from enum import IntEnum


class Action(IntEnum):
    STOP = 0
    MOVE_FORWARD = 1
    TURN_LEFT = 2
    TURN_RIGHT = 3
