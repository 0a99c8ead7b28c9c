"""assembler_ros.client without a stack: bounded waits that fail with the reason, and the
command line's argument errors (the calls against a running stack are in test_e2e.py)."""

import math
import threading
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped

from assembler_ros import client as C
from assembler_ros.core.transforms import taa_to_transform
from assembler_ros.nodes.conversions import pose_stamped_to_transform

pytestmark = pytest.mark.ros
POSE_TOL = 1e-12  # m and rotation-matrix entries: TAA -> PoseStamped -> transform round trip


def test_latest_waits_for_a_newer_message_and_times_out_naming_it():
    latest = C._Latest()
    with pytest.raises(C.StackError, match=r"no /state/plates within 0.05 s"):
        latest.wait(-math.inf, 0.05, "/state/plates")
    before = time.monotonic()
    threading.Timer(0.05, latest, args=("msg",)).start()
    assert latest.wait(before, 2.0, "the message") == "msg"
    with pytest.raises(C.StackError):
        latest.wait(latest.stamp, 0.05, "a newer one")  # the one it has is not newer


def test_pose_stamped_round_trip_and_empty_start():
    taa = np.array([0.2104, -1.1687, 0.4985, math.pi, 0.0, 0.0])
    T = pose_stamped_to_transform(C.pose_stamped(taa), "goal")
    np.testing.assert_allclose(T, taa_to_transform(taa), atol=POSE_TOL)
    assert C.pose_stamped(None) == PoseStamped()  # frame_id "" = the measured pose


def test_no_stack_is_a_clear_error():
    with C.StackClient("lonely_client") as client:
        with pytest.raises(
            C.StackError, match=r"service /planner/plan_pose not available within 0.5 s"
        ):
            client.wait_ready(0.5)


def test_command_line_errors(capsys):
    assert C.main(["--timeout", "0.5", "execute"]) == 1
    assert (
        "assembler_client: error: service /planner/plan_pose not available"
        in capsys.readouterr().err
    )
    with pytest.raises(SystemExit) as e:
        C.main(["plan-pose", "--goal", "1", "2"])
    assert e.value.code == 2
