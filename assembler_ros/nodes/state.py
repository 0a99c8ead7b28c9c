"""``state``: measured plate poses from the leg driver's joint states (msg_docs/state.md).

Thin on purpose: JointState -> (N, 6) leg lengths, per-SP forward kinematics
(``core.fk.chain_forward_kinematics``: Newton-Raphson warm-started from the last solution,
the rest pose at first), the model's leg forces at that pose (``core.statics``) against the
load cells. Interfaces (relative names, node ``state``):

- sub ``joint_states`` sensor_msgs/JointState (leg driver): joints ``sp<i>_leg<j>`` in any
  order, position m, effort N (compression positive);
- pub ``~/plates`` geometry_msgs/PoseArray (N + 1 plates, base first), ``~/end_effector``
  geometry_msgs/PoseStamped, both ``base_link`` and stamped with the JointState's stamp;
  ``~/markers`` visualization_msgs/MarkerArray (at most every markers_period);
- pub ``/diagnostics``: forward kinematics (ERROR on a rejected message or an FK failure)
  and the load-cell check (max and RMS of measured - model, OK / WARN / ERROR by
  force_warn / force_error), on every level change and every diagnostics_period.

A message whose pose cannot be computed publishes no pose: the last one is never sent
again as current. Run:
``python -m assembler_ros.nodes.state --ros-args --params-file config/state.yaml``.
"""

from __future__ import annotations

import collections
import dataclasses
import time
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseArray, PoseStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from assembler_ros.core.chain import compose
from assembler_ros.core.config import AssemblerConfig, ConfigError
from assembler_ros.core.fk import chain_forward_kinematics
from assembler_ros.core.joints import joint_names
from assembler_ros.core.parameters import Param, Table, number
from assembler_ros.core.statics import leg_forces
from assembler_ros.nodes.common import (
    STATE_QOS,
    Throttle,
    diagnostic_array,
    diagnostic_status,
    run_node,
)
from assembler_ros.nodes.conversions import (
    joint_order,
    joint_values,
    markers_msg,
    plates_to_pose_array,
    pose_stamped,
)
from assembler_ros.nodes.parameters import ParameterNode, ValidatedParameters

_POSITIVE = number("must be a finite number > 0", above=0)
#: The node's own parameters (ValidatedParameters declares assembler_config and payload.* first).
PARAMETERS = Table(
    Param(
        "force_warn",
        "double",
        25.0,
        "N",
        "max |measured - model| above this is WARN; below force_error",
        _POSITIVE,
    ),
    Param("force_error", "double", 75.0, "N", "and above this ERROR", _POSITIVE),
    Param(
        "diagnostics_period",
        "double",
        1.0,
        "s",
        "between /diagnostics reports when no level changes",
        _POSITIVE,
    ),
    Param(
        "markers_period",
        "double",
        0.1,
        "s",
        "at least this between marker publications",
        _POSITIVE,
    ),
)

MEASURED_RGBA = (0.7, 0.7, 0.7, 0.9)  # measured plates: grey
FK_WINDOW = 100  # messages the reported FK time statistics cover


@dataclasses.dataclass(frozen=True)
class StateSettings:
    """config: the robot with the payload parameters applied (the model forces); N and s."""

    config: AssemblerConfig
    force_warn: float
    force_error: float
    diagnostics_period: float
    markers_period: float


def state_settings(values: dict[str, Any], config: AssemblerConfig) -> StateSettings:
    """Settings from parameter values; ConfigError naming the first bad parameter."""
    PARAMETERS.check(values)
    if not values["force_warn"] < values["force_error"]:
        raise ConfigError(
            f"force_warn: must be below force_error ({values['force_error']!r}), "
            f"got {values['force_warn']!r}"
        )
    return StateSettings(
        config,
        force_warn=float(values["force_warn"]),
        force_error=float(values["force_error"]),
        diagnostics_period=float(values["diagnostics_period"]),
        markers_period=float(values["markers_period"]),
    )


