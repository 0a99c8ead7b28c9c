"""The state node's load cells on the simulated robot (simulator process, leg_driver and
state node in process; private network namespace): calibration against random simulated
offsets, each injected load-cell fault flagged and classified, no flag during a normal
motion, and a push on the end effector during a motion stopping it.

The times printed (injection -> diagnostics, push -> stop request -> goal ended) are the
figures; the asserts are the functional bounds (1 s for a flagged load cell, 0.2 s for a
stop), wide of them.
"""

import math
import time

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from diagnostic_msgs.msg import DiagnosticStatus
from state_stack import SimStack, single_threaded_harness

from assembler_ros.core.kinematics import chain_leg_lengths
from assembler_ros.sim.simulator import SimConfig

pytestmark = [pytest.mark.ros, pytest.mark.slow]

NOISE = 0.2  # N, the simulator's load-cell noise (SimConfig.force_noise_std)
OFFSET_MAX = 20.0  # N, the largest simulated offset
SAMPLES = 100  # readings per calibration (the default)
REST = 50  # residual messages averaged at rest after the calibration
# N: the mean residual of a leg at rest after calibrating, 5 standard errors (its REST readings
# and the SAMPLES behind the offset)
MEAN_TOL = 5 * NOISE * math.sqrt(1 / REST + 1 / SAMPLES)
FLAG_LIMIT = 1.0  # s from a 10 N offset step to the diagnostics naming it (functional bound)
STOP_LIMIT = 0.2  # s from a 30 N push during a motion to the stop request (functional bound)
CALIBRATION_WAIT = 10.0  # s for 100 readings at 50 Hz on a loaded machine


@pytest.fixture(scope="module")
def harness():
    yield from single_threaded_harness()


@pytest.fixture(scope="module")
def offsets():
    return np.random.default_rng(11).uniform(-OFFSET_MAX, OFFSET_MAX, 24)


@pytest.fixture(scope="module")
def stack(harness, config, offsets):
    yield from SimStack.running(harness, config, SimConfig(force_offsets=offsets, seed=3))


def test_uncalibrated_offsets_are_flagged_then_calibration_brings_residuals_to_the_noise(
    stack, offsets
):
    _, report = stack.wait_report(
        "state: load cells",
        lambda s: s.level != DiagnosticStatus.OK,
        5.0,
        "the offsets flagged",
    )
    assert "offset" in report.message
    done = stack.calibrate(CALIBRATION_WAIT)
    assert done.level == DiagnosticStatus.OK
    estimated = stack.state.calibration.offsets
    assert np.max(np.abs(estimated - offsets)) < 5 * NOISE / math.sqrt(SAMPLES) + 1e-3
    residuals = stack.residuals_at_rest(REST)
    mean = residuals.mean(axis=0)
    print(
        f"\nafter calibration, at rest: max |mean residual| {np.max(np.abs(mean)):.3f} N over "
        f"{REST} readings, max |residual| {np.max(np.abs(residuals)):.3f} N "
        f"(noise {NOISE} N, offsets up to {np.max(np.abs(offsets)):.1f} N)"
    )
    assert np.all(np.abs(mean) < 3 * NOISE)  # within 3 sigma of the noise, every leg
    assert np.all(np.abs(mean) < MEAN_TOL)
    assert np.all(np.abs(residuals.std(axis=0, ddof=1) / NOISE - 1) < 0.5)
    stack.wait_report(
        "state: load cells", lambda s: s.level == DiagnosticStatus.OK, 5.0, "load cells OK"
    )


def _flagged(leg_name, kind):
    return lambda s: s.level != DiagnosticStatus.OK and f"{leg_name}: {kind}" in s.message


def _inject_and_time(stack, inject, leg_name, kind, timeout):
    seen = len(stack.diagnostics.messages)
    t0 = time.monotonic()
    inject()
    arrived, report = stack.wait_report(
        "state: load cells", _flagged(leg_name, kind), timeout, f"{leg_name} {kind}", seen
    )
    return arrived - t0, report


def _cleared(stack):
    stack.wait_report(
        "state: load cells", lambda s: s.level == DiagnosticStatus.OK, 5.0, "load cells OK again"
    )


