"""README command 1: the simulated Assembler planning and executing a real motion.

1. starts the simulated stack (``launch.stack("sim")``: leg driver with the simulator in
   its process, state node, planner; one process each, output to ``<out>/nodes.log``);
2. asks the planner for the force-optimal pose of the goal (``/planner/plan_pose``);
3. enables the legs and asks for a trust-region trajectory from the measured pose to the
   goal (``/planner/plan_trajectory``);
4. sends it to the leg driver and executes it on the simulated hardware, printing the
   progress (time, waypoint, measured and predicted max leg force, distance to the goal);
   after a safety stop (the driver holds and waits for an explicit enable) it enables again
   and re-plans from the measured pose, up to ATTEMPTS motions in all;
5. prints a summary (final plates vs planned, end effector vs goal, load cells vs the
   planned forces) and writes ``<out>/forces.png``; stops the stack (the safe stop holds
   the legs) and exits 0 if the motion ended at the goal, 1 otherwise.

With ``--fail-leg NAME --at T`` the simulator sticks that leg T s into the first motion
(fault injection through the driver's ``simulate_stuck_legs``: it holds its length and
reports FAULT). The driver stops safely; the job, as the operator, locks the leg where it
stands (``/leg_driver/lock_request``), enables (the locked leg's FAULT tolerated) and
re-plans from the measured pose (the planner plans with the driver's locked legs), and the
robot goes on to the goal; ``<out>/leg_failure.png`` shows the whole run, the failure marked.

With ``--unknown-payload KG`` the simulated robot carries KG kg while every node is
configured with the description's payload. The state node's load-cell monitor flags the
mismatch; the job runs the identification motion (the rest pose and two tilts of the end
effector, held still, ``core.payload_id.identification_goals``) inside an identification
session (``/state/identify_payload/start`` .. ``finish``), prints the estimate beside the
truth, switches the planner and the state node to it (``payload.source: measured``) and then
does the task. ``<out>/joint_states.jsonl`` keeps the identification's joint states, from
which ``assembler identify`` computes the same estimate offline.

``python -m assembler_ros.main_job [--goal X Y Z RX RY RZ] [--method trust] [--out DIR]
[--fail-leg NAME --at T] [--unknown-payload KG]``, inside a private network namespace
(``bash scripts/main.sh`` does both).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import threading
import time
from pathlib import Path

import numpy as np
from action_msgs.msg import GoalStatus
from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import JointState

from assembler_ros import launch
from assembler_ros.can.legs import LEG_NAMES
from assembler_ros.client import (
    GOAL_ENDS,
    PLANNED_PLATES_TOPIC,
    PLATES_TOPIC,
    StackClient,
    StackError,
)
from assembler_ros.core.checks import finite_array
from assembler_ros.core.config import load_config
from assembler_ros.core.methods import Method, values
from assembler_ros.core.same_sp import BENT_OVER_GOAL
from assembler_ros.core.transforms import rotation_angle, taa_to_transform, transform_to_taa
from assembler_ros.nodes.common import STATE_QOS, level_name
from assembler_ros.nodes.conversions import pose_array_to_plates
from assembler_ros.plotting import plot_execution, plot_leg_failure

POSITION_TOL = 1e-3  # m: final plates vs planned
ANGLE_TOL = math.radians(0.1)  # rad
PROGRESS_PERIOD = 1.0  # s between progress lines
SETTLE = 1.0  # s after the goal is reached, for the state node to publish the final pose
OVERRUN = 1.1  # x the planned duration an execution may take (the driver slows on a late cycle)
OVERRUN_MARGIN = 10.0  # s on top of that before the job gives up on the goal
STATUS_POLL = 0.05  # s between looks at the leg driver status
STALE_STATUS = 0.2  # s after execute a terminal status may still be the previous goal's
TOPIC_WAIT = 5.0  # s for the plates of a plan or of the state node to arrive
MONITOR_WAIT = 10.0  # s for the load-cell monitor to flag an unknown payload at rest
# motions tried: a safety stop is followed by an enable and a re-plan from the measured pose
ATTEMPTS = 3


class Recorder:
    """Every /joint_states message during the motion: receipt time, lengths (m), efforts (N)."""

    def __init__(self) -> None:
        self.t0 = math.inf
        self._lock = threading.Lock()
        self.times: list[float] = []
        self.lengths: list[list[float]] = []
        self.efforts: list[list[float]] = []

    def __call__(self, msg: JointState) -> None:
        now = time.monotonic()
        if now < self.t0 or len(msg.effort) != len(LEG_NAMES) or list(msg.name) != list(LEG_NAMES):
            return
        with self._lock:
            self.times.append(now - self.t0)
            self.lengths.append(list(msg.position))
            self.efforts.append(list(msg.effort))

    def restart(self) -> None:
        """Record from now on only (a new attempt's motion)."""
        with self._lock:
            self.times, self.lengths, self.efforts = [], [], []
            self.t0 = time.monotonic()

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        with self._lock:
            return np.array(self.times), np.array(self.lengths), np.array(self.efforts)


def _points(trajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K,) s, (K, 24) m, (K, 24) N of a JointTrajectory."""
    t = np.array(
        [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in trajectory.points]
    )
    return (
        t,
        np.array([p.positions for p in trajectory.points]),
        np.array([p.effort for p in trajectory.points]),
    )


def _interp(t: np.ndarray, times: np.ndarray, values: np.ndarray) -> np.ndarray:
    """(len(t), 24) per-leg linear interpolation of (K, 24) values at (K,) times, held after
    the end."""
    return np.stack([np.interp(t, times, values[:, k]) for k in range(values.shape[1])], axis=1)


def _pose_error(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """(m, rad) position and rotation difference of (..., 4, 4) poses, the largest over the
    stack."""
    dp = np.linalg.norm(T_a[..., :3, 3] - T_b[..., :3, 3], axis=-1)
    R = np.swapaxes(T_a[..., :3, :3], -1, -2) @ T_b[..., :3, :3]
    da = [rotation_angle(r) for r in R.reshape(-1, 3, 3)]
    return float(np.max(dp)), float(np.max(da))


def say(text: str) -> None:
    print(text, flush=True)


def _follow(
    client: StackClient, t0: float, t_plan: np.ndarray, F_plan: np.ndarray, T_goal: np.ndarray
) -> str:
    """Print a progress line every PROGRESS_PERIOD until the newest goal ends; its outcome."""
    deadline = t0 + OVERRUN * t_plan[-1] + OVERRUN_MARGIN
    next_line, outcome = t0, None
    while outcome is None:
        time.sleep(STATUS_POLL)
        now = time.monotonic()
        status = client.driver_status.msg
        ours = (
            status.status_list[-1].status
            if status and status.status_list
            else GoalStatus.STATUS_UNKNOWN
        )
        if ours in GOAL_ENDS and now - t0 > STALE_STATUS:
            outcome = GOAL_ENDS[ours]
        elif now > deadline:
            outcome = "TIMED OUT"
        if now >= next_line or outcome is not None:
            next_line += PROGRESS_PERIOD
            js, ee = client.joint_states.msg, client.end_effector.msg
            t = now - t0
            k = min(int(np.searchsorted(t_plan, t)), len(t_plan) - 1)
            measured = max(abs(f) for f in js.effort) if js is not None and js.effort else math.nan
            predicted = np.abs(_interp(np.array([t]), t_plan, F_plan)).max()
            dist = (
                np.linalg.norm(
                    np.array([ee.pose.position.x, ee.pose.position.y, ee.pose.position.z])
                    - T_goal[:3, 3]
                )
                if ee is not None
                else math.nan
            )
            say(
                f"      t {t:5.1f}/{t_plan[-1]:.1f} s  waypoint {k + 1:3d}/{len(t_plan)}  "
                f"max |force| measured {measured:6.1f} N, predicted {predicted:6.1f} N  "
                f"end effector {1e3 * dist:6.1f} mm from goal"
            )
    return outcome


class LegFailure:
    """The injected failure of one leg ``at`` s into the first motion, and the operator's
    answer to it; ``events``: (s since the first execute, what happened)."""

    def __init__(self, client: StackClient, name: str, at: float, whole: Recorder) -> None:
        self.client, self.name, self.at, self.whole = client, name, at, whole
        self.index = LEG_NAMES.index(name)
        self.events: list[tuple[float, str]] = []
        self.injected = threading.Event()
        self.held: float | None = None
        self._timer: threading.Timer | None = None

    def mark(self, what: str) -> None:
        self.events.append((time.monotonic() - self.whole.t0, what))

    def arm(self) -> None:
        self._timer = threading.Timer(self.at, self._inject)
        self._timer.start()

    def disarm(self) -> None:
        if self._timer is not None:
            self._timer.cancel()

    def _inject(self) -> None:
        try:
            self.client.set_parameter("leg_driver", "simulate_stuck_legs", self.name)
        except StackError as e:
            say(f"      fault injection failed: {e}")
            return
        self.mark(f"{self.name} sticks (injected)")
        self.injected.set()
        say(
            f"      t {self.at:.1f} s: fault injection: the simulator sticks {self.name} "
            "(it holds its length and reports FAULT)"
        )

    def lock(self) -> None:
        """The operator: lock the failed leg where it stands."""
        held = self.client.lock_legs({self.name: math.nan})
        self.mark(f"{self.name} locked")
        self.held = held[self.name]
        say(f"      operator: lock {self.name} where it stands: held at {self.held:.6f} m")


def identify_payload(client: StackClient, true_mass: float, out: Path) -> tuple[float, str]:
    """The operator's answer to an unknown payload: see the monitor flag it, run the
    identification motion, switch planner and state node to the estimate. (estimated mass
    kg, the state node's message)."""
    flagged = client.diagnostic("state: load cells").wait(
        -math.inf,
        MONITOR_WAIT,
        "load-cell monitor report",
        lambda s: s.level != DiagnosticStatus.OK,
    )
    say(f"      load-cell monitor: {level_name(flagged.level)}: {flagged.message}")
    say(f"      enable: {client.enable(True)}")
    say("      identification: hold still here and at two tilts of the end effector")
    log = client.record_joint_states(str(out / "joint_states.jsonl"))
    try:
        message, estimate = client.identify_payload()
    finally:
        log.close()
    m, c = estimate.inertia.m, estimate.inertia.com
    com_mm = np.round(1e3 * np.array([c.x, c.y, c.z]), 1)
    say(f"      identified: {message}")
    say(
        f"      payload: estimated {m:.3f} kg, true {true_mass:.3f} kg "
        f"(error {1e3 * (m - true_mass):+.1f} g); com {com_mm.tolist()} mm; "
        f"{log.count} joint states in {out / 'joint_states.jsonl'}"
    )
    for node in ("state", "planner"):
        client.set_parameter(node, "payload.source", "measured")
    say("      planner and state node now use the measured payload (payload.source: measured)")
    report = client.diagnostic("state: load cells").wait(
        time.monotonic(),
        MONITOR_WAIT,
        "load-cell monitor report",
        lambda s: s.level == DiagnosticStatus.OK,
    )
    say(f"      load-cell monitor: {level_name(report.level)}: {report.message}")
    return m, message


def run_job(
    client: StackClient,
    goal: np.ndarray,
    num_sps: int,
    force_max: float,
    out: Path,
    fail: tuple[str, float] | None = None,
    unknown_payload: float | None = None,
) -> bool:
    """Steps 2-5 against a running stack; True if the motion ended at the planned goal.
    ``fail``: (leg name, s into the first motion) of an injected leg failure;
    ``unknown_payload``: kg the simulated robot carries, identified before the task."""
    client.wait_ready()
    T_goal = taa_to_transform(goal)
    say(
        "[1/5] stack up: planner, leg driver + simulator, state node; "
        f"goal {np.round(goal, 4).tolist()}"
    )
    identified = None
    if unknown_payload is not None:
        say(f"      the simulated robot carries {unknown_payload:g} kg, the nodes do not know")
        identified = identify_payload(client, unknown_payload, out)

    pose = client.plan_pose(goal)
    say(f"[2/5] plan_pose: {pose.message} (round trip {1e3 * pose.round_trip:.0f} ms)")

    recorder, whole = Recorder(), Recorder()  # this attempt's motion; the whole run
    client.node.create_subscription(JointState, "/joint_states", recorder, STATE_QOS)
    client.node.create_subscription(JointState, "/joint_states", whole, STATE_QOS)
    failure = None if fail is None else LegFailure(client, fail[0], fail[1], whole)
    for attempt in range(1, ATTEMPTS + 1):
        say(f"[3/5] enable: {client.enable(True)}")
        plan, trajectory = client.plan_trajectory(goal)
        if failure is not None and failure.held is not None:
            plan, trajectory = _plan_with_lock(client, goal, failure.name, plan, trajectory)
        t_plan, L_plan, F_plan = _points(trajectory)
        planned_plates = pose_array_to_plates(
            client.planned_plates.wait(-math.inf, TOPIC_WAIT, PLANNED_PLATES_TOPIC),
            num_sps,
            PLANNED_PLATES_TOPIC,
        )
        say(
            f"      plan_trajectory{'' if attempt == 1 else ' from the measured pose'}: "
            f"{plan.message}"
        )
        say(
            f"      {len(t_plan)} waypoints over {t_plan[-1]:.1f} s, predicted max |force| "
            f"{np.abs(F_plan).max():.1f} N (f_max {force_max:.1f} N)"
        )
        say(f"[4/5] trajectory: {client.send_trajectory(trajectory)}")
        recorder.restart()
        if attempt == 1:
            whole.restart()
        say(f"      execute: {client.execute()}")
        if failure is not None:
            if attempt == 1:
                failure.arm()
            else:
                failure.mark("re-planned: executing")
        outcome = _follow(client, recorder.t0, t_plan, F_plan, T_goal)
        if failure is not None:
            failure.disarm()
        say(f"      execution: {outcome}")
        if outcome == "SUCCEEDED" or attempt == ATTEMPTS:
            break
        # a safety stop (e.g. the simulator's frames late on a busy machine): the driver holds and
        # waits for an explicit enable; do what an operator would, from where the legs stand
        why = client.diagnostic("leg_driver: safety").msg
        if failure is not None and failure.injected.is_set() and failure.held is None:
            failure.mark("safety stop")
        say(
            f"      the leg driver stopped ({why.message if why else 'no report'}); "
            "re-enabling and "
            f"re-planning from the measured pose, attempt {attempt + 1} of {ATTEMPTS}"
        )
        time.sleep(SETTLE)
        if failure is not None and failure.injected.is_set() and failure.held is None:
            failure.lock()

    time.sleep(SETTLE)
    measured_plates = pose_array_to_plates(
        client.plates.wait(time.monotonic() - SETTLE, TOPIC_WAIT, PLATES_TOPIC),
        num_sps,
        PLATES_TOPIC,
    )
    times, lengths, efforts = recorder.arrays()
    predicted = _interp(times, t_plan, F_plan)
    dp, da = _pose_error(measured_plates, planned_plates)
    ep, ea = _pose_error(measured_plates[-1], T_goal)
    leg_err = np.abs(lengths[-1] - L_plan[-1]).max()
    force_gap = np.abs(efforts - predicted)
    end_gap = np.abs(efforts[-1] - F_plan[-1]).max()
    reached = outcome == "SUCCEEDED" and dp <= POSITION_TOL and da <= ANGLE_TOL
    say("[5/5] summary")
    say(
        f"      execution {outcome} after {times[-1]:.1f} s (planned {t_plan[-1]:.1f} s); "
        f"{len(times)} joint states recorded"
        + (f"; attempt {attempt} of {ATTEMPTS}" if attempt > 1 else "")
    )
    say(
        f"      final plates vs planned: {1e3 * dp:.3f} mm, {math.degrees(da):.4f} deg "
        f"(tolerance {1e3 * POSITION_TOL:g} mm, {math.degrees(ANGLE_TOL):g} deg)"
    )
    say(
        f"      end effector vs goal: {1e3 * ep:.3f} mm, {math.degrees(ea):.4f} deg; "
        f"legs vs planned: {1e6 * leg_err:.1f} um; "
        f"end pose {np.round(transform_to_taa(measured_plates[-1]), 4).tolist()}"
    )
    say(
        f"      max |leg force|: measured {np.abs(efforts).max():.1f} N, "
        f"predicted {np.abs(F_plan).max():.1f} N; "
        f"load cells vs planned forces: at the goal {end_gap:.2f} N, along the motion "
        f"median {np.median(force_gap.max(axis=1)):.2f} N, max {force_gap.max():.1f} N "
        "(the actuators lag the plan)"
    )
    png = plot_execution(
        times,
        efforts,
        predicted,
        force_max,
        out / "forces.png",
        f"{outcome}: measured vs predicted leg forces "
        f"({len(t_plan)} waypoints, {t_plan[-1]:.1f} s)",
    )
    say(f"      plot: {png}")
    if identified is not None:
        say(
            f"      payload: identified {identified[0]:.3f} kg, true {unknown_payload:.3f} kg; "
            "planned and monitored with the identified payload"
        )
    if failure is not None:
        reached = reached and failure.held is not None
        say(_failure_summary(failure, lengths))
        t_all, L_all, F_all = whole.arrays()
        say(
            "      plot: "
            + str(
                plot_leg_failure(
                    t_all,
                    L_all,
                    F_all,
                    failure.index,
                    failure.events,
                    force_max,
                    out / "leg_failure.png",
                    failure.name,
                )
            )
        )
    say(f"      {'GOAL REACHED' if reached else 'GOAL NOT REACHED'}")
    return reached


LOCK_PLAN_TRIES = 3  # plans asked for until one carries the new lock (the planner hears it late)


def _plan_with_lock(client: StackClient, goal: np.ndarray, name: str, plan, trajectory):
    """A plan that keeps ``name`` locked: the planner takes the driver's latched set from
    /leg_driver/locked_legs, which may reach it just after the operator's request."""
    for _ in range(LOCK_PLAN_TRIES):
        if name in plan.values.get("locked_legs", ""):
            return plan, trajectory
        time.sleep(SETTLE)
        plan, trajectory = client.plan_trajectory(goal)
    raise StackError(f"the planner does not plan with {name} locked: {plan.values}")


def _failure_summary(failure: LegFailure, lengths: np.ndarray) -> str:
    if not failure.injected.is_set():
        return f"      {failure.name} did not fail: the motion ended before {failure.at:g} s"
    if failure.held is None:
        return f"      {failure.name} failed but was never locked"
    moved = abs(lengths[:, failure.index] - failure.held).max() if len(lengths) else math.nan
    return (
        f"      {failure.name} failed at {failure.at:g} s and was locked at {failure.held:.6f} m; "
        f"in the motion after it, it stayed within {1e6 * moved:.1f} um of that"
    )


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m assembler_ros.main_job", description=__doc__.splitlines()[0]
    )
    p.add_argument(
        "--goal",
        type=float,
        nargs=6,
        default=list(BENT_OVER_GOAL),
        metavar=("X", "Y", "Z", "RX", "RY", "RZ"),
        help="end-effector goal (default: bent over)",
    )
    p.add_argument("--method", choices=values(Method), default=Method.TRUST.value)
    p.add_argument(
        "--out", type=Path, default=Path("main_job"), help="folder for forces.png and nodes.log"
    )
    p.add_argument(
        "--fail-leg",
        metavar="NAME",
        help="stick this leg (sp<i>_leg<j>) in the simulator during the first motion",
    )
    p.add_argument(
        "--at", type=float, default=8.0, metavar="T", help="s into the first motion (default 8)"
    )
    p.add_argument(
        "--unknown-payload",
        type=float,
        metavar="KG",
        help="the simulated robot carries this payload instead of the configured one: "
        "identify it, then do the task",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    goal = finite_array(args.goal)
    if goal is None:
        print(f"main_job: error: --goal needs 6 finite numbers, got {args.goal}", file=sys.stderr)
        return 2
    if args.fail_leg is not None and args.fail_leg not in LEG_NAMES:
        print(f"main_job: error: --fail-leg: unknown leg {args.fail_leg!r}", file=sys.stderr)
        return 2
    if not (math.isfinite(args.at) and args.at > 0):
        print(f"main_job: error: --at needs a finite time > 0 s, got {args.at}", file=sys.stderr)
        return 2
    if args.unknown_payload is not None and not (
        math.isfinite(args.unknown_payload) and args.unknown_payload >= 0
    ):
        print(
            f"main_job: error: --unknown-payload needs a finite mass >= 0 kg, "
            f"got {args.unknown_payload}",
            file=sys.stderr,
        )
        return 2
    fail = None if args.fail_leg is None else (args.fail_leg, args.at)
    config = load_config()
    args.out.mkdir(parents=True, exist_ok=True)
    extra = {"planner": (("method", args.method),)}
    if args.unknown_payload is not None:  # a double parameter: written with its decimal point
        extra["leg_driver"] = (("simulate_payload_mass", repr(float(args.unknown_payload))),)
    specs = [
        dataclasses.replace(s, overrides=s.overrides + extra.get(s.name, ()))
        for s in launch.stack("sim", launch.packaged_config_dir())
    ]
    log = open(args.out / "nodes.log", "w")
    stack = launch.Launch(specs, out=log)
    client = None
    ok = False
    try:
        say(f"starting the simulated Assembler (node output: {args.out / 'nodes.log'})")
        stack.start()
        client = StackClient("main_job")
        ok = run_job(
            client, goal, config.num_sps, config.force_max, args.out, fail, args.unknown_payload
        )
    except StackError as e:
        say(f"main_job: error: {e}")
    except KeyboardInterrupt:
        say("main_job: interrupted")
    finally:
        if client is not None:
            client.close()
        codes = stack.stop()
        log.close()
        say(
            f"stack stopped: {', '.join(f'{n} exit {rc}' for n, rc in codes.items())}; "
            f"{_safe_stop_line(args.out / 'nodes.log')}"
        )
    return 0 if ok else 1


def _safe_stop_line(log: Path) -> str:
    lines = [ln for ln in log.read_text().splitlines() if "safe stop" in ln]
    return lines[-1].split("] ", 1)[-1] if lines else "no safe-stop report from the leg driver"


if __name__ == "__main__":
    sys.exit(main())
