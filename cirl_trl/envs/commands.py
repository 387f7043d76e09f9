"""The planner's high-level commands, in the order used everywhere in cirl_trl.

The integer value is what the environment puts in ``observation["command"]`` and what
selects the actor's branch: 0 Follow, 1 Straight, 2 TurnLeft, 3 TurnRight.
Steering follows CARLA's sign: positive steer turns right.
"""

from __future__ import annotations

from enum import IntEnum


class Command(IntEnum):
    """A high-level command from the route planner."""

    FOLLOW = 0
    """Follow the lane (no intersection ahead, or only one way through it)."""
    STRAIGHT = 1
    """Go straight at the next intersection."""
    TURN_LEFT = 2
    """Turn left at the next intersection."""
    TURN_RIGHT = 3
    """Turn right at the next intersection."""


NUM_COMMANDS = len(Command)
COMMAND_NAMES = tuple(c.name for c in Command)