def test_a_10_n_offset_step_is_flagged_naming_the_leg_within_a_second(stack):
    latency, report = _inject_and_time(
        stack, lambda: stack.sim.spike_load_cell([9], 10.0), "sp1_leg3", "offset", 3.0
    )
    print(f"\n10 N offset step on sp1_leg3 -> diagnostics naming it: {latency:.3f} s")
    assert latency < FLAG_LIMIT
    assert (
        report.message.startswith("sp1_leg3: offset +") and "(threshold 1.2 N)" in report.message
    )
    stack.sim.spike_load_cell([9], 0.0)
    _cleared(stack)


def test_a_frozen_cell_is_stuck_and_a_dead_one_dead(stack):
    latency, report = _inject_and_time(
        stack, lambda: stack.sim.freeze_load_cells([2]), "sp0_leg2", "stuck", 4.0
    )
    print(f"\nfrozen sp0_leg2 -> 'stuck': {latency:.3f} s (stuck_time 1.0 s)")
    assert "sp0_leg2: stuck at " in report.message
    stack.sim.freeze_load_cells([2], False)
    _cleared(stack)
    latency, report = _inject_and_time(
        stack, lambda: stack.sim.kill_load_cells([7]), "sp1_leg1", "dead", 3.0
    )
    print(f"dead sp1_leg1 -> 'dead': {latency:.3f} s")
    assert "sp1_leg1: dead (reads 0.000 N, model 76." in report.message
    assert report.level == DiagnosticStatus.ERROR
    stack.sim.kill_load_cells([7], False)
    _cleared(stack)


def test_a_drifting_cell_is_drifting(stack):
    latency, report = _inject_and_time(
        stack, lambda: stack.sim.drift_load_cells([17], 2.0), "sp2_leg5", "drifting", 5.0
    )
    print(f"\n2 N/s drift on sp2_leg5 -> 'drifting': {latency:.3f} s")
    stack.sim.drift_load_cells([17], 0.0)
    _cleared(stack)


def test_a_normal_motion_raises_no_flag_and_no_stop(stack, config, random_valid_stack):
    stack.enable()
    goal = chain_leg_lengths(config, random_valid_stack(np.random.default_rng(12))).ravel()
    seen, stops = len(stack.diagnostics.messages), len(stack.stops.messages)
    stack.move(goal)
    stack.move(chain_leg_lengths(config, config.rest_plates()).ravel())
    for array in stack.diagnostics.messages[seen:]:
        for s in array.status:
            if s.name in ("state: load cells", "state: contact"):
                assert s.level == DiagnosticStatus.OK, s.message
    assert len(stack.stops.messages) == stops


def test_a_push_on_the_end_effector_during_a_motion_stops_it(stack, config, random_valid_stack):
    stack.enable()
    time.sleep(0.5)  # held still: the contact reference
    goal = chain_leg_lengths(config, random_valid_stack(np.random.default_rng(13))).ravel()
    duration = stack.start_motion(goal)
    stack.status.wait_for(
        lambda m: m.status_list and m.status_list[-1].status == GoalStatus.STATUS_EXECUTING,
        2.0,
        "executing",
    )
    time.sleep(min(1.0, 0.3 * duration))
    seen = len(stack.stops.messages)
    t0 = time.monotonic()
    stack.sim.apply_external_force(4, (0.0, 0.0, -30.0))
    try:
        stop = stack.stops.wait_for(lambda m: True, 2.0, "a stop request", seen)
        requested = time.monotonic() - t0
        end = stack.wait_goal_end(3.0)
        ended = time.monotonic() - t0
    finally:
        stack.sim.apply_external_force(4, (0.0, 0.0, 0.0))
    print(
        f"\n30 N push on the end effector during a motion -> stop request {requested:.3f} s, "
        f"goal ended ({end}) {ended:.3f} s: {stop.data}"
    )
    assert stop.data.startswith("contact: external force ") and "on the end effector" in stop.data
    assert requested < STOP_LIMIT
    assert end in (GoalStatus.STATUS_CANCELED, GoalStatus.STATUS_ABORTED)
    _, safety = stack.wait_report(
        "leg_driver: safety", lambda s: "contact: external force" in s.message, 3.0, "the reason"
    )
    print(f"driver: {safety.message}")
