"""End to end: the simulated stack as separate processes over DDS (launch.stack("sim")).

The planner, the state node and the leg driver (with its simulator process on the ipc bus)
run as the launch scripts start them; this test talks to them only through topics and services
(assembler_ros.client), inside the private network namespace of scripts/test.sh.
"""

from __future__ import annotations

import dataclasses
import math
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.srv import GetPlan
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory

from assembler_ros import launch
from assembler_ros.client import StackClient, StackError, pose_stamped
from assembler_ros.core.config import load_config
from assembler_ros.core.transforms import rotation_angle
from assembler_ros.nodes.common import STATE_QOS
from assembler_ros.nodes.conversions import linear_leg_move, pose_array_to_plates

pytestmark = [pytest.mark.ros, pytest.mark.slow]

GOAL = np.array([0.06, -0.04, 1.98, 0.12, -0.08, 0.05])  # a few seconds from rest (m, rad)
READY = 90.0  # s for three processes to come up on a loaded 2-core CI machine
POSITION_TOL = 1e-3  # m, final plates vs planned
ANGLE_TOL = math.radians(0.1)  # rad
NOISE_STD = 0.2  # N, the simulator's default load-cell noise (SimConfig.force_noise_std)
FORCE_TOL = 6 * NOISE_STD  # N: a load cell vs the planned / modelled force, noise only
SETTLE = 0.5  # s after the motion for the final pose to reach the state node


@dataclasses.dataclass
class Stack:
    launch: launch.Launch
    client: StackClient
    log: Path

    def tail(self) -> str:
        return "\n".join(self.log.read_text().splitlines()[-40:])


def _specs(**planner):
    specs = launch.stack("sim", launch.packaged_config_dir())
    extra = tuple((k, str(v)) for k, v in planner.items())
    return [
        dataclasses.replace(s, overrides=s.overrides + extra) if s.name == "planner" else s
        for s in specs
    ]


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    log = tmp_path_factory.mktemp("e2e") / "nodes.log"
    with log.open("w") as out:
        running = launch.Launch(_specs(method="trust"), out=out).start()
        client = None
        try:
            client = StackClient("e2e_client")
            client.wait_ready(READY)
            yield Stack(running, client, log)
        finally:
            if client is not None:
                client.close()
            running.stop()


