"""The goal history (assembler_ros.driver.goals)."""

import uuid

import pytest

from assembler_ros.driver.goals import TERMINAL, GoalHistory, GoalState


def ids(n):
    return [uuid.uuid4().bytes for _ in range(n)]


def test_terminal_states_are_the_last_codes_and_plain_ints_test_as_members():
    assert TERMINAL == {s for s in GoalState if s > GoalState.CANCELING}
    assert all(int(s) in TERMINAL for s in TERMINAL) and int(GoalState.EXECUTING) not in TERMINAL


def test_a_goal_keeps_its_acceptance_stamp_and_moves_to_the_end_when_it_changes():
    h = GoalHistory()
    a, b = ids(2)
    first = h.set(a, GoalState.ACCEPTED, "a")
    h.set(b, GoalState.ACCEPTED, "b")
    again = h.set(a, GoalState.CANCELED, "replaced")
    assert again.stamp == first.stamp
    assert again.state is GoalState.CANCELED and again.text == "replaced"
    assert [g.goal_id for g in h.goals] == [b, a] and h.goals[-1] is again


def test_only_the_newest_goals_are_kept():
    h = GoalHistory(size=3)
    made = ids(5)
    for goal_id in made:
        h.set(goal_id, GoalState.ACCEPTED, "")
    assert [g.goal_id for g in h.goals] == made[-3:]


def test_finish_ends_the_executing_goal_once():
    h = GoalHistory()
    [a] = ids(1)
    h.set(a, GoalState.ACCEPTED, "")
    assert h.finish(GoalState.ABORTED, "nothing runs") is None
    assert h.goals[-1].state is GoalState.ACCEPTED
    started = h.start(a, "executing")
    assert h.executing == a and started.state is GoalState.EXECUTING
    done = h.finish(GoalState.SUCCEEDED, "reached")
    assert done.goal_id == a and done.state is GoalState.SUCCEEDED and done.stamp == started.stamp
    assert h.executing is None and h.finish(GoalState.CANCELED, "again") is None
    assert [g.state for g in h.goals] == [GoalState.SUCCEEDED]


@pytest.mark.parametrize("state", sorted(set(GoalState) - TERMINAL))
def test_a_goal_cannot_finish_in_a_state_that_is_not_an_end(state):
    h = GoalHistory()
    [a] = ids(1)
    h.start(a, "executing")
    with pytest.raises(ValueError):
        h.finish(state, "")
    assert h.executing == a
