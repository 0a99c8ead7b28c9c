"""``state``: measured plate poses from the leg driver's joint states, and what its own load
cells say (msg_docs/state.md).

Thin on purpose: JointState -> (N, 6) leg lengths, per-SP forward kinematics
(``core.fk.chain_forward_kinematics``: Newton-Raphson warm-started from the last solution,
the rest pose at first), the model's leg forces at that pose (``core.statics``) against the
load cells, and the load-cell cores fed with the residuals. Interfaces (relative names,
node ``state``):

- sub ``joint_states`` sensor_msgs/JointState (leg driver): joints ``sp<i>_leg<j>`` in any
  order, position m, effort N (compression positive);
- pub ``~/plates`` geometry_msgs/PoseArray (N + 1 plates, base first), ``~/end_effector``
  geometry_msgs/PoseStamped, both ``base_link`` and stamped with the JointState's stamp;
  ``~/markers`` visualization_msgs/MarkerArray (at most every markers_period);
- pub ``~/leg_force_residuals`` sensor_msgs/JointState (effort = (reading - offset) -
  model, N) and ``~/end_effector_wrench`` geometry_msgs/WrenchStamped (the external wrench
  the residuals put on the end effector, its own frame), with every pose;
- pub ``/leg_driver/stop_request`` std_msgs/String on a contact (``core.contact``), every
  STOP_REPEAT s while it lasts;
- srv ``~/calibrate_load_cells`` std_srvs/Trigger: per-leg offsets at the held pose
  (``core.calibration``), applied at once and written to calibration_file;
- srv ``~/identify_payload/start``, ``~/identify_payload/finish`` std_srvs/Trigger: the
  payload from the poses held in between (``core.payload_id``); pub ``~/payload_estimate``
  geometry_msgs/InertiaStamped (latched);
- pub ``/diagnostics``: forward kinematics, the leg-force check, the load-cell monitor
  (``core.load_cell_monitor``), contact, calibration and payload, on every level change
  and every diagnostics_period.

A message whose pose cannot be computed publishes no pose: the last one is never sent
again as current. The services answer at once; what they start is reported on
/diagnostics as the joint states arrive. Run:
``python -m assembler_ros.nodes.state --ros-args --params-file config/state.yaml``.
"""

from __future__ import annotations

import collections
import dataclasses
import time
from typing import Any, Callable

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import InertiaStamped, PoseArray, PoseStamped, WrenchStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from assembler_ros.core.calibration import (
    Calibration,
    CalibrationError,
    OffsetCollector,
    load_calibration,
    no_calibration,
    save_calibration,
)
from assembler_ros.core.chain import compose
from assembler_ros.core.config import AssemblerConfig, ConfigError
from assembler_ros.core.contact import ContactDetector, ContactReport, ContactSettings
from assembler_ros.core.fk import chain_forward_kinematics
from assembler_ros.core.joints import joint_names
from assembler_ros.core.load_cell_monitor import (
    LoadCellMonitor,
    LoadCellReport,
    MonitorSettings,
    noise_levels,
)
from assembler_ros.core.parameters import Param, Rule, Table, integer, number
from assembler_ros.core.payload_id import HeldPose, PayloadEstimate, held_poses, identify_payload
from assembler_ros.core.statics import external_wrenches, leg_forces, wrench_in_frame
from assembler_ros.nodes.common import (
    LATCHED_QOS,
    STATE_QOS,
    Throttle,
    diagnostic_array,
    diagnostic_status,
    log_at_level,
    run_node,
)
from assembler_ros.nodes.conversions import (
    ConversionError,
    effort_joint_state,
    inertia_stamped,
    joint_order,
    joint_values,
    markers_msg,
    plates_to_pose_array,
    pose_stamped,
    raw_joint_values,
    wrench_stamped,
)
from assembler_ros.nodes.parameters import ParameterNode, ValidatedParameters

