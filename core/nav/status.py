"""The status of a navigation goal (action_msgs/GoalStatus), in a leaf module of its own.

Kept apart from :mod:`core.nav.navigator` so that the language layers, which compare the
statuses a snapshot carries (by name), can import it without the planner, the costmap and
the simulator behind the navigator.
"""

from __future__ import annotations

from enum import IntEnum


class GoalStatus(IntEnum):
    """action_msgs/msg/GoalStatus values."""

    UNKNOWN = 0
    ACCEPTED = 1
    EXECUTING = 2
    CANCELING = 3
    SUCCEEDED = 4
    CANCELED = 5
    ABORTED = 6

    @property
    def terminal(self) -> bool:
        return self in (GoalStatus.SUCCEEDED, GoalStatus.CANCELED, GoalStatus.ABORTED)


# The navigation status shown and believed when there is no goal at all (not an action_msgs value).
IDLE = "IDLE"
# The statuses of a goal on its way, by name: the robot is (about to be) driving to it.
ACTIVE_STATUSES = frozenset({GoalStatus.ACCEPTED.name, GoalStatus.EXECUTING.name})
SUCCEEDED = GoalStatus.SUCCEEDED.name
