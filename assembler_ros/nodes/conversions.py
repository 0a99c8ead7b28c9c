"""Messages <-> numpy and driver types for the nodes (msg_docs/planner.md, msg_docs/state.md,
msg_docs/leg_driver.md).

Pure functions over message objects: no node, no publishing, no clock. Poses are (4, 4)
transforms ``T_base_x`` in ``base_link`` (m); quaternions are (x, y, z, w) (REP-103).
An incoming quaternion must be finite and of unit norm within ``QUATERNION_TOL``:
anything else is a :class:`ConversionError` naming the field, never normalised into a
rotation nobody asked for (an accepted one is divided by its norm, which only removes
rounding). Plate frames are ``base_link`` (plate 0) and ``plate<i>`` (plate i, 1..N).
"""

from __future__ import annotations

import uuid
from collections.abc import Sequence

import numpy as np
from action_msgs.msg import GoalInfo, GoalStatus, GoalStatusArray
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import (
    Inertia,
    InertiaStamped,
    Point,
    Pose,
    PoseArray,
    PoseStamped,
    Quaternion,
    Transform,
    Vector3,
    Wrench,
    WrenchStamped,
)
from nav_msgs.msg import Path
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Header
from trajectory_msgs.msg import (
    JointTrajectory,
    JointTrajectoryPoint,
    MultiDOFJointTrajectory,
    MultiDOFJointTrajectoryPoint,
)
from unique_identifier_msgs.msg import UUID
from visualization_msgs.msg import Marker, MarkerArray

from assembler_ros.can.bus_load import BusLoad
from assembler_ros.can.legs import LEG_NAMES
from assembler_ros.core.checks import finite_array
from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.plan_document import JointTrajectoryArrays
from assembler_ros.core.scene import Obstacle, Scene
from assembler_ros.core.statics import leg_joints
from assembler_ros.core.transforms import make_transform
from assembler_ros.driver.config import DriverConfig
from assembler_ros.driver.control import Snapshot
from assembler_ros.driver.cycle_timing import TimingStats
from assembler_ros.driver.goals import Goal
from assembler_ros.driver.locks import Locks
from assembler_ros.driver.safety import Level
from assembler_ros.driver.trajectory import TrajectoryError, TrajectoryPoint, check_size

BASE_FRAME = "base_link"
MIN_MOVE_DURATION = 1e-3  # s: a trajectory needs a duration, even one that does not move
# | |q| - 1 | accepted: rounding of a unit quaternion, not a different rotation
QUATERNION_TOL = 1e-6
LEG_LINE_WIDTH = 0.01  # m, RViz line width of a leg
UNKNOWN_FORCE_RGBA = (0.5, 0.5, 0.5, 1.0)  # grey: statics singular, no force to colour by


class ConversionError(ValueError):
    """A message cannot be read as what it should be; the text names the field and why."""


def plate_frame(i: int) -> str:
    """Frame name of plate ``i``: ``base_link`` for the base, ``plate<i>`` above it."""
    return BASE_FRAME if i == 0 else f"plate{i}"


# --- poses -----------------------------------------------------------------------------


def quaternion_to_matrix(q: Quaternion, what: str) -> np.ndarray:
    """(3, 3) rotation of a unit quaternion; ConversionError naming ``what`` otherwise."""
    v = np.array([q.x, q.y, q.z, q.w], dtype=float)
    if finite_array(v) is None:
        raise ConversionError(f"{what}: quaternion (x, y, z, w) {v.tolist()} is not finite")
    norm = float(np.linalg.norm(v))
    if abs(norm - 1.0) > QUATERNION_TOL:
        raise ConversionError(
            f"{what}: quaternion (x, y, z, w) {v.tolist()} has norm {norm:.9g}, "
            f"not 1 within {QUATERNION_TOL:g}"
        )
    return Rotation.from_quat(v).as_matrix()


def pose_to_transform(pose: Pose, what: str) -> np.ndarray:
    """(4, 4) transform of a geometry_msgs/Pose (m); ConversionError naming ``what``."""
    p = np.array([pose.position.x, pose.position.y, pose.position.z], dtype=float)
    if finite_array(p) is None:
        raise ConversionError(f"{what}: position {p.tolist()} is not finite")
    return make_transform(quaternion_to_matrix(pose.orientation, f"{what}.orientation"), p)


