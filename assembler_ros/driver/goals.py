"""The driver's goal history: each trajectory's fate, in action_msgs/GoalStatus terms.

A submitted trajectory is a goal: ACCEPTED when loaded, EXECUTING once started, and it ends
SUCCEEDED (reached within goal_tolerance), CANCELED (stopped, or replaced before execute)
or ABORTED (a fault, a disable). The last GOAL_HISTORY goals are kept, oldest first, for
the ``~/status`` GoalStatusArray.
"""

from __future__ import annotations

import collections
import dataclasses
import enum
import time

GOAL_HISTORY = 10  # goals kept in the status list


class GoalState(enum.IntEnum):
    """A goal's status code."""

    # mirror action_msgs/msg/GoalStatus STATUS_*, written out: the driver does not import ROS
    UNKNOWN = 0
    ACCEPTED = 1
    EXECUTING = 2
    CANCELING = 3
    SUCCEEDED = 4
    CANCELED = 5
    ABORTED = 6


#: The states a goal ends in (a plain GoalStatus int tests as a member too).
TERMINAL = frozenset({GoalState.SUCCEEDED, GoalState.CANCELED, GoalState.ABORTED})


@dataclasses.dataclass(frozen=True)
class Goal:
    """One trajectory's fate: 16-byte id, state, wall-clock acceptance time (s), reason."""

    goal_id: bytes
    state: GoalState
    stamp: float
    text: str


class GoalHistory:
    """The last ``size`` goals, and which of them is executing."""

    def __init__(self, size: int = GOAL_HISTORY):
        self._size = size
        self._goals: collections.OrderedDict[bytes, Goal] = collections.OrderedDict()
        self.executing: bytes | None = None  # the id of the goal being executed

    @property
    def goals(self) -> tuple[Goal, ...]:
        """Oldest first, the most recently changed last."""
        return tuple(self._goals.values())

    def set(self, goal_id: bytes, state: GoalState, text: str) -> Goal:
        """Record ``goal_id``'s new state (it keeps the stamp of its acceptance); the new Goal."""
        stamp = self._goals[goal_id].stamp if goal_id in self._goals else time.time()
        goal = self._goals[goal_id] = Goal(goal_id, state, stamp, text)
        self._goals.move_to_end(goal_id)
        while len(self._goals) > self._size:
            self._goals.popitem(last=False)
        return goal

    def start(self, goal_id: bytes, text: str) -> Goal:
        """``goal_id`` starts executing."""
        self.executing = goal_id
        return self.set(goal_id, GoalState.EXECUTING, text)

    def finish(self, state: GoalState, text: str) -> Goal | None:
        """End the executing goal in ``state``; the ended Goal, or None if none executes."""
        if state not in TERMINAL:
            raise ValueError(f"a goal cannot end {state.name}")
        if self.executing is None:
            return None
        goal, self.executing = self.set(self.executing, state, text), None
        return goal
