"""The leg_driver process: the safe stop runs in ``finally`` on SIGTERM and SIGINT.

rclpy skips on_shutdown callbacks on a signal, so the node's main() brakes to rest and
disables the actuators in ``finally``; the in-process simulator reports what it saw.
"""

import signal
import subprocess
import sys
import uuid

import numpy as np
import pytest
import rclpy
from action_msgs.msg import GoalStatus, GoalStatusArray
from builtin_interfaces.msg import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from assembler_ros.can.legs import LEG_NAMES
from assembler_ros.nodes.common import BackgroundSpinner

pytestmark = [pytest.mark.ros, pytest.mark.slow]


@pytest.fixture
def client(wait_until):
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node(f"shutdown_client_{uuid.uuid4().hex[:8]}", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    spinner = BackgroundSpinner(executor, "shutdown-client").start()
    yield node
    spinner.stop()
    node.destroy_node()
    rclpy.shutdown(context=ctx)


def call(client, wait_until, srv_type, name, request):
    future = client.create_client(srv_type, name).call_async(request)
    wait_until(future.done, 5.0, name)
    return future.result()


@pytest.mark.parametrize(
    "sig, moving", [(signal.SIGTERM, True), (signal.SIGINT, False)], ids=["SIGTERM", "SIGINT"]
)
def test_signal_runs_the_safe_stop_in_finally(client, wait_until, sig, moving):
    ns = f"/shutdown_{uuid.uuid4().hex[:8]}"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "assembler_ros.nodes.leg_driver",
            "--ros-args",
            "-r",
            f"__ns:={ns}",
            "-p",
            "simulate:=true",
            "-p",
            f"channel:={ns}",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        states, status = [], []
        client.create_subscription(JointState, f"{ns}/joint_states", states.append, 10)
        client.create_subscription(
            GoalStatusArray,
            f"{ns}/leg_driver/status",
            status.append,
            QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL),
        )
        enable = client.create_client(SetBool, f"{ns}/leg_driver/enable")
        wait_until(enable.service_is_ready, 20.0, "the leg_driver process")
        wait_until(lambda: states, 5.0, "joint_states")
        response = call(
            client, wait_until, SetBool, f"{ns}/leg_driver/enable", SetBool.Request(data=True)
        )
        assert response.success, response.message
        if moving:
            here = np.array(states[-1].position)
            publisher = client.create_publisher(JointTrajectory, f"{ns}/leg_driver/trajectory", 10)
            wait_until(
                lambda: publisher.get_subscription_count() > 0, 5.0, "the trajectory subscription"
            )
            publisher.publish(
                JointTrajectory(
                    joint_names=list(LEG_NAMES),
                    points=[
                        JointTrajectoryPoint(positions=list(here), time_from_start=Duration()),
                        JointTrajectoryPoint(
                            positions=list(here + 0.02), time_from_start=Duration(sec=2)
                        ),
                    ],
                )
            )
            wait_until(lambda: status and status[-1].status_list, 5.0, "the trajectory accepted")
            assert call(
                client, wait_until, Trigger, f"{ns}/leg_driver/execute", Trigger.Request()
            ).success
            wait_until(
                lambda: status[-1].status_list[-1].status == GoalStatus.STATUS_EXECUTING,
                5.0,
                "executing",
            )
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    before = "executing" if moving else "hold"
    assert (
        f"leg_driver: safe stop from {before}: at rest, actuators disabled (they hold unpowered)"
        in err
    )