def pose_stamped_to_transform(msg: PoseStamped, what: str) -> np.ndarray:
    """(4, 4) transform of a PoseStamped that must be in ``base_link`` (no TF lookups here)."""
    if msg.header.frame_id != BASE_FRAME:
        raise ConversionError(
            f"{what}: header.frame_id is {msg.header.frame_id!r}, expected {BASE_FRAME!r}"
        )
    return pose_to_transform(msg.pose, f"{what}.pose")


def transforms_to_poses(T: np.ndarray) -> list[Pose]:
    """geometry_msgs/Pose of each of (K, 4, 4) transforms."""
    T = np.asarray(T, dtype=float)
    q = Rotation.from_matrix(T[:, :3, :3]).as_quat()
    return [
        Pose(
            position=Point(x=p[0], y=p[1], z=p[2]),
            orientation=Quaternion(x=qi[0], y=qi[1], z=qi[2], w=qi[3]),
        )
        for p, qi in zip(T[:, :3, 3].tolist(), q.tolist())
    ]


def plates_to_pose_array(plates: np.ndarray, stamp: Time) -> PoseArray:
    """PoseArray of (N + 1, 4, 4) plate poses in base_link, base first (pose i = plate i)."""
    return PoseArray(
        header=Header(stamp=stamp, frame_id=BASE_FRAME), poses=transforms_to_poses(plates)
    )


def pose_array_to_plates(msg: PoseArray, num_sps: int, what: str) -> np.ndarray:
    """(N + 1, 4, 4) plate poses of a PoseArray in base_link holding N + 1 poses, base first."""
    if msg.header.frame_id != BASE_FRAME:
        raise ConversionError(
            f"{what}: header.frame_id is {msg.header.frame_id!r}, expected {BASE_FRAME!r}"
        )
    if len(msg.poses) != num_sps + 1:
        raise ConversionError(
            f"{what}: {len(msg.poses)} poses, expected {num_sps + 1} (base first)"
        )
    return np.array([pose_to_transform(p, f"{what}.poses[{k}]") for k, p in enumerate(msg.poses)])


def pose_stamped(T: np.ndarray, stamp: Time) -> PoseStamped:
    """PoseStamped of one (4, 4) transform in base_link."""
    return PoseStamped(
        header=Header(stamp=stamp, frame_id=BASE_FRAME), pose=transforms_to_poses(T[None])[0]
    )


def path_msg(T_base_ee: np.ndarray, stamp: Time) -> Path:
    """nav_msgs/Path of (K, 4, 4) end-effector poses, every pose stamped ``stamp``, base_link."""
    header = Header(stamp=stamp, frame_id=BASE_FRAME)
    return Path(
        header=header,
        poses=[PoseStamped(header=header, pose=p) for p in transforms_to_poses(T_base_ee)],
    )


# --- trajectories ----------------------------------------------------------------------


def duration_msg(t: float) -> Duration:
    """builtin_interfaces/Duration of ``t`` s >= 0, nanosec always below 1e9."""
    return Duration(**_sec_nanosec(t))


def time_msg(t: float) -> Time:
    """builtin_interfaces/Time of epoch ``t`` s, nanosec always below 1e9."""
    return Time(**_sec_nanosec(t))


def _sec_nanosec(t: float) -> dict[str, int]:
    sec, nanosec = divmod(int(round(t * 1e9)), 1_000_000_000)
    return {"sec": sec, "nanosec": nanosec}


def joint_trajectory_msg(arrays: JointTrajectoryArrays) -> JointTrajectory:
    """The 24-leg JointTrajectory (msg_docs/trajectory_document.md): positions m,
    velocities m/s, effort = predicted leg force N, time_from_start s. Stamp 0: start
    when executed."""
    points = [
        JointTrajectoryPoint(positions=p, velocities=v, effort=f, time_from_start=duration_msg(t))
        for t, p, v, f in zip(
            arrays.times.tolist(),
            arrays.positions.tolist(),
            arrays.velocities.tolist(),
            arrays.efforts.tolist(),
        )
    ]
    return JointTrajectory(
        header=Header(frame_id=BASE_FRAME), joint_names=list(arrays.joint_names), points=points
    )