_POSITIVE = number("must be a finite number > 0", above=0)
_NON_NEGATIVE = number("must be a finite number >= 0", low=0)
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
    Param(
        "still_tol",
        "double",
        5e-6,
        "m",
        "the robot is still while no leg length moves more than this from one joint state "
        "to the next; a calibration or a held pose ends where a leg leaves its first length "
        "by more",
        _POSITIVE,
    ),
    Param(
        "calibration_file",
        "string",
        "",
        "-",
        "load-cell offsets file: loaded at start when it exists; every calibration writes "
        'it (a set changes where the next one goes); "" = none',
    ),
    Param(
        "calibration.samples",
        "int",
        100,
        "-",
        "readings a calibration averages",
        integer("must be an integer >= 2", 2),
    ),
    Param(
        "monitor.noise_std",
        "double",
        0.2,
        "N",
        "noise of one load-cell reading, until a calibration measures each leg's",
        _POSITIVE,
    ),
    Param(
        "monitor.threshold_sigma",
        "double",
        6.0,
        "-",
        "a residual over this many noise std disagrees with the model",
        _POSITIVE,
    ),
    Param(
        "monitor.hold_time",
        "double",
        0.3,
        "s",
        "a leg disagreeing for longer than this is flagged WARN",
        _POSITIVE,
    ),
    Param(
        "monitor.error_sigma",
        "double",
        100.0,
        "-",
        "a flagged leg whose residual is over this many noise std is ERROR; above "
        "monitor.threshold_sigma",
        _POSITIVE,
    ),
    Param(
        "monitor.error_time",
        "double",
        5.0,
        "s",
        "a leg flagged for longer than this is ERROR",
        _POSITIVE,
    ),
    Param(
        "monitor.drift_rate",
        "double",
        0.5,
        "N/s",
        "a flagged residual whose slope is steeper than this is drifting",
        _POSITIVE,
    ),
    Param(
        "monitor.drift_window",
        "double",
        2.0,
        "s",
        "the slope is fitted over the flagged run, at most this long",
        _POSITIVE,
    ),
    Param(
        "monitor.stuck_time",
        "double",
        1.0,
        "s",
        "a reading that does not change for this long is stuck",
        _POSITIVE,
    ),
    Param(
        "contact.enabled",
        "bool",
        True,
        "-",
        "stop the leg driver on a contact",
        Rule("must be true or false", lambda v: isinstance(v, bool)),
    ),
    Param(
        "contact.force_threshold",
        "double",
        20.0,
        "N",
        "an end-effector force this far from its reference at rest is a contact",
        _POSITIVE,
    ),
    Param(
        "contact.hold_time",
        "double",
        0.03,
        "s",
        "for this long, counted from the last joint state under the threshold",
        _NON_NEGATIVE,
    ),
    Param(
        "contact.still_time",
        "double",
        0.3,
        "s",
        "the reference is the mean end-effector force over the last this long at rest",
        _POSITIVE,
    ),
    Param(
        "identification.settle",
        "double",
        0.5,
        "s",
        "dropped at the start of each held pose (the motion's ring-down)",
        _NON_NEGATIVE,
    ),
    Param(
        "identification.min_hold",
        "double",
        1.5,
        "s",
        "of readings after the settle for a held pose to count",
        _POSITIVE,
    ),
)

MEASURED_RGBA = (0.7, 0.7, 0.7, 0.9)  # measured plates: grey
FK_WINDOW = 100  # messages the reported FK time statistics cover
STOP_REPEAT = 0.1  # s between stop requests while a contact lasts
STOP_TOPIC = "/leg_driver/stop_request"
EE_FRAME = "end_effector"  # plate N's frame
#: readings kept for the pose being held during an identification (10 min at 50 Hz)
HOLD_SAMPLES_MAX = 30_000


@dataclasses.dataclass(frozen=True)
class StateSettings:
    """config: the robot with the payload parameters applied (the model forces); N and s.
    monitor: the load-cell monitor's settings at the configured noise (the node puts a
    calibration's noise in)."""

    config: AssemblerConfig
    force_warn: float
    force_error: float
    diagnostics_period: float
    markers_period: float
    still_tol: float
    calibration_file: str
    calibration_samples: int
    noise_std: float
    monitor: MonitorSettings
    contact: ContactSettings
    settle: float
    min_hold: float


