"""Trajectory validation and interpolation (assembler_ros.driver.trajectory)."""

import numpy as np
import pytest

from assembler_ros.can.legs import LEG_NAMES
from assembler_ros.driver.config import DriverConfig
from assembler_ros.driver.trajectory import Plan, TrajectoryError, TrajectoryPoint, validate

CFG = DriverConfig()
MID = np.full(24, 0.48)


def pts(*rows):
    """Points from (t, positions[, velocities[, accelerations]]) rows."""
    return [TrajectoryPoint(r[0], *[list(a) for a in r[1:]]) for r in rows]


def test_joint_order_is_mapped_to_flat_legs():
    names = list(reversed(LEG_NAMES))
    goal = np.arange(24) * 1e-3 + 0.47
    traj = validate(names, pts((0.0, MID), (2.0, goal[::-1])), CFG)
    np.testing.assert_allclose(traj.positions[-1], goal)
    assert traj.velocities is None and traj.duration == 2.0


@pytest.mark.parametrize(
    "names, points, reason",
    [
        (LEG_NAMES[:23], pts((1.0, MID[:23])), "joint_names lacks 1 of the 24 legs: sp3_leg5"),
        (list(LEG_NAMES[:23]) + ["sp0_leg0"], pts((1.0, MID)), "joint 'sp0_leg0' appears twice"),
        (list(LEG_NAMES[:23]) + ["elbow"], pts((1.0, MID)), "unknown joint 'elbow'"),
        (LEG_NAMES, [], "no points"),
        (
            LEG_NAMES,
            pts((0.0, MID), (0.0, MID)),
            r"point 1: time_from_start 0.0 s does not increase strictly",
        ),
        (
            LEG_NAMES,
            pts((1.0, MID), (0.5, MID)),
            "point 1: time_from_start 0.5 s does not increase",
        ),
        (LEG_NAMES, pts((-1.0, MID), (1.0, MID)), "point 0: time_from_start -1.0 s is negative"),
        (LEG_NAMES, pts((0.0, MID)), "needs a duration"),
        (LEG_NAMES, pts((float("nan"), MID)), "time_from_start is not finite"),
        (LEG_NAMES, pts((1.0, MID[:20])), "point 0: positions 20 values, expected 24"),
        (LEG_NAMES, [TrajectoryPoint(1.0, [])], "positions missing"),
        (
            LEG_NAMES,
            pts((1.0, np.where(np.arange(24) == 5, np.nan, 0.48))),
            "point 0: positions of sp0_leg5 is nan",
        ),
        (
            LEG_NAMES,
            pts((1.0, np.where(np.arange(24) == 7, 0.7, 0.48))),
            r"point 0: position of sp1_leg1 0.700000 m is outside \[0.38044, 0.580434\] m",
        ),
        (LEG_NAMES, pts((0.5, MID, np.zeros(24)), (1.0, MID)), "point 1: velocities missing"),
        (
            LEG_NAMES,
            pts((1.0, MID, np.full(24, 0.1))),
            "velocity of sp0_leg0 0.1 m/s exceeds velocity_max 0.025",
        ),
        (
            LEG_NAMES,
            pts((0.5, MID, np.full(24, 0.01)), (1.0, MID, np.full(24, 0.01))),
            "must end at rest",
        ),
        (LEG_NAMES, pts((1.0, MID, (), np.zeros(24))), "accelerations without velocities"),
        (
            LEG_NAMES,
            pts((0.0, MID), (0.1, MID + 0.01)),
            r"interpolated at t = 0.000 s: sp0_leg0 moves at 0.1 m/s, above velocity_max",
        ),
    ],
)
def test_malformed_trajectories_are_rejected_with_the_reason(names, points, reason):
    with pytest.raises(TrajectoryError, match=reason):
        validate(names, points, CFG)


def test_linear_cubic_and_quintic_pass_through_their_points():
    goal = MID + 0.01
    for rows, speed_at_mid in [
        (pts((0.0, MID), (1.0, goal)), 0.01),
        (pts((0.0, MID, np.zeros(24)), (1.0, goal, np.zeros(24))), 0.015),
        (
            pts((0.0, MID, np.zeros(24), np.zeros(24)), (1.0, goal, np.zeros(24), np.zeros(24))),
            0.01875,
        ),
    ]:
        plan = Plan(validate(LEG_NAMES, rows, CFG), MID)
        np.testing.assert_allclose(plan.sample(0.0)[0], MID)
        np.testing.assert_allclose(plan.sample(1.0)[0], goal)
        np.testing.assert_allclose(plan.sample(5.0)[0], goal)  # holds the end
        np.testing.assert_allclose(
            plan.sample(0.5)[1], speed_at_mid
        )  # 1, 1.5 and 1.875 x the mean speed
        positions, velocities = plan.sample(np.array([0.25, 0.75]))
        assert positions.shape == velocities.shape == (2, 24)