def linear_leg_move(
    joint_names: list[str], start: np.ndarray, goal: np.ndarray, speed: float
) -> JointTrajectory:
    """A two-point JointTrajectory, positions only (the driver interpolates linearly): ``start``
    (M,) m at t = 0 to ``goal`` (M,) m, the leg moving furthest at ``speed`` m/s > 0."""
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    duration = max(float(np.max(np.abs(goal - start))) / speed, MIN_MOVE_DURATION)
    return JointTrajectory(
        joint_names=list(joint_names),
        points=[
            JointTrajectoryPoint(positions=start.tolist(), time_from_start=duration_msg(0.0)),
            JointTrajectoryPoint(positions=goal.tolist(), time_from_start=duration_msg(duration)),
        ],
    )


def plate_trajectory_msg(plates: np.ndarray, times: np.ndarray) -> MultiDOFJointTrajectory:
    """MultiDOFJointTrajectory of the moving plates: (K, N + 1, 4, 4) waypoint stacks at
    (K,) s; joint ``plate<i>`` (i = 1..N) carries plate i's pose in base_link. No
    velocities: the leg trajectory is the one that is timed and executed."""
    plates = np.asarray(plates, dtype=float)
    k, n1 = plates.shape[:2]
    q = (
        Rotation.from_matrix(plates[:, 1:, :3, :3].reshape(-1, 3, 3))
        .as_quat()
        .reshape(k, n1 - 1, 4)
        .tolist()
    )
    p = plates[:, 1:, :3, 3].tolist()
    points = [
        MultiDOFJointTrajectoryPoint(
            transforms=[
                Transform(
                    translation=Vector3(x=pi[0], y=pi[1], z=pi[2]),
                    rotation=Quaternion(x=qi[0], y=qi[1], z=qi[2], w=qi[3]),
                )
                for pi, qi in zip(pk, qk)
            ],
            time_from_start=duration_msg(t),
        )
        for pk, qk, t in zip(p, q, np.asarray(times, dtype=float).tolist())
    ]
    return MultiDOFJointTrajectory(
        header=Header(frame_id=BASE_FRAME),
        joint_names=[plate_frame(i) for i in range(1, n1)],
        points=points,
    )


# --- RViz markers ----------------------------------------------------------------------


def force_rgba(ratio: float) -> tuple[float, float, float, float]:
    """Colour of a leg at |force| / f_max = ``ratio``: green at 0, yellow at 0.5, red at 1
    and above; grey when unknown (NaN)."""
    if not np.isfinite(ratio):
        return UNKNOWN_FORCE_RGBA
    u = min(max(float(ratio), 0.0), 1.0)
    return min(1.0, 2.0 * u), min(1.0, 2.0 * (1.0 - u)), 0.0, 1.0


def plate_size(config: AssemblerConfig) -> tuple[float, float]:
    """(diameter, thickness) m of the plate cylinders: joint circle and twice the joint height."""
    joints = np.concatenate([a for sp in config.sps for a in (sp.joints_bottom, sp.joints_top)])
    return 2.0 * float(np.max(np.linalg.norm(joints[:, :2], axis=1))), 2.0 * float(
        np.max(np.abs(joints[:, 2]))
    )


