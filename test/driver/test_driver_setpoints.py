"""The setpoint guard and the braking ramp (assembler_ros.driver.setpoints)."""

import re

import numpy as np
import pytest

from assembler_ros.driver.config import DriverConfig
from assembler_ros.driver.setpoints import brake, setpoint_violation

CFG = (
    DriverConfig()
)  # velocity_max 0.025 m/s, acceleration_max 0.1 m/s^2, legs [0.38044, 0.580434] m


def test_valid_setpoints_pass_and_the_first_after_enable_has_no_speed_check():
    held = np.full(24, 0.48)
    assert setpoint_violation(held, None, 0.0, CFG) is None
    assert setpoint_violation(held + 0.00025, held, 0.01, CFG) is None  # exactly 0.025 m/s
    assert setpoint_violation(held + 0.026, None, 0.0, CFG) is None


@pytest.mark.parametrize(
    "change, reason",
    [
        ({3: np.nan}, "setpoint of sp0_leg3 is nan, not finite"),
        ({23: 0.6}, r"setpoint of sp3_leg5 0.600000 m is outside \[0.38044, 0.580434\] m"),
        ({0: 0.38}, "setpoint of sp0_leg0 0.380000 m is outside"),
        (
            {9: 0.4803},
            r"setpoint of sp1_leg3 moves 0.5000 mm in 10.00 ms \(0.05 m/s\), "
            r"above velocity_max 0.025",
        ),
    ],
)
def test_bad_setpoints_are_refused_with_the_leg(change, reason):
    previous = np.full(24, 0.4798)
    setpoints = previous.copy()
    for k, v in change.items():
        setpoints[k] = v
    assert re.search(reason, setpoint_violation(setpoints, previous, 0.01, CFG))


def test_brake_decelerates_at_the_limit_to_rest():
    p, v = np.full(24, 0.48), np.linspace(-0.025, 0.025, 24)
    dt, steps = 0.01, 0
    start = p.copy()
    while np.any(v) and steps < 1000:
        p2, v2 = brake(p, v, dt, CFG.acceleration_max)
        assert np.all(np.abs(v2) <= np.abs(v)) and np.all(
            np.abs(v - v2) <= CFG.acceleration_max * dt + 1e-15
        )
        assert setpoint_violation(p2, p, dt, CFG) is None
        p, v = p2, v2
        steps += 1
    a = CFG.acceleration_max
    assert (
        round(0.025 / (a * dt)) <= steps <= round(0.025 / (a * dt)) + 1
    )  # 0.025 / a s, plus a crumb
    v0 = np.linspace(-0.025, 0.025, 24)
    np.testing.assert_allclose(
        p - start, np.sign(v0) * v0**2 / (2 * a), atol=a * dt**2 / 2
    )  # last step


def test_a_brake_step_after_a_frozen_loop_travels_at_most_the_stopping_distance():
    """A 2 s freeze while moving at velocity_max: one step of the old ramp (0.5 v dt) went 25 mm.
    The exact ramp goes v^2 / (2 a) = 3.125 mm however long the gap, and the control loop
    caps the step's interval at step_interval_max, which the guard enforces."""
    p, v = np.full(24, 0.48), np.full(24, CFG.velocity_max)
    stop_distance = CFG.velocity_max**2 / (2 * CFG.acceleration_max)
    p2, v2 = brake(p, v, 2.0, CFG.acceleration_max)
    np.testing.assert_allclose(p2 - p, stop_distance, rtol=1e-12)
    assert not np.any(v2)
    capped = CFG.step_interval_max
    p3, _ = brake(p, v, capped, CFG.acceleration_max)
    assert setpoint_violation(p3, p, 2.0, CFG) is None
    assert np.all(p3 - p <= CFG.velocity_max * capped)
    # the guard: a step sized by the whole 2 s gap is a jump, refused
    assert re.search("above velocity_max", setpoint_violation(p2, p, 2.0, CFG))
