"""``python -m assembler_ros.bench.relay``: the state node's latency floor for ``bench.ros_stack``.

A node named ``state`` with the state node's two interfaces the benchmark times (sub
``joint_states``, pub ``~/plates``, STATE_QOS, single-threaded) that answers every JointState
with the rest stack's plates stamped alike: the same rclpy and DDS path and message
conversion, no forward kinematics, statics or diagnostics. Its latency is what the state node
could reach on this machine if its own work took no time.
"""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from sensor_msgs.msg import JointState

from assembler_ros.core.chain import compose
from assembler_ros.core.config import load_config
from assembler_ros.nodes.common import STATE_QOS, run_node
from assembler_ros.nodes.conversions import plates_to_pose_array


class RelayNode(Node):
    """JointState in, the rest plates out with its stamp; keyword arguments go to rclpy's Node."""

    def __init__(self, **node_kwargs):
        super().__init__("state", **node_kwargs)
        self._plates = compose(np.array([sp.T_bottom_top_rest for sp in load_config().sps]))
        self._pub = self.create_publisher(PoseArray, "~/plates", STATE_QOS)
        self.create_subscription(JointState, "joint_states", self._on_joint_state, STATE_QOS)

    def _on_joint_state(self, msg: JointState) -> None:
        self._pub.publish(plates_to_pose_array(self._plates, msg.header.stamp))


def main(args: list[str] | None = None) -> int:
    return run_node(RelayNode, "relay", args, threads=1)


if __name__ == "__main__":
    raise SystemExit(main())