def markers_msg(
    config: AssemblerConfig,
    plates: np.ndarray,
    forces: np.ndarray,
    stamp: Time,
    ns: str,
    plate_rgba: tuple[float, float, float, float],
) -> MarkerArray:
    """RViz markers of a stack: one CYLINDER per plate (``<ns>/plates``, id = plate index)
    and one LINE_LIST of the 6N legs (``<ns>/legs``, id 0), each leg coloured by
    |force| / f_max (:func:`force_rgba`).

    Args:
        plates: (N + 1, 4, 4) plate poses, base_link.
        forces: (N, 6) N leg forces (NaN where unknown).
    """
    header = Header(stamp=stamp, frame_id=BASE_FRAME)
    diameter, thickness = plate_size(config)
    color = ColorRGBA(r=plate_rgba[0], g=plate_rgba[1], b=plate_rgba[2], a=plate_rgba[3])
    out = [
        Marker(
            header=header,
            ns=f"{ns}/plates",
            id=i,
            type=Marker.CYLINDER,
            action=Marker.ADD,
            pose=pose,
            scale=Vector3(x=diameter, y=diameter, z=thickness),
            color=color,
        )
        for i, pose in enumerate(transforms_to_poses(plates))
    ]
    bottom, top = leg_joints(config, plates)
    ends = np.stack([bottom, top], axis=2).reshape(-1, 3).tolist()  # b0, t0, b1, t1, ...
    leg_rgba = [
        force_rgba(f) for f in np.abs(np.asarray(forces, dtype=float)).ravel() / config.force_max
    ]
    colors = [ColorRGBA(r=c[0], g=c[1], b=c[2], a=c[3]) for c in leg_rgba for _end in range(2)]
    out.append(
        Marker(
            header=header,
            ns=f"{ns}/legs",
            id=0,
            type=Marker.LINE_LIST,
            action=Marker.ADD,
            pose=Pose(orientation=Quaternion(w=1.0)),
            scale=Vector3(x=LEG_LINE_WIDTH),
            color=ColorRGBA(a=1.0),
            points=[Point(x=e[0], y=e[1], z=e[2]) for e in ends],
            colors=colors,
        )
    )
    return MarkerArray(markers=out)


# --- joint states ----------------------------------------------------------------------


def joint_order(msg: JointState, names: list[str]) -> np.ndarray:
    """(M,) index into the message's arrays of each of ``names`` (extra joints are ignored).

    Raises ConversionError naming missing or repeated joints.
    """
    seen: dict[str, int] = {}
    for k, name in enumerate(msg.name):
        if name in seen:
            raise ConversionError(f"joint {name!r} appears twice in name[]")
        seen[name] = k
    missing = [n for n in names if n not in seen]
    if missing:
        raise ConversionError(f"missing joints {missing}")
    return np.array([seen[n] for n in names], dtype=int)


def joint_values(msg: JointState, field: str, order: np.ndarray, names: list[str]) -> np.ndarray:
    """(M,) finite values of ``field`` ("position", "velocity" or "effort") in ``names`` order.

    Raises ConversionError when the field does not have one value per name or a needed
    value is NaN or infinite (naming those joints).
    """
    raw = getattr(msg, field)
    if len(raw) != len(msg.name):
        raise ConversionError(f"{field}[] has {len(raw)} values for {len(msg.name)} joint names")
    values = np.asarray(raw, dtype=float)[order]
    bad = [n for n, v in zip(names, values) if not np.isfinite(v)]
    if bad:
        raise ConversionError(f"{field} of {bad} is not finite")
    return values


# --- leg driver ------------------------------------------------------------------------


def driver_trajectory(
    msg: JointTrajectory, config: DriverConfig
) -> tuple[list[str], list[TrajectoryPoint]]:
    """The joint names and points of a JointTrajectory as plain numbers, in the message's
    joint order (the driver validates them).

    TrajectoryError for no or too many points (counted before a point is read) or a
    ``time_from_start.nanosec`` of 1e9 or more."""
    check_size(len(msg.points), config)
    points = []
    for k, p in enumerate(msg.points):
        if p.time_from_start.nanosec >= 1_000_000_000:
            raise TrajectoryError(
                f"point {k}: time_from_start.nanosec {p.time_from_start.nanosec} is not below 1e9"
            )
        points.append(
            TrajectoryPoint(
                p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec,
                list(p.positions),
                list(p.velocities),
                list(p.accelerations),
            )
        )
    return list(msg.joint_names), points


