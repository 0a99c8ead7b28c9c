"""The locked legs as messages: the latched JointState, the lock request's fields and the
``leg_driver: locked legs`` diagnostic (assembler_ros.nodes.conversions)."""

import math

from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import JointState
from test_conversions import _snapshot

from assembler_ros.driver.locks import Locks
from assembler_ros.driver.request_queue import Result
from assembler_ros.nodes.conversions import (
    lock_request_args,
    locked_legs_joint_state,
    locks_diagnostic,
)


def test_the_locked_legs_are_a_joint_state_of_names_and_held_lengths():
    locks = Locks(legs=(0, 9), lengths=(0.5, 0.480437), stamp=12.25)
    msg = locked_legs_joint_state(locks)
    assert list(msg.name) == ["sp0_leg0", "sp1_leg3"]
    assert list(msg.position) == [0.5, 0.480437]
    assert list(msg.velocity) == [] and list(msg.effort) == []
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 250_000_000)
    assert list(locked_legs_joint_state(Locks()).name) == []


def test_a_lock_request_is_its_names_and_positions():
    msg = JointState(name=["sp1_leg3"], position=[math.nan], velocity=[1.0])
    names, positions = lock_request_args(msg)
    assert names == ["sp1_leg3"] and len(positions) == 1 and math.isnan(positions[0])


def _diag(**changes):
    d = locks_diagnostic(_snapshot(**changes), "virtual:test")
    assert d.name == "leg_driver: locked legs" and d.hardware_id == "virtual:test"
    return d.level, d.message, {v.key: v.value for v in d.values}


def test_the_diagnostic_warns_while_degraded_or_after_a_refusal():
    assert _diag() == (DiagnosticStatus.OK, "none locked", {"last request": ""})
    locks = Locks(legs=(9,), lengths=(0.480437,))
    ok = Result(True, "locked legs: locked sp1_leg3 at 0.480437 m; now 1 locked: ...")
    assert _diag(locks=locks, lock_result=ok) == (
        DiagnosticStatus.WARN,
        "degraded: 1 locked: sp1_leg3 at 0.480437 m",
        {"sp1_leg3": "0.480437", "last request": ok.message},
    )
    refused = Result(False, "lock request refused: unknown joint 'x'")
    level, message, values = _diag(lock_result=refused)
    assert (level, message) == (DiagnosticStatus.WARN, refused.message)
    assert values == {"last request": refused.message}