def force_check(
    measured: np.ndarray, model: np.ndarray, names: list[str], settings: StateSettings
) -> tuple[bytes, str, dict[str, Any]]:
    """(level, message, values) of measured (load cells) against model leg forces, (M,) N each."""
    diff = measured - model
    worst = int(np.argmax(np.abs(diff)))
    peak, rms = float(abs(diff[worst])), float(np.sqrt(np.mean(diff**2)))
    level = (
        DiagnosticStatus.OK
        if peak <= settings.force_warn
        else DiagnosticStatus.WARN
        if peak <= settings.force_error
        else DiagnosticStatus.ERROR
    )
    message = f"max |measured - model| {peak:.2f} N at {names[worst]}, RMS {rms:.2f} N"
    values = {
        "max_difference_N": f"{peak:.6f}",
        "rms_difference_N": f"{rms:.6f}",
        "worst_joint": names[worst],
        "max_abs_measured_N": f"{np.max(np.abs(measured)):.3f}",
        "max_abs_model_N": f"{np.max(np.abs(model)):.3f}",
        "force_warn_N": settings.force_warn,
        "force_error_N": settings.force_error,
    }
    return level, message, values


def _stamp_text(t: Time) -> str:
    """``sec.nanosec`` of a stamp, for matching a report to its JointState."""
    return f"{t.sec}.{t.nanosec:09d}"


class _NoSolution(ValueError):
    """Forward kinematics found no pose for the measured lengths."""