def leg_joint_state(
    t: float, positions: np.ndarray, velocities: np.ndarray, efforts: np.ndarray | None
) -> JointState:
    """JointState of the 24 legs (``LEG_NAMES`` order) stamped epoch ``t`` s: (24,) m, m/s
    and N; no efforts (an empty effort[]) for ``efforts`` None."""
    msg = JointState()
    msg.header.stamp = time_msg(t)
    msg.name = list(LEG_NAMES)
    msg.position = positions.tolist()
    msg.velocity = velocities.tolist()
    msg.effort = [] if efforts is None else efforts.tolist()
    return msg


def goal_status_array(goals: Sequence[Goal]) -> GoalStatusArray:
    """GoalStatusArray of the driver's goals, in their order (GoalState is the status code)."""
    return GoalStatusArray(
        status_list=[
            GoalStatus(
                goal_info=GoalInfo(goal_id=UUID(uuid=list(g.goal_id)), stamp=time_msg(g.stamp)),
                status=int(g.state),
            )
            for g in goals
        ]
    )


def driver_diagnostics(
    snap: Snapshot, hardware: str, timing: TimingStats, load: BusLoad, stamp: Time
) -> DiagnosticArray:
    """/diagnostics of the leg driver: ``leg_driver: safety`` (mode, latch, conditions),
    ``leg_driver: trajectory`` (the last rejection or the loaded / latest goal, one value
    per goal) and ``leg_driver: can bus`` (planned load, achieved timing, counters)."""
    safety = DiagnosticStatus(
        level=bytes([int(snap.level)]),
        name="leg_driver: safety",
        message=snap.message,
        hardware_id=hardware,
    )
    safety.values = [
        KeyValue(key="mode", value=snap.mode.value),
        KeyValue(key="latched", value=snap.latch.text if snap.latch else ""),
    ]
    safety.values += [
        KeyValue(key=f"condition {k}", value=f"{c.level.name} {c.action.value}: {c.text}")
        for k, c in enumerate(snap.conditions)
    ]
    rejected = snap.last_rejection
    trajectory = DiagnosticStatus(
        level=bytes([int(Level.WARN if rejected else Level.OK)]),
        name="leg_driver: trajectory",
        hardware_id=hardware,
        message=rejected
        or (
            "loaded, waiting for execute"
            if snap.loaded
            else (snap.goals[-1].text if snap.goals else "none received")
        ),
    )
    trajectory.values = [
        KeyValue(key=str(uuid.UUID(bytes=g.goal_id)), value=f"{g.state.name}: {g.text}")
        for g in snap.goals
    ]
    bus = DiagnosticStatus(
        level=bytes([int(Level.OK)]),
        name="leg_driver: can bus",
        hardware_id=hardware,
        message=load.describe(),
    )
    bus.values = [
        KeyValue(key="bus_load_percent", value=f"{100 * load.load:.2f}"),
        KeyValue(key="frames_per_s_planned", value=f"{load.frames_per_s:.0f}"),
        KeyValue(key="kbit_per_s_planned", value=f"{load.bits_per_s / 1e3:.1f}"),
        KeyValue(key="max_rate_hz", value=f"{load.max_rate_hz:.1f}"),
        KeyValue(key="rate_hz_achieved", value=f"{timing.rate_hz:.2f}"),
        KeyValue(key="jitter_p50_ms", value=f"{1e3 * timing.jitter_p50:.3f}"),
        KeyValue(key="jitter_p99_ms", value=f"{1e3 * timing.jitter_p99:.3f}"),
        KeyValue(key="overruns", value=str(timing.overruns)),
    ]
    bus.values += [KeyValue(key=k, value=str(v)) for k, v in sorted(snap.counters.items())]
    msg = DiagnosticArray(status=[safety, trajectory, bus])
    msg.header.stamp = stamp
    return msg


def locked_legs_joint_state(locks: Locks) -> JointState:
    """The driver's locked legs as a JointState: ``name`` the locked joints (flat order),
    ``position`` their held lengths (m), ``velocity`` and ``effort`` empty, stamped with the
    epoch time of the change that made the set (an empty message: nothing is locked)."""
    msg = JointState()
    msg.header.stamp = time_msg(locks.stamp)
    msg.name = locks.names
    msg.position = list(locks.lengths)
    return msg


