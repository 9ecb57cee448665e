"""The three intersection tasks and their highway-env destinations.

The ego enters from the south approach ``o0``. highway-env numbers the four
approaches counter-clockwise (south, west, north, east in its screen frame), so
``o1`` is reached by a left turn, ``o2`` straight on and ``o3`` by a right turn;
``tests/test_env.py`` checks this from the ego's heading change on arrival.
"""

from __future__ import annotations

TASKS: tuple[str, ...] = ("left", "straight", "right")
DESTINATIONS: dict[str, str] = {"left": "o1", "straight": "o2", "right": "o3"}
ACTIONS: tuple[str, ...] = ("slow_down", "cruise", "speed_up")
"""the action names, by index: the one definition of the actions (the wire format's enum follows it)"""
SLOW_DOWN, CRUISE, SPEED_UP = (ACTIONS.index(name) for name in ("slow_down", "cruise", "speed_up"))
OUTCOMES: tuple[str, ...] = ("arrived", "crashed", "timeout", "decision_timeout")


def check_task(task: str) -> str:
    """Return ``task`` if it is known, else raise ``ValueError`` naming the known ones."""
    if task not in DESTINATIONS:
        raise ValueError(f"unknown task {task!r}; known tasks: {', '.join(TASKS)}")
    return task


def check_action(action: int) -> int:
    if not isinstance(action, (int,)) or isinstance(action, bool) or not 0 <= action < len(ACTIONS):
        raise ValueError(f"action must be an integer in 0..{len(ACTIONS) - 1} ({', '.join(ACTIONS)}), got {action!r}")
    return action
