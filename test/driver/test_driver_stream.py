"""The setpoint stream (assembler_ros.driver.stream)."""

import time

import numpy as np

from assembler_ros.driver.config import STALE_CYCLES, DriverConfig
from assembler_ros.driver.setpoints import brake, setpoint_violation
from assembler_ros.driver.stream import SetpointStream

CFG = DriverConfig()
HELD = np.full(24, 0.48)


def test_nothing_is_sent_at_first():
    s = SetpointStream()
    assert s.last is None and not np.any(s.velocities)
    assert s.time == 0.0 and s.stamp == 0.0 and s.recent().size == 0


def test_a_send_is_recorded_as_is_with_both_clocks():
    s = SetpointStream()
    p, v = HELD.copy(), np.full(24, 0.01)
    before = time.time()
    s.sent(p, v, 12.5)
    assert s.last is p and s.velocities is v and s.time == 12.5
    assert before <= s.stamp <= time.time()


def test_the_window_holds_the_last_sets_oldest_first():
    s = SetpointStream(window=3)
    sets = [HELD + 1e-4 * k for k in range(5)]
    for k, p in enumerate(sets):
        s.sent(p, np.zeros(24), float(k))
    window = s.recent()
    assert window.shape == (3, 24) and np.array_equal(window, np.array(sets[-3:]))
    assert np.array_equal(window[-1], s.last)
    assert SetpointStream().recent().shape == (0,) and STALE_CYCLES > 1


def test_restart_forgets_the_last_set_and_the_window():
    s = SetpointStream()
    v = np.full(24, 0.01)
    s.sent(HELD, v, 1.0)
    s.restart()
    assert s.last is None and s.recent().size == 0
    # a step from nothing is never judged by its speed
    assert s.violation(HELD + 0.05, 1.001, CFG) is None


def test_the_guard_judges_a_step_from_the_last_set_and_its_time():
    s = SetpointStream()
    s.sent(HELD, np.zeros(24), 1.0)
    for p, now in [(HELD + 0.00025, 1.01), (HELD + 0.001, 1.01), (HELD + 0.6, 1.5)]:
        assert s.violation(p, now, CFG) == setpoint_violation(p, HELD, now - 1.0, CFG)
    assert s.violation(HELD + 0.00025, 1.01, CFG) is None
    assert s.violation(HELD + 0.001, 1.01, CFG) is not None


def test_a_stop_brakes_from_the_last_set_and_a_freeze_buys_no_extra_travel():
    s = SetpointStream()
    v = np.linspace(-0.025, 0.025, 24)
    s.sent(HELD, v, 0.0)  # sent at 0: now is the time since, exactly
    dt = 0.01
    p1, v1 = s.brake(dt, CFG)
    p2, v2 = brake(HELD, v, dt, CFG.acceleration_max)
    assert np.array_equal(p1, p2) and np.array_equal(v1, v2)
    frozen = s.brake(10.0, CFG)
    capped = s.brake(CFG.step_interval_max, CFG)
    assert all(np.array_equal(a, b) for a, b in zip(frozen, capped, strict=True))