def lock_request_args(msg: JointState) -> tuple[list[str], list[float]]:
    """The joint names and lengths of a lock request (JointState ``name``, ``position``; the
    driver validates them). ``velocity``, ``effort`` and ``header`` are ignored."""
    return list(msg.name), list(msg.position)


def locks_diagnostic(snap: Snapshot, hardware: str) -> DiagnosticStatus:
    """``leg_driver: locked legs``: WARN while any leg is locked (degraded mode) or after a
    refused lock request, else OK; the message is the last request's answer (or the set);
    one value per locked leg (its held length, m) and ``last request``."""
    result = snap.lock_result
    locks = snap.locks
    level = Level.WARN if locks or (result is not None and not result.ok) else Level.OK
    if result is not None and not result.ok:
        message = result.message
    elif locks:
        message = f"degraded: {len(locks)} locked: {locks.describe()}"
    else:
        message = "none locked"
    status = DiagnosticStatus(
        level=bytes([int(level)]),
        name="leg_driver: locked legs",
        hardware_id=hardware,
        message=message,
    )
    status.values = [
        KeyValue(key=name, value=f"{length:.6f}")
        for name, length in zip(locks.names, locks.lengths)
    ]
    status.values.append(
        KeyValue(key="last request", value="" if result is None else result.message)
    )
    return status


# --- load cells (state node) -------------------------------------------------------------


def raw_joint_values(msg: JointState, field: str, order: np.ndarray) -> np.ndarray:
    """(M,) values of ``field`` in ``order`` (:func:`joint_order`), NaN and infinities kept.

    Raises ConversionError when the field does not have one value per name."""
    raw = getattr(msg, field)
    if len(raw) != len(msg.name):
        raise ConversionError(f"{field}[] has {len(raw)} values for {len(msg.name)} joint names")
    return np.asarray(raw, dtype=float)[order]


def effort_joint_state(names: list[str], efforts: np.ndarray, stamp: Time) -> JointState:
    """JointState of ``names`` with ``effort`` the (M,) N values (NaN kept), ``position``
    and ``velocity`` empty."""
    msg = JointState(name=list(names), effort=np.asarray(efforts, dtype=float).tolist())
    msg.header.stamp = stamp
    return msg


def wrench_stamped(wrench: np.ndarray, frame_id: str, stamp: Time) -> WrenchStamped:
    """WrenchStamped of a (6,) wrench [moment (N m); force (N)] in ``frame_id``."""
    m, f = np.asarray(wrench, dtype=float)[:3].tolist(), np.asarray(wrench, dtype=float)[3:]
    return WrenchStamped(
        header=Header(stamp=stamp, frame_id=frame_id),
        wrench=Wrench(
            force=Vector3(x=f[0], y=f[1], z=f[2]), torque=Vector3(x=m[0], y=m[1], z=m[2])
        ),
    )


def inertia_stamped(mass: float, com: np.ndarray, frame_id: str, stamp: Time) -> InertiaStamped:
    """InertiaStamped of a point mass: ``mass`` kg at ``com`` (3,) m in ``frame_id``; the
    inertia tensor 0 (not identified)."""
    c = np.asarray(com, dtype=float).tolist()
    return InertiaStamped(
        header=Header(stamp=stamp, frame_id=frame_id),
        inertia=Inertia(m=float(mass), com=Vector3(x=c[0], y=c[1], z=c[2])),
    )


#: Marker types a scene takes, and the obstacle kind each is (shape_msgs/SolidPrimitive's)
SCENE_MARKERS = {Marker.CUBE: "box", Marker.SPHERE: "sphere", Marker.CYLINDER: "cylinder"}