class StateNode(ParameterNode):
    """The state node; keyword arguments go to rclpy's Node (context, parameter_overrides, ...)."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("state", **node_kwargs)
        self.params: ValidatedParameters[StateSettings] = ValidatedParameters(
            self, PARAMETERS, state_settings
        )
        robot = self.params.robot
        self._names = joint_names(robot.num_sps)
        # FK warm start: the last solution
        self._rel = np.array([sp.T_bottom_top_rest for sp in robot.sps])
        self._fk_times: collections.deque[float] = collections.deque(maxlen=FK_WINDOW)
        self._latencies: collections.deque[float] = collections.deque(maxlen=FK_WINDOW)
        self._counts = {"poses": 0, "rejected": 0, "fk_failures": 0}
        self._fk_name = f"{self.get_name()}: forward kinematics"
        self._forces_name = f"{self.get_name()}: leg forces"
        self._diagnostics = Throttle()  # at once when a level changes
        self._markers = Throttle()
        self._plates_pub = self.create_publisher(PoseArray, "~/plates", STATE_QOS)
        self._ee_pub = self.create_publisher(PoseStamped, "~/end_effector", STATE_QOS)
        self._markers_pub = self.create_publisher(MarkerArray, "~/markers", STATE_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", STATE_QOS)
        # One group: messages are solved in order, each warm-started from the one before.
        self._sub = self.create_subscription(
            JointState,
            "joint_states",
            self._on_joint_state,  # type: ignore[arg-type]  # rclpy also takes (msg, info)
            STATE_QOS,
            callback_group=MutuallyExclusiveCallbackGroup(),
        )
        self.get_logger().info(f"FK of {robot.num_sps} SPs from {self._sub.topic_name}")

    @property
    def latencies(self) -> list[float]:
        """s, JointState received (rmw timestamp) to plates published, up to the last FK_WINDOW."""
        return list(self._latencies)

    def _on_joint_state(
        self, msg: JointState, info: dict[str, int]
    ) -> None:  # info: rclpy's MessageInfo
        settings = self.params.settings
        stamp: Time = msg.header.stamp
        t0 = time.perf_counter()
        try:
            order = joint_order(msg, self._names)
            lengths = joint_values(msg, "position", order, self._names).reshape(-1, 6)
            rel = self._solve(settings.config, lengths)
        except ValueError as e:  # ConversionError, non-positive lengths or no FK solution
            self._counts["fk_failures" if isinstance(e, _NoSolution) else "rejected"] += 1
            self.get_logger().error(
                f"joint_states: {e}; no pose published", throttle_duration_sec=1.0
            )
            self._diagnose(
                diagnostic_status(
                    DiagnosticStatus.ERROR,
                    self._fk_name,
                    f"no pose: {e}",
                    {**self._counts, "joint_state_stamp": _stamp_text(stamp)},
                )
            )
            return
        plates = compose(rel)
        self._fk_times.append(time.perf_counter() - t0)
        self._rel = rel
        self._counts["poses"] += 1
        self._plates_pub.publish(plates_to_pose_array(plates, stamp))
        if received_ns := info["received_timestamp"]:  # 0 where the RMW does not fill it in
            self._latencies.append(1e-9 * (time.time_ns() - received_ns))
        self._ee_pub.publish(pose_stamped(plates[-1], stamp))
        level, message, values, model = self._check_forces(msg, order, settings, plates)
        if self._markers.due(settings.markers_period):
            self._markers_pub.publish(
                markers_msg(settings.config, plates, model, stamp, "measured", MEASURED_RGBA)
            )
        times_ms = 1e3 * np.array(self._fk_times)
        latency_ms = 1e3 * np.array(self._latencies or [np.nan])
        fk = diagnostic_status(
            DiagnosticStatus.OK,
            self._fk_name,
            f"pose of {len(rel)} SPs in {times_ms[-1]:.2f} ms",
            {
                **self._counts,
                "joint_state_stamp": _stamp_text(stamp),
                "fk_ms_last": f"{times_ms[-1]:.3f}",
                "fk_ms_mean": f"{times_ms.mean():.3f}",
                "fk_ms_max": f"{times_ms.max():.3f}",
                "latency_ms_mean": f"{latency_ms.mean():.3f}",
                "latency_ms_max": f"{latency_ms.max():.3f}",
            },
        )
        forces = diagnostic_status(
            level, self._forces_name, message, {**values, "joint_state_stamp": _stamp_text(stamp)}
        )
        self._diagnose(fk, forces)

    def _solve(self, config: AssemblerConfig, lengths: np.ndarray) -> np.ndarray:
        """(N, 4, 4) per-SP poses with these (N, 6) leg lengths, each from its last pose."""
        results = chain_forward_kinematics(config.sps, lengths, self._rel)
        for i, fk in enumerate(results):
            if not fk.ok:
                raise _NoSolution(
                    f"SP {i}: no pose has leg lengths {np.round(lengths[i], 6).tolist()} m "
                    f"(best residual {fk.residual:.3g} m from the last pose)"
                )
        return np.array([fk.T_bottom_top for fk in results])

    def _check_forces(
        self, msg: JointState, order: np.ndarray, settings: StateSettings, plates: np.ndarray
    ) -> tuple[bytes, str, dict[str, Any], np.ndarray]:
        """(level, message, values) of the load-cell check, and the model's (N, 6) forces.

        The forces are NaN when the statics are singular.
        """
        try:
            model = leg_forces(settings.config, plates)
        except np.linalg.LinAlgError:
            return (
                DiagnosticStatus.ERROR,
                "statics singular at the measured pose",
                {},
                np.full((settings.config.num_sps, 6), np.nan),
            )
        try:
            measured = joint_values(msg, "effort", order, self._names)
        except ValueError as e:
            return DiagnosticStatus.ERROR, f"load cells: {e}", {}, model
        return (*force_check(measured, model.ravel(), self._names, settings), model)

    def _diagnose(self, *statuses: DiagnosticStatus) -> None:
        """Publish when a level changed or diagnostics_period has passed."""
        levels = tuple((s.name, s.level) for s in statuses)
        if not self._diagnostics.due(self.params.settings.diagnostics_period, levels):
            return
        self._diag_pub.publish(diagnostic_array(self.get_clock().now().to_msg(), *statuses))


def main(args: list[str] | None = None) -> int:
    # one thread: a single subscription in one group gains nothing from more, and rclpy's
    # multi-threaded executor spins a core in its wait loop at 100 Hz of JointStates
    return run_node(StateNode, "state", args, threads=1)


if __name__ == "__main__":
    raise SystemExit(main())