def state_settings(values: dict[str, Any], config: AssemblerConfig) -> StateSettings:
    """Settings from parameter values; ConfigError naming the first bad parameter."""
    PARAMETERS.check(values)
    for low, high in (
        ("force_warn", "force_error"),
        ("monitor.threshold_sigma", "monitor.error_sigma"),
    ):
        if not values[low] < values[high]:
            raise ConfigError(
                f"{low}: must be below {high} ({values[high]!r}), got {values[low]!r}"
            )
    m = 6 * config.num_sps
    return StateSettings(
        config,
        force_warn=float(values["force_warn"]),
        force_error=float(values["force_error"]),
        diagnostics_period=float(values["diagnostics_period"]),
        markers_period=float(values["markers_period"]),
        still_tol=float(values["still_tol"]),
        calibration_file=values["calibration_file"],
        calibration_samples=int(values["calibration.samples"]),
        noise_std=float(values["monitor.noise_std"]),
        monitor=MonitorSettings(
            noise_std=np.full(m, float(values["monitor.noise_std"])),
            threshold_sigma=float(values["monitor.threshold_sigma"]),
            hold_time=float(values["monitor.hold_time"]),
            error_sigma=float(values["monitor.error_sigma"]),
            error_time=float(values["monitor.error_time"]),
            drift_rate=float(values["monitor.drift_rate"]),
            drift_window=float(values["monitor.drift_window"]),
            stuck_time=float(values["monitor.stuck_time"]),
        ),
        contact=ContactSettings(
            enabled=values["contact.enabled"],
            force_threshold=float(values["contact.force_threshold"]),
            hold_time=float(values["contact.hold_time"]),
            still_time=float(values["contact.still_time"]),
        ),
        settle=float(values["identification.settle"]),
        min_hold=float(values["identification.min_hold"]),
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


#: a core report's status -> its diagnostic level
_LEVEL = {
    "ok": DiagnosticStatus.OK,
    "warn": DiagnosticStatus.WARN,
    "error": DiagnosticStatus.ERROR,
}


def load_cells_status(
    name: str, report: LoadCellReport, names: list[str], stamp: str
) -> DiagnosticStatus:
    """``state: load cells``: the monitor's report; one value per flagged leg, the counts of
    non-finite readings."""
    values: dict[str, Any] = {"joint_state_stamp": stamp}
    values["max_abs_residual_N"] = f"{report.max_abs_residual:.3f}"
    values["nonfinite_readings"] = int(report.nonfinite.sum())
    values.update({f"nonfinite {names[k]}": int(c) for k, c in enumerate(report.nonfinite) if c})
    if report.end_effector is not None:
        values["end_effector_force_N"] = np.round(report.end_effector[3:], 3).tolist()
    values.update({names[f.leg]: f"{f.kind} ({f.level}): {f.text}" for f in report.flags})
    return diagnostic_status(_LEVEL[report.status], name, report.message, values)


def contact_status(name: str, report: ContactReport, stamp: str) -> DiagnosticStatus:
    """``state: contact``: ERROR while a contact lasts, else OK."""
    level = DiagnosticStatus.ERROR if report.status == "contact" else DiagnosticStatus.OK
    values = {
        "joint_state_stamp": stamp,
        "status": report.status,
        "force_N": f"{report.magnitude:.3f}",
        "force_base_N": np.round(report.force, 3).tolist(),
        "over_threshold_s": f"{report.duration:.3f}",
    }
    return diagnostic_status(level, name, report.message, values)


def calibration_status(
    name: str,
    calibration: Calibration,
    names: list[str],
    file: str,
    stamp: str,
    warn: bool = False,
) -> DiagnosticStatus:
    """``state: load-cell calibration``: the offsets in use; WARN after an aborted
    collection or with ``warn`` (a failed write, named in ``calibration.message``)."""
    warn = warn or calibration.status == "aborted"
    level = DiagnosticStatus.WARN if warn else DiagnosticStatus.OK
    values: dict[str, Any] = {
        "joint_state_stamp": stamp,
        "status": calibration.status,
        "file": file,
        "samples": calibration.samples,
        "payload_mass_kg": calibration.payload_mass,
    }
    values.update({f"offset {n}": f"{v:.4f}" for n, v in zip(names, calibration.offsets)})
    values.update({f"noise {n}": f"{v:.4f}" for n, v in zip(names, calibration.noise_std)})
    return diagnostic_status(level, name, calibration.message, values)


def payload_status(name: str, estimate: PayloadEstimate, stamp: str) -> DiagnosticStatus:
    """``state: payload``: the last identification's estimate (WARN when refused)."""
    level = DiagnosticStatus.OK if estimate.ok else DiagnosticStatus.WARN
    values = {
        "joint_state_stamp": stamp,
        "status": estimate.status,
        "mass_kg": f"{estimate.mass:.4f}",
        "mass_std_kg": f"{estimate.mass_std:.4f}",
        "com_m": np.round(estimate.com, 5).tolist(),
        "com_std_m": np.round(estimate.com_std, 5).tolist(),
        "identified": estimate.identified.tolist(),
        "residual_rms_N": f"{estimate.residual_rms:.4f}",
        "poses": estimate.poses,
        "samples": estimate.samples,
    }
    return diagnostic_status(level, name, estimate.message, values)


def _stamp_text(t: Time) -> str:
    """``sec.nanosec`` of a stamp, for matching a report to its JointState."""
    return f"{t.sec}.{t.nanosec:09d}"


def _seconds(t: Time) -> float:
    return t.sec + 1e-9 * t.nanosec


class _NoSolution(ValueError):
    """Forward kinematics found no pose for the measured lengths."""


class _Identification:
    """A payload-identification session: the held poses so far and the readings of the
    pose being held (stamps s, lengths m, corrected readings N), cut into a HeldPose by
    ``core.payload_id.held_poses`` when the robot moves on."""

    def __init__(self, started: float) -> None:
        self.started = started  # monotonic s
        self.holds: list[HeldPose] = []
        self.readings = 0
        self._samples: list[tuple[float, np.ndarray, np.ndarray]] = []

    def add(
        self,
        config: AssemblerConfig,
        t: float,
        lengths: np.ndarray,
        forces: np.ndarray,
        s: StateSettings,
    ) -> None:
        """One reading ((M,) m, (M,) N); a leg further than still_tol from the hold's first
        length ends the hold and starts the next."""
        if self._samples and np.max(np.abs(lengths - self._samples[0][1])) > s.still_tol:
            self.close(config, s)
        if len(self._samples) < HOLD_SAMPLES_MAX:
            self._samples.append((t, lengths, forces))
            self.readings += 1

    def close(self, config: AssemblerConfig, s: StateSettings) -> None:
        """The pose being held becomes a HeldPose if it was held long enough (ValueError
        when no pose has its lengths)."""
        samples, self._samples = self._samples, []
        if samples and samples[-1][0] - samples[0][0] >= s.settle + s.min_hold:
            t, lengths, forces = (np.array(a) for a in zip(*samples))
            self.holds += held_poses(
                config,
                t,
                lengths,
                forces,
                length_tol=s.still_tol,
                settle=s.settle,
                min_duration=s.min_hold,
            )

    def describe(self) -> str:
        return (
            f"identifying the payload: {len(self.holds)} held poses, {self.readings} readings "
            f"in {time.monotonic() - self.started:.1f} s"
        )


class StateNode(ParameterNode):
    """The state node; keyword arguments go to rclpy's Node (context, parameter_overrides, ...).

    ConfigError at start for a bad parameter or a malformed calibration_file."""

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
        node = self.get_name()
        self._fk_name = f"{node}: forward kinematics"
        self._forces_name = f"{node}: leg forces"
        self._cells_name = f"{node}: load cells"
        self._contact_name = f"{node}: contact"
        self._calibration_name = f"{node}: load-cell calibration"
        self._payload_name = f"{node}: payload"
        self._diagnostics = Throttle()  # at once when a level changes
        self._markers = Throttle()
        self._stop_requests = Throttle()
        self._calibration = self._initial_calibration(self.params.settings.calibration_file)
        self._collector: OffsetCollector | None = None
        self._identification: _Identification | None = None
        self._last: np.ndarray | None = None  # (M,) m, the last pose's leg lengths
        self._model_config: AssemblerConfig | None = None  # the model the cores follow
        self._monitor = LoadCellMonitor(robot, self._names)
        self._contact = ContactDetector()
        self._contacts = 0  # contact episodes so far
        self._in_contact = False
        self._cells_key: tuple = ()
        self._events = 0  # calibration and payload reports made
        self._calibration_diag = calibration_status(
            self._calibration_name,
            self._calibration,
            self._names,
            self.params.settings.calibration_file,
            "",
        )
        self._payload_diag: DiagnosticStatus | None = None
        self._plates_pub = self.create_publisher(PoseArray, "~/plates", STATE_QOS)
        self._ee_pub = self.create_publisher(PoseStamped, "~/end_effector", STATE_QOS)
        self._markers_pub = self.create_publisher(MarkerArray, "~/markers", STATE_QOS)
        self._residuals_pub = self.create_publisher(JointState, "~/leg_force_residuals", STATE_QOS)
        self._wrench_pub = self.create_publisher(WrenchStamped, "~/end_effector_wrench", STATE_QOS)
        self._stop_pub = self.create_publisher(String, STOP_TOPIC, STATE_QOS)
        # latched: a planner started later still plans with the last estimate
        self._payload_pub = self.create_publisher(
            InertiaStamped, "~/payload_estimate", LATCHED_QOS
        )
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", STATE_QOS)
        # One group: messages are solved in order, each warm-started from the one before,
        # and the services start and finish what the messages feed between two of them.
        group = MutuallyExclusiveCallbackGroup()
        self._sub = self.create_subscription(
            JointState,
            "joint_states",
            self._on_joint_state,  # type: ignore[arg-type]  # rclpy also takes (msg, info)
            STATE_QOS,
            callback_group=group,
        )
        for srv, callback in (
            ("~/calibrate_load_cells", self._on_calibrate),
            ("~/identify_payload/start", self._on_identify_start),
            ("~/identify_payload/finish", self._on_identify_finish),
        ):
            self.create_service(Trigger, srv, callback, callback_group=group)
        self.get_logger().info(f"FK of {robot.num_sps} SPs from {self._sub.topic_name}")

    @property
    def latencies(self) -> list[float]:
        """s, JointState received (rmw timestamp) to plates published, up to the last FK_WINDOW."""
        return list(self._latencies)

    @property
    def calibration(self) -> Calibration:
        """The load-cell offsets in use."""
        return self._calibration

    def _initial_calibration(self, file: str) -> Calibration:
        """calibration_file's offsets; zeros without one. ConfigError naming a malformed one."""
        m = len(self._names)
        if not file:
            return no_calibration(m)
        try:
            calibration = load_calibration(file, self._names)
        except FileNotFoundError:
            self.get_logger().info(f"calibration_file {file} not found: load-cell offsets 0")
            return no_calibration(m, f"not calibrated: {file} not found, offsets 0")
        except (CalibrationError, OSError) as e:
            raise ConfigError(f"calibration_file: {e}") from None
        self.get_logger().info(f"load-cell offsets from {file}: {calibration.message}")
        return dataclasses.replace(calibration, message=f"{calibration.message}, from {file}")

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
        level, message, values, model, raw = self._check_forces(msg, order, settings, plates)
        if self._markers.due(settings.markers_period):
            self._markers_pub.publish(
                markers_msg(settings.config, plates, model, stamp, "measured", MEASURED_RGBA)
            )
        stamp_text = _stamp_text(stamp)
        times_ms = 1e3 * np.array(self._fk_times)
        latency_ms = 1e3 * np.array(self._latencies or [np.nan])
        fk = diagnostic_status(
            DiagnosticStatus.OK,
            self._fk_name,
            f"pose of {len(rel)} SPs in {times_ms[-1]:.2f} ms",
            {
                **self._counts,
                "joint_state_stamp": stamp_text,
                "fk_ms_last": f"{times_ms[-1]:.3f}",
                "fk_ms_mean": f"{times_ms.mean():.3f}",
                "fk_ms_max": f"{times_ms.max():.3f}",
                "latency_ms_mean": f"{latency_ms.mean():.3f}",
                "latency_ms_max": f"{latency_ms.max():.3f}",
            },
        )
        forces = diagnostic_status(
            level, self._forces_name, message, {**values, "joint_state_stamp": stamp_text}
        )
        cells, contact = self._load_cells(settings, stamp, lengths.ravel(), plates, model, raw)
        self._diagnose(fk, forces, cells, contact)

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
    ) -> tuple[bytes, str, dict[str, Any], np.ndarray, np.ndarray | None]:
        """(level, message, values) of the load-cell check, the model's (N, 6) forces and
        the raw (M,) readings (NaN kept; None without one per joint).

        The forces are NaN when the statics are singular; the check compares the readings
        less the calibration's offsets.
        """
        try:
            raw: np.ndarray | None = raw_joint_values(msg, "effort", order)
        except ConversionError as e:
            raw, why = None, f"load cells: {e}"
        try:
            model = leg_forces(settings.config, plates)
        except np.linalg.LinAlgError:
            return (
                DiagnosticStatus.ERROR,
                "statics singular at the measured pose",
                {},
                np.full((settings.config.num_sps, 6), np.nan),
                raw,
            )
        if raw is None:
            return DiagnosticStatus.ERROR, why, {}, model, raw
        bad = [n for n, v in zip(self._names, raw) if not np.isfinite(v)]
        if bad:
            return (
                DiagnosticStatus.ERROR,
                f"load cells: effort of {bad} is not finite",
                {},
                model,
                raw,
            )
        measured = raw - self._calibration.offsets
        return (*force_check(measured, model.ravel(), self._names, settings), model, raw)

    # -- load cells: residuals, calibration, monitor, contact, identification --

    def _load_cells(
        self,
        settings: StateSettings,
        stamp: Time,
        lengths: np.ndarray,
        plates: np.ndarray,
        model: np.ndarray,
        raw: np.ndarray | None,
    ) -> tuple[DiagnosticStatus, DiagnosticStatus]:
        """Feed one measured pose ((M,) lengths m, (N + 1, 4, 4) plates, (N, 6) model N,
        (M,) raw readings N) to the load-cell cores; their two diagnostic entries."""
        t, text = _seconds(stamp), _stamp_text(stamp)
        previous, self._last = self._last, lengths
        still = previous is not None and np.max(np.abs(lengths - previous)) <= settings.still_tol
        if settings.config is not self._model_config:  # another payload: the residuals jump
            self._restart_cores(settings.config)
        model = model.ravel()
        if raw is None or not np.all(np.isfinite(model)):
            why = "no load-cell readings" if raw is None else "no statics at the measured pose"
            values = {"joint_state_stamp": text}
            return (
                diagnostic_status(DiagnosticStatus.ERROR, self._cells_name, why, values),
                diagnostic_status(DiagnosticStatus.OK, self._contact_name, why, values),
            )
        if self._collector is not None:  # first: a result applies to this reading
            self._collect(settings, t, text, lengths, raw, model)
        corrected = raw - self._calibration.offsets
        residual = corrected - model
        self._residuals_pub.publish(effort_joint_state(self._names, residual, stamp))
        report = self._monitor.update(
            t, plates, residual, raw, model, self._monitor_settings(settings)
        )
        self._log_change(report)
        cells = load_cells_status(self._cells_name, report, self._names, text)
        if not np.all(np.isfinite(residual)):
            why = "no end-effector force: a load cell reads no finite force"
            values = {"joint_state_stamp": text}
            return cells, diagnostic_status(DiagnosticStatus.OK, self._contact_name, why, values)
        E = external_wrenches(settings.config, plates, residual.reshape(-1, 6))[-1]
        self._wrench_pub.publish(wrench_stamped(wrench_in_frame(plates[-1], E), EE_FRAME, stamp))
        contact = self._contact.update(t, E[3:], still, settings.contact)
        self._on_contact(contact)
        if self._identification is not None:
            self._identify(settings, t, lengths, corrected)
        return cells, contact_status(self._contact_name, contact, text)

    def _restart_cores(self, config: AssemblerConfig) -> None:
        """Monitor and contact reference anew: what they learnt came from the residuals of
        another model or other offsets."""
        self._model_config = config
        self._monitor = LoadCellMonitor(config, self._names)
        self._contact = ContactDetector()

    def _monitor_settings(self, settings: StateSettings) -> MonitorSettings:
        noise = noise_levels(self._calibration.noise_std, settings.noise_std)
        return dataclasses.replace(settings.monitor, noise_std=noise)

    def _log_change(self, report: LoadCellReport) -> None:
        """Log the monitor's report when its level, its flagged legs or the end-effector
        load change."""
        key = (
            report.status,
            tuple((f.leg, f.kind) for f in report.flags),
            report.end_effector is None,
        )
        if key != self._cells_key:
            self._cells_key = key
            log_at_level(self.get_logger(), _LEVEL[report.status], f"load cells: {report.message}")

    def _on_contact(self, report: ContactReport) -> None:
        """While a contact lasts: a stop request every STOP_REPEAT s (the first at once)."""
        if report.status != "contact":
            if self._in_contact:
                self._in_contact = False
                self.get_logger().info(f"contact over: {report.message}")
            return
        if not self._in_contact:
            self._in_contact = True
            self._contacts += 1
            self.get_logger().error(f"{report.message}: stop requested")
        if self._stop_requests.due(STOP_REPEAT, self._contacts):
            source = self.get_fully_qualified_name()
            self._stop_pub.publish(String(data=f"{report.message} (from {source})"))

    # -- calibration --

    def _on_calibrate(self, request: Trigger.Request, response: Trigger.Response):
        c = self._collector
        busy = None if c is None else f"already calibrating: {c.collected} of {c.samples} readings"
        return self._start(response, busy, "calibrate", self._calibrate)

    def _start(
        self, response: Trigger.Response, busy: str | None, what: str, start: Callable[[], str]
    ) -> Trigger.Response:
        """A start service's answer: refused while ``busy`` says what runs, or before the
        first pose; else ``start()`` starts it and says how."""
        if busy:
            response.success, response.message = False, busy
        elif self._last is None:
            response.success = False
            response.message = f"no joint states yet: no pose to {what} at"
        else:
            response.success, response.message = True, start()
            self.get_logger().info(response.message)
        return response

    def _calibrate(self) -> str:
        settings = self.params.settings
        mass = settings.config.payload_mass
        self._collector = OffsetCollector(
            settings.calibration_samples, settings.still_tol, mass, self._names
        )
        return (
            f"calibrating: collecting {settings.calibration_samples} readings at the held "
            f"pose with payload {mass:.2f} kg"
        )

    def _collect(
        self,
        settings: StateSettings,
        t: float,
        stamp: str,
        lengths: np.ndarray,
        raw: np.ndarray,
        model: np.ndarray,
    ) -> None:
        """One reading for the calibration; its result applied and reported."""
        assert self._collector is not None
        result = self._collector.add(t, lengths, raw, model)
        if result is None:
            return
        self._collector = None
        file = settings.calibration_file
        unwritten = False
        if result.status == "ok":
            note = ""
            if file:
                try:
                    save_calibration(file, result, self._names)
                    note = f", written to {file}"
                except OSError as e:
                    note, unwritten = f"; not written to {file}: {e}", True
            result = dataclasses.replace(result, message=result.message + note)
            self._calibration = result
            self._restart_cores(settings.config)
            self.get_logger().info(f"load-cell calibration: {result.message}")
        else:
            self.get_logger().warning(f"load-cell {result.message}; the offsets in use stay")
            result = dataclasses.replace(
                self._calibration, status="aborted", message=f"{result.message}; offsets kept"
            )
        self._calibration_diag = calibration_status(
            self._calibration_name, result, self._names, file, stamp, unwritten
        )
        self._events += 1

    # -- payload identification --

    def _on_identify_start(self, request: Trigger.Request, response: Trigger.Response):
        session = self._identification
        busy = None if session is None else f"already {session.describe()}"
        return self._start(response, busy, "identify a payload", self._identify_start)

    def _identify_start(self) -> str:
        s = self.params.settings
        self._identification = _Identification(time.monotonic())
        return (
            f"identifying the payload: hold the robot still at a few poses (each at least "
            f"{s.settle:g} + {s.min_hold:g} s), then call finish"
        )

    def _on_identify_finish(self, request: Trigger.Request, response: Trigger.Response):
        session, self._identification = self._identification, None
        if session is None:
            response.success = False
            response.message = "no identification running: call identify_payload/start first"
            return response
        settings = self.params.settings
        prior = np.asarray(self.get_parameter("payload.point").value, dtype=float)
        try:
            session.close(settings.config, settings)
            estimate = identify_payload(settings.config, session.holds, prior)
        except ValueError as e:  # a hold whose lengths no pose has
            response.success, response.message = False, f"identification failed: {e}"
            self.get_logger().error(response.message)
            return response
        response.success, response.message = estimate.ok, estimate.message
        log_at_level(
            self.get_logger(),
            DiagnosticStatus.OK if estimate.ok else DiagnosticStatus.WARN,
            f"payload: {estimate.message}",
        )
        stamp = self.get_clock().now().to_msg()
        if estimate.ok:
            self._payload_pub.publish(
                inertia_stamped(estimate.mass, estimate.com, EE_FRAME, stamp)
            )
            try:
                self.params.use_measured_payload(estimate.mass, estimate.com)
            except ValueError as e:
                self.get_logger().error(f"payload estimate not used: {e}")
        self._payload_diag = payload_status(self._payload_name, estimate, _stamp_text(stamp))
        self._events += 1
        # at once: the next joint state may be a while away
        self._diag_pub.publish(diagnostic_array(stamp, self._payload_diag))
        return response

    def _identify(
        self, settings: StateSettings, t: float, lengths: np.ndarray, corrected: np.ndarray
    ) -> None:
        assert self._identification is not None
        try:
            self._identification.add(settings.config, t, lengths, corrected, settings)
        except ValueError as e:  # a hold whose lengths no pose has: that hold is lost
            self.get_logger().error(f"payload identification: {e}", throttle_duration_sec=1.0)

    # -- diagnostics --

    def _diagnose(self, *statuses: DiagnosticStatus) -> None:
        """Publish when a level or the load cells' flags changed, a calibration or an
        identification ended, or diagnostics_period has passed."""
        events = [self._calibration_diag]
        if self._identification is not None:
            session = self._identification
            values = {"status": "identifying", "poses": len(session.holds)}
            events.append(
                diagnostic_status(
                    DiagnosticStatus.OK, self._payload_name, session.describe(), values
                )
            )
        elif self._payload_diag is not None:
            events.append(self._payload_diag)
        statuses = (*statuses, *events)
        key = (tuple((s.name, s.level) for s in statuses), self._cells_key, self._events)
        if not self._diagnostics.due(self.params.settings.diagnostics_period, key):
            return
        self._diag_pub.publish(diagnostic_array(self.get_clock().now().to_msg(), *statuses))


def main(args: list[str] | None = None) -> int:
    # one thread: a single subscription in one group gains nothing from more, and rclpy's
    # multi-threaded executor spins a core in its wait loop at 100 Hz of JointStates
    return run_node(StateNode, "state", args, threads=1)


if __name__ == "__main__":
    raise SystemExit(main())