def obstacle_from_marker(marker: Marker) -> Obstacle:
    """The obstacle an RViz marker shows (ADD): CUBE scale = the box's sides; SPHERE
    scale x = y = z = its diameter; CYLINDER scale x = y = its diameter, z its height (m);
    the pose in base_link. ConversionError naming the marker otherwise."""
    name = f"{marker.ns}/{marker.id}"
    kind = SCENE_MARKERS.get(marker.type)
    if kind is None:
        raise ConversionError(
            f"scene marker {name}: type {marker.type} is not CUBE, SPHERE or CYLINDER"
        )
    if marker.header.frame_id not in ("", BASE_FRAME):
        raise ConversionError(
            f"scene marker {name}: frame {marker.header.frame_id!r}, expected {BASE_FRAME}"
        )
    s = (marker.scale.x, marker.scale.y, marker.scale.z)
    if kind == "box":
        dimensions: tuple[float, ...] = s
    elif kind == "sphere":
        if not s[0] == s[1] == s[2]:
            raise ConversionError(f"scene marker {name}: a SPHERE needs scale x = y = z, got {s}")
        dimensions = (s[0] / 2,)
    else:
        if s[0] != s[1]:
            raise ConversionError(f"scene marker {name}: a CYLINDER needs scale x = y, got {s}")
        dimensions = (s[2], s[0] / 2)
    try:
        return Obstacle(
            name, kind, dimensions, pose_to_transform(marker.pose, f"scene marker {name}")
        )
    except ValueError as e:
        raise ConversionError(f"scene marker {name}: {e}") from None


def apply_scene_markers(scene: Scene, msg: MarkerArray) -> Scene:
    """``scene`` after a MarkerArray with RViz's semantics, marker by marker: ADD (and
    MODIFY) puts the obstacle named ``<ns>/<id>`` (replacing one of that name), DELETE
    removes it, DELETEALL removes every obstacle. ConversionError (the scene unchanged) on
    the first marker that cannot be applied."""
    for marker in msg.markers:
        if marker.action == Marker.DELETEALL:
            scene = scene.empty()
        elif marker.action == Marker.DELETE:  # of an unknown marker: nothing, as in RViz
            name = f"{marker.ns}/{marker.id}"
            scene = scene.without(name) if name in scene.names else scene
        elif marker.action == Marker.ADD:
            scene = scene.with_obstacle(obstacle_from_marker(marker))
        else:
            raise ConversionError(f"scene marker {marker.ns}/{marker.id}: action {marker.action}")
    return scene


SCENE_RGBA = ColorRGBA(r=0.55, g=0.5, b=0.45, a=0.8)  # obstacles: grey-brown
GROUND_SIDE = 5.0  # m, the square drawn for a ground plane (a plane has no size)
GROUND_THICKNESS = 0.001  # m


def scene_markers(scene: Scene, stamp: Time, ns: str = "plan/scene") -> list[Marker]:
    """RViz markers of a scene: a DELETEALL of ``ns`` (a removed obstacle leaves RViz too),
    then each obstacle (id by order) as the marker :func:`obstacle_from_marker` reads back,
    and the ground as a thin square; base_link."""
    header = Header(stamp=stamp, frame_id=BASE_FRAME)
    out = [Marker(header=header, ns=ns, action=Marker.DELETEALL)]
    kinds = {kind: t for t, kind in SCENE_MARKERS.items()}
    for k, o in enumerate(scene.obstacles):
        d = o.dimensions
        if o.kind == "box":
            scale = d
        elif o.kind == "sphere":
            scale = (2 * d[0],) * 3
        else:  # cylinder: (height, radius)
            scale = (2 * d[1], 2 * d[1], d[0])
        out.append(
            Marker(
                header=header,
                ns=ns,
                id=k,
                type=kinds[o.kind],
                action=Marker.ADD,
                pose=transforms_to_poses(o.T_base_obstacle[None])[0],
                scale=Vector3(x=float(scale[0]), y=float(scale[1]), z=float(scale[2])),
                color=SCENE_RGBA,
                text=o.name,
            )
        )
    if scene.ground is not None:
        T = make_transform(np.eye(3), np.array([0.0, 0.0, scene.ground - GROUND_THICKNESS / 2]))
        out.append(
            Marker(
                header=header,
                ns=ns,
                id=len(scene.obstacles),
                type=Marker.CUBE,
                action=Marker.ADD,
                pose=transforms_to_poses(T[None])[0],
                scale=Vector3(x=GROUND_SIDE, y=GROUND_SIDE, z=GROUND_THICKNESS),
                color=SCENE_RGBA,
                text="ground",
            )
        )
    return out