def test_execution_starts_from_the_held_setpoint():
    goal = MID + 0.01
    traj = validate(LEG_NAMES, pts((0.0, MID), (1.0, goal)), CFG)
    held = MID + 0.0005  # within start tolerance: the first segment absorbs the difference
    plan = Plan(traj, held)
    np.testing.assert_allclose(plan.sample(0.0)[0], held)
    np.testing.assert_allclose(plan.sample(1.0)[0], goal)
    late = validate(LEG_NAMES, pts((0.5, MID), (1.5, goal)), CFG)
    np.testing.assert_allclose(
        Plan(late, held).sample(0.5)[0], MID
    )  # a first point at t > 0 is reached
    with pytest.raises(TrajectoryError, match="point 0 at t = 0 is moving"):
        validate(LEG_NAMES, pts((0.0, MID, np.full(24, 0.01)), (1.0, goal, np.zeros(24))), CFG)


def test_curve_between_points_is_checked_against_limits():
    # at rest at both points, under the limit on average, but a cubic peaks at 1.5 x the mean speed
    fast = pts((0.0, MID, np.zeros(24)), (1.0, MID + 0.02, np.zeros(24)))
    with pytest.raises(
        TrajectoryError,
        match=r"interpolated at t = 0.500 s: sp0_leg0 moves at 0.03 m/s, "
        r"above velocity_max 0.025 m/s",
    ):
        validate(LEG_NAMES, fast, CFG)
    validate(LEG_NAMES, pts((0.0, MID), (1.0, MID + 0.02)), CFG)  # linear: 0.02 m/s throughout
    # every point inside the limits, but the cubic rises past the top after the middle point
    over = pts(
        (0.0, np.full(24, 0.57), np.zeros(24)),
        (0.5, np.full(24, 0.58), np.full(24, 0.02)),
        (1.0, np.full(24, 0.575), np.zeros(24)),
    )
    with pytest.raises(
        TrajectoryError,
        match=r"interpolated at t = 0\.\d+ s: position of sp0_leg0 0\.58\d+ m "
        r"is outside",
    ):
        validate(LEG_NAMES, over, CFG)


def test_a_length_the_wire_rounds_onto_a_limit_is_at_the_limit():
    # a pose planned on L_max (OPT's bound, 1e-10 m over) and measured back from the wire's um
    on_limit = np.where(np.arange(24) == 3, CFG.length_max + 1e-7, 0.48)
    validate(LEG_NAMES, pts((0.0, on_limit), (1.0, on_limit)), CFG)
    beyond = np.where(np.arange(24) == 3, CFG.length_max + 1e-6, 0.48)
    with pytest.raises(TrajectoryError, match="position of sp0_leg3 0.580435 m is outside"):
        validate(LEG_NAMES, pts((0.0, beyond), (1.0, beyond)), CFG)


@pytest.mark.parametrize(
    "points, reason",
    [
        (
            pts((0.0, MID), (float(2**31 - 1), MID)),
            r"the last point is at 2\.14748e\+09 s, beyond "
            r"trajectory_duration_max 600 s",
        ),
        (
            [
                TrajectoryPoint(1e-3 * (k + 1), list(MID))
                for k in range(CFG.trajectory_points_max + 1)
            ],
            "2001 points, more than trajectory_points_max 2000",
        ),
    ],
)
def test_oversized_trajectories_are_rejected_before_any_allocation(points, reason, monkeypatch):
    # the curve is never built: sized by the duration, it could not be (2^31 s: 8.6e11 samples)
    monkeypatch.setattr(Plan, "__init__", lambda *a: pytest.fail("the curve was built"))
    with pytest.raises(TrajectoryError, match=reason):
        validate(LEG_NAMES, points, CFG)


def test_the_longest_accepted_trajectory_is_checked_in_chunks():
    """At trajectory_duration_max the sample grid is 240,000 samples: evaluated CHECK_CHUNK at a
    time."""
    from assembler_ros.driver import trajectory

    calls = []
    sample = Plan.sample

    def counting(self, t):
        calls.append(np.size(t))
        return sample(self, t)

    end = CFG.trajectory_duration_max
    rows = pts((0.0, MID), (end / 2, MID + 0.002), (end, MID))
    with pytest.MonkeyPatch.context() as m:
        m.setattr(Plan, "sample", counting)
        validate(LEG_NAMES, rows, CFG)
    assert max(calls) <= trajectory.CHECK_CHUNK
    assert sum(calls) >= end / CFG.period * trajectory.SAMPLES_PER_CYCLE