def _wait_goal_end(client: StackClient, timeout: float) -> int:
    """The terminal GoalStatus code of the newest goal (4 succeeded, 5 canceled, 6 aborted)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        status = client.driver_status.msg
        if status and status.status_list and status.status_list[-1].status in (4, 5, 6):
            return status.status_list[-1].status
        time.sleep(0.05)
    raise AssertionError(f"the motion did not end within {timeout:g} s")


def _execute(stack: Stack, goal: np.ndarray):
    client = stack.client
    client.enable(True)
    plan, trajectory = client.plan_trajectory(goal)
    client.send_trajectory(trajectory)
    client.execute()
    return plan, trajectory


def _duration(trajectory) -> float:
    t = trajectory.points[-1].time_from_start
    return t.sec + 1e-9 * t.nanosec


def _move(stack: Stack, goal: np.ndarray):
    """Execute a plan to ``goal`` and wait for its end; its trajectory. A staleness stop (the
    driver's process stalled past the 30 ms check on a loaded 2-vCPU machine, which stops it
    as it must) is warned about and the motion re-planned once from the measured pose, as an
    operator would; any other end fails the test."""
    for attempt in (1, 2):
        _, trajectory = _execute(stack, goal)
        end = _wait_goal_end(stack.client, 1.1 * _duration(trajectory) + 10.0)
        if end == 4:
            return trajectory
        stale, reason = _stopped_by_staleness(stack)
        if attempt == 2 or not stale:
            raise AssertionError(f"the motion ended with status {end}: {reason}\n{stack.tail()}")
        warnings.warn(
            f"safety stop during the motion, re-planned from the measured pose: {reason}",
            stacklevel=2,
        )
        time.sleep(SETTLE)


def _stopped_by_staleness(stack: Stack) -> tuple[bool, str]:
    """(whether the driver's last safety stop was a staleness stop, its report)."""
    why = stack.client.diagnostic("leg_driver: safety").msg
    reason = why.message if why else "no report"
    return "old (limit" in reason, reason


def _leg_move(stack: Stack, trajectory: JointTrajectory) -> JointTrajectory:
    """A move made without the planner: the measured lengths to ``trajectory``'s start, a
    straight line in leg space at half velocity_max."""
    js = stack.client.joint_states.msg
    measured = dict(zip(js.name, js.position))
    start = [measured[n] for n in trajectory.joint_names]
    return linear_leg_move(
        trajectory.joint_names,
        start,
        trajectory.points[0].positions,
        0.5 * load_config().velocity_max,
    )


def test_plan_trajectory_then_execute_ends_at_the_planned_plates_with_the_planned_forces(stack):
    client = stack.client
    forces = []  # the state node's load cells vs model at the measured pose, during the motion

    def on_diagnostics(msg: DiagnosticArray):
        forces.extend(
            float(next(kv.value for kv in s.values if kv.key == "max_difference_N"))
            for s in msg.status
            if s.name == "state: leg forces"
        )

    sub = client.node.create_subscription(
        DiagnosticArray, "/diagnostics", on_diagnostics, STATE_QOS
    )
    trajectory = _move(stack, GOAL)
    client.node.destroy_subscription(sub)
    time.sleep(SETTLE)
    planned = pose_array_to_plates(client.planned_plates.msg, 4, "planned")
    measured = pose_array_to_plates(
        client.plates.wait(time.monotonic() - SETTLE, 5.0, "state/plates"), 4, "state"
    )
    dp = np.linalg.norm(measured[:, :3, 3] - planned[:, :3, 3], axis=1).max()
    da = max(rotation_angle(a[:3, :3].T @ b[:3, :3]) for a, b in zip(measured, planned))
    assert dp <= POSITION_TOL and da <= ANGLE_TOL, (dp, math.degrees(da))
    efforts = np.array(
        client.joint_states.wait(time.monotonic() - SETTLE, 5.0, "joint_states").effort
    )
    np.testing.assert_allclose(efforts, trajectory.points[-1].effort, atol=FORCE_TOL)
    assert forces and max(forces) <= FORCE_TOL, forces


def test_latched_plan_reaches_a_subscriber_that_joins_late(stack):
    planned = stack.client.planned_trajectory.wait(-math.inf, 1.0, "the first plan")
    with StackClient("late_joiner") as late:
        trajectory = late.planned_trajectory.wait(
            -math.inf, 10.0, "/planner/joint_trajectory (latched)"
        )
        plates = late.planned_plates.wait(-math.inf, 10.0, "/planner/plates (latched)")
    assert len(trajectory.points) == len(planned.points) and len(trajectory.joint_names) == 24
    assert trajectory.points[-1].positions == planned.points[-1].positions
    assert len(plates.poses) == 5


def _spoiled(edit) -> GetPlan.Request:
    goal = pose_stamped(GOAL)
    edit(goal)
    return GetPlan.Request(goal=goal)


def _scale_quaternion(msg: PoseStamped, s: float) -> None:
    q = msg.pose.orientation
    q.x, q.y, q.z, q.w = (s * v for v in (q.x, q.y, q.z, q.w))


MALFORMED = {
    "nan_goal": (
        "plan_pose",
        lambda: _spoiled(lambda m: setattr(m.pose.position, "x", math.nan)),
        "not finite",
    ),
    "non_unit_quaternion": (
        "plan_pose",
        lambda: _spoiled(lambda m: _scale_quaternion(m, 1.05)),
        "not 1 within",
    ),
    "wrong_frame": (
        "plan_pose",
        lambda: _spoiled(lambda m: setattr(m, "header", Header(frame_id="map"))),
        "frame_id is 'map'",
    ),
    "unreachable": (
        "plan_pose",
        lambda: GetPlan.Request(goal=pose_stamped(np.array([3.0, 0, 4.0, 0, 0, 0]))),
        "infeasible",
    ),
    "unreachable_trajectory": (
        "plan_trajectory",
        lambda: GetPlan.Request(goal=pose_stamped(np.array([3.0, 0, 4.0, 0, 0, 0]))),
        "goal_infeasible",
    ),
}


@pytest.mark.parametrize("case", MALFORMED)
def test_malformed_request_is_rejected_with_its_reason_and_the_nodes_stay_up(stack, case):
    service, make, reason = MALFORMED[case]
    with pytest.raises(StackError, match=reason):
        stack.client.request(service, make(), timeout=60.0)
    assert stack.launch.exited() == {}, stack.tail()
    assert stack.client.plan_pose(GOAL).T_base_ee.shape == (1, 4, 4)


def _client(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "assembler_ros.client", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_the_command_line_client_calls_the_services_and_reads_topics(stack):
    goal = [str(v) for v in GOAL]
    out = _client("plan-pose", "--goal", *goal)
    assert out.returncode == 0, out.stderr
    assert (
        "optimal: max |force|" in out.stdout
        and "end effector (x y z m, rx ry rz rad):" in out.stdout
    )
    echo = _client("echo", "state/end_effector", "--count", "2")
    assert echo.returncode == 0 and echo.stdout.count("geometry_msgs.msg.PoseStamped(") == 2, (
        echo.stderr
    )
    bad = _client("plan-pose", "--goal", "3", "0", "4", "0", "0", "0")
    assert bad.returncode == 1 and bad.stderr.startswith(
        "assembler_client: error: plan_pose failed: "
    )
    nan = _client("plan-pose", "--goal", "nan", "0", "2", "0", "0", "0")
    assert nan.returncode == 1 and "need 6 finite numbers" in nan.stderr


def test_killing_the_planner_mid_execution_leaves_the_driver_finishing_safely(stack):
    # last test on the module stack: it leaves the planner dead
    client = stack.client
    plan, trajectory = _execute(stack, np.array([-0.05, 0.05, 1.99, -0.1, 0.1, 0.0]))
    time.sleep(min(1.0, _duration(trajectory) / 3))
    stack.launch.processes["planner"].send_signal(signal.SIGKILL)
    end = _wait_goal_end(client, 1.1 * _duration(trajectory) + 10.0)
    stale, reason = _stopped_by_staleness(stack)
    if end != 4 and stale:
        # a staleness stop (see _move), not the planner's death: the legs go back to the
        # planned start without a planner and the same planned trajectory runs again, planner dead
        warnings.warn(
            f"safety stop during the motion, run again from its start: {reason}", stacklevel=1
        )
        client.enable(True)
        for again in (_leg_move(stack, trajectory), trajectory):
            client.send_trajectory(again)
            client.execute()
            if (end := _wait_goal_end(client, 1.1 * _duration(again) + 10.0)) != 4:
                break
    assert end == 4, f"{_stopped_by_staleness(stack)[1]}\n{stack.tail()}"
    seen = client.joint_states.count
    time.sleep(0.5)
    assert client.joint_states.count > seen, "the driver stopped publishing"
    assert set(stack.launch.exited()) == {"planner"}, stack.tail()
