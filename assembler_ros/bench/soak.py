"""``assembler bench soak``: random motions of the simulated robot, every safety stop counted.

Two workloads:

- **stack** (default): the simulated stack as main_job starts it (``launch.stack("sim")``:
  leg driver with its simulator process, state node, planner; one process each, on a ROS
  domain and CAN channel of the run's own), driven through a StackClient: ``-n`` motions,
  each the planner's trajectory (``/planner/plan_trajectory``, its ``--method``) from the
  measured pose to the force-optimal pose of a random goal: the end effector of a random
  valid stack whose legs lie within GOAL_SPREAD of the rest lengths (seeded), a few seconds
  of motion away.
- **driver** (``--driver-only``): no ROS: a LegDriver in this process with the simulator
  in this process too (``inprocess``: python-can's virtual bus, one GIL) or in its own
  (``process``: the ipc bus), each variant of ``--sim`` on the same motions (linear leg
  moves between the same random valid stacks), alternating in ``--rounds`` blocks, with a
  CPU load alongside (``--load thread``: a busy Python thread in this process; ``numpy``:
  a numpy loop in another process). It adds the age of the oldest leg's feedback that the
  driver's safety monitor judges every cycle (p50 / p99 / max; the limit is 30 ms).

Per motion: safety stops by cause (staleness, path tolerance, guard, other), the goal's
end (an abort), the final error (max |measured - planned final| leg length, mm), the max
commanded speed (``/leg_driver/setpoints``, or the driver's snapshots) against
velocity_max, and the stroke margin (least distance of any measured length to
[length_min, length_max], mm). Writes ``motions.jsonl`` (one raw row per motion, as it
ends) and ``summary.md`` (command, machine, wall time, per-motion table, totals, targets:
no stop at all, as nothing is faulty, and every final error below 0.01 mm) under ``--out``.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import dataclasses
import json
import math
import os
import random
import re
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path
from typing import Any, Callable, Iterator

import can
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from sensor_msgs.msg import JointState

from assembler_ros import launch
from assembler_ros.bench import machine_line
from assembler_ros.can.legs import LEG_NAMES, NUM_LEGS
from assembler_ros.client import StackClient, StackError
from assembler_ros.core.chain import compose
from assembler_ros.core.config import AssemblerConfig, load_config
from assembler_ros.core.fk import chain_forward_kinematics
from assembler_ros.core.kinematics import kinematic_violations
from assembler_ros.core.methods import Method, values
from assembler_ros.core.statics import leg_forces
from assembler_ros.core.transforms import transform_to_taa
from assembler_ros.driver.config import driver_config
from assembler_ros.driver.control import LegDriver
from assembler_ros.driver.goals import TERMINAL, GoalState
from assembler_ros.driver.trajectory import TrajectoryPoint
from assembler_ros.nodes.common import STATE_QOS, level_name
from assembler_ros.sim.process import IPC_INTERFACE, SimProcess
from assembler_ros.sim.simulator import Simulator, rest_lengths

DEFAULT_OUT = "bench/results/soak"
# m: driver mode's stacks' legs lie within this of the rest lengths (<= 3 s apart)
LEG_SPREAD = 0.03
# m: the same for the stack's goals (their force-optimal poses lie some 2-10 s apart)
GOAL_SPREAD = 0.01
DRAW_TRIES = 1000  # leg draws for one valid stack
# of force_max: a goal stack's largest leg force (the load cells' limit is force_max)
FORCE_MARGIN = 0.8
PATH_SAMPLES = 8  # stacks checked along a straight leg-space move (driver mode)
PLAN_TRIES = 5  # goals tried for one motion before it counts as a planning failure
FINAL_ERROR_TARGET = 1e-5  # m (0.01 mm)
SPEED_FRACTION = 0.8  # of velocity_max, driver mode's linear moves
SETTLE = 0.3  # s after a motion's end before its final lengths are read
HOLD = 0.5  # s of hold after each motion in driver mode (the stack plans meanwhile)
POLL = 0.02  # s between driver snapshots in driver mode
READY = 90.0  # s for the stack to come up on a loaded machine
ENABLE_TRIES = 3  # enables tried before a motion; a refusal counts as a stop already seen
ENABLE_RETRY_PAUSE = 0.2  # s between enables, for a refused one's cause to clear
MOTION_OVERRUN = 1.1  # x a motion's planned duration it may take to end ...
MOTION_MARGIN = 10.0  # s ... plus this
FEEDBACK_WAIT = 5.0  # s for every leg's feedback before an enable in driver mode
BUSY_JOIN = 5.0  # s for the busy thread to exit
BUSY_LIVE = 20000  # objects the busy thread keeps alive: gc passes walk them, as a real heap's
CAUSES = ("staleness", "path tolerance", "guard", "contact", "other")
#: the state node's load-cell checks: a report of these above OK during a normal motion is a flag
MONITORS = ("state: load cells", "state: contact")
STALENESS = re.compile(
    r"ms old \(limit \d+ ms\)|^no (feedback|load-cell data|actuator status) received"
)
NUMPY_LOOP = (
    "import os, numpy as np\n"  # one core busy until the bench ends (or dies)
    "parent, a = os.getppid(), np.random.default_rng(0).random((200, 200))\n"
    "while os.getppid() == parent:\n"
    "    a = a @ a\n"
    "    a /= np.abs(a).max()\n"
)


def cause(text: str) -> str:
    """The stop cause a driver latch text names (one of CAUSES)."""
    if STALENESS.search(text):
        return "staleness"
    if text.startswith("path tolerance:"):
        return "path tolerance"
    if text.startswith("setpoint guard"):
        return "guard"
    if "contact:" in text:
        return "contact"
    return "other"


class Goals:
    """Random valid stacks near rest (seeded), no leg force beyond FORCE_MARGIN x force_max."""

    def __init__(self, config: AssemblerConfig, seed, spread: float):
        self.config = config
        self.rng = np.random.default_rng(seed)
        self.rest = rest_lengths(config)
        self.spread = spread  # m, each leg's from rest

    def draw(self, start: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(24,) leg lengths m and the (6,) TAA end-effector pose of one; with ``start`` (24,) m,
        the straight leg-space move from there is such a stack at PATH_SAMPLES points too."""
        for _ in range(DRAW_TRIES):
            legs = self.rest + self.rng.uniform(-self.spread, self.spread, NUM_LEGS)
            along = (
                []
                if start is None
                else [start + s * (legs - start) for s in np.linspace(0, 1, PATH_SAMPLES)]
            )
            plates = [self._plates(L) for L in [*along, legs]]
            end = plates[-1]
            if end is not None and all(p is not None for p in plates):
                return legs, transform_to_taa(end[-1])
        raise RuntimeError(
            f"bench soak: no valid stack in {DRAW_TRIES} draws within {self.spread} m of rest"
        )

    def _plates(self, legs: np.ndarray) -> np.ndarray | None:
        """The (N + 1, 4, 4) stack of (24,) leg lengths if it is valid and within the force
        margin."""
        c = self.config
        fk = chain_forward_kinematics(c.sps, legs.reshape(c.num_sps, -1))
        if not all(r.ok for r in fk):
            return None
        plates = compose(np.array([r.T_bottom_top for r in fk]))
        if (
            kinematic_violations(c, plates)
            or np.max(np.abs(leg_forces(c, plates))) > FORCE_MARGIN * c.force_max
        ):
            return None
        return plates


class Trace:
    """What one motion did, fed while it runs: measured lengths, commanded velocities, latch
    texts. ``latched``: the driver's latch when the motion began (counted before, not again)."""

    def __init__(self, config: AssemblerConfig, latched: str = ""):
        self.bounds = config.length_min, config.length_max
        self.margin = math.inf  # m
        self.speed = 0.0  # m/s
        self.stops: list[dict[str, str]] = []
        self.latched = latched
        self.flags: list[dict[str, str]] = []  # state-node load-cell reports above OK

    def lengths(self, lengths: np.ndarray) -> None:
        self.margin = min(
            self.margin,
            float(np.min(np.minimum(lengths - self.bounds[0], self.bounds[1] - lengths))),
        )

    def velocities(self, velocities: np.ndarray) -> None:
        self.speed = max(self.speed, float(np.max(np.abs(velocities))))

    def latch(self, text: str) -> None:
        """The driver's latch now ("" when none): each new one is a stop."""
        if text and text != self.latched:
            self.stops.append({"cause": cause(text), "text": text})
        self.latched = text

    def flag(self, name: str, level: str, message: str) -> None:
        """A monitor's report above OK (each new message once)."""
        if not self.flags or self.flags[-1]["message"] != message:
            self.flags.append({"monitor": name, "level": level, "message": message})

    def row(self, status: str, final_error: float, velocity_max: float, **extra) -> dict[str, Any]:
        return {
            **extra,
            "status": status,
            "stops": self.stops,
            "flags": self.flags,
            "final_error_mm": _mm(final_error),
            "max_speed_mps": self.speed,
            "velocity_max_mps": velocity_max,
            "stroke_margin_mm": _mm(self.margin),
        }


def cpu_steal() -> float:
    """s of CPU time the hypervisor took from this machine's vCPUs since boot (/proc/stat)."""
    return int(Path("/proc/stat").read_text().split()[8]) / os.sysconf("SC_CLK_TCK")


def _mm(m: float) -> float | None:
    return 1e3 * m if math.isfinite(m) else None


# == summary (pure: rows in, numbers and lines out) ====================================


def totals(rows: list[dict]) -> dict[str, Any]:
    """Counts and extremes of motion rows (one group: a run, or one variant)."""
    errors = [r["final_error_mm"] for r in rows if r["final_error_mm"] is not None]
    margins = [r["stroke_margin_mm"] for r in rows if r["stroke_margin_mm"] is not None]
    return {
        "motions": len(rows),
        "succeeded": sum(r["status"] == "SUCCEEDED" for r in rows),
        "aborted": sum(r["status"] == "ABORTED" for r in rows),
        "stops": {c: sum(s["cause"] == c for r in rows for s in r["stops"]) for c in CAUSES},
        "flags": sum(len(r.get("flags", [])) for r in rows),
        "final_error_mm_max": max(errors, default=None),
        "unmeasured": len(rows) - len(errors),
        "max_speed_mps": max((r["max_speed_mps"] for r in rows), default=0.0),
        "velocity_max_mps": rows[0]["velocity_max_mps"] if rows else None,
        "stroke_margin_mm_min": min(margins, default=None),
    }


def verdicts(t: dict[str, Any], monitored: bool = False) -> list[str]:
    """The soak's targets on totals: no stop, every final error below 0.01 mm; and the speed;
    ``monitored`` (a run with the state node): no load-cell flag either."""
    stops = sum(t["stops"].values())
    error, target = t["final_error_mm_max"], 1e3 * FINAL_ERROR_TARGET
    errors_ok = error is not None and error < target and t["unmeasured"] == 0
    speed_ok = t["velocity_max_mps"] is not None and t["max_speed_mps"] <= t["velocity_max_mps"]
    flags = [
        f"- no load-cell flag (state node: {', '.join(MONITORS)}) in {t['motions']} motions: "
        f"{'met' if t['flags'] == 0 else 'MISSED'} ({t['flags']} flags)"
    ]
    return flags * monitored + [
        f"- no spurious stop in {t['motions']} motions: {'met' if stops == 0 else 'MISSED'} "
        f"({stops} stops: "
        + ", ".join(f"{c} {n}" for c, n in t["stops"].items())
        + f"; {t['aborted']} aborted)",
        f"- every final error below {target:g} mm: {'met' if errors_ok else 'MISSED'} (max "
        f"{_fmt(error, 4)} mm"
        + (f"; {t['unmeasured']} motions not measured" if t["unmeasured"] else "")
        + ")",
        f"- commanded speed within velocity_max: {'met' if speed_ok else 'MISSED'} (max "
        f"{t['max_speed_mps']:.5f} m/s of {t['velocity_max_mps']} m/s)",
    ]


def _fmt(value: float | None, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def motion_table(rows: list[dict]) -> list[str]:
    out = [
        "| motion | variant | status | stops | load-cell flags | final error mm | max speed m/s | "
        "stroke margin mm | feedback age "
        "p50 / p99 / max ms |",
        "|" + " --- |" * 9,
    ]
    for r in rows:
        ages = r.get("ages_ms")
        out.append(
            f"| {r['motion']} | {r.get('variant', 'stack')} | {r['status']} | "
            + ("; ".join(f"{s['cause']}: {s['text']}" for s in r["stops"]) or "0")
            + " | "
            + ("; ".join(f"{f['level']} {f['message']}" for f in r.get("flags", [])) or "0")
            + f" | "
            f"{_fmt(r['final_error_mm'], 4)} | {r['max_speed_mps']:.5f} | "
            f"{_fmt(r['stroke_margin_mm'], 2)} | "
            + (f"{ages['p50']:.1f} / {ages['p99']:.1f} / {ages['max']:.1f}" if ages else "-")
            + " |"
        )
    return out


def age_stats(ages: np.ndarray) -> dict[str, float]:
    """p50 / p99 / max ms and count of ages (s)."""
    if not ages.size:
        return {"n": 0, "p50": math.nan, "p99": math.nan, "max": math.nan}
    return {
        "n": int(ages.size),
        "p50": 1e3 * float(np.percentile(ages, 50)),
        "p99": 1e3 * float(np.percentile(ages, 99)),
        "max": 1e3 * float(ages.max()),
    }


def totals_table(groups: dict[str, list[dict]], ages: dict[str, np.ndarray]) -> list[str]:
    out = [
        "| variant | motions | succeeded | aborted | "
        + " | ".join(f"stops: {c}" for c in CAUSES)
        + " | max final error mm | max speed m/s | min stroke margin mm | "
        "feedback age p50 / p99 / max ms "
        "(cycles) |",
        "|" + " --- |" * (8 + len(CAUSES)),
    ]
    for name, rows in groups.items():
        t = totals(rows)
        a = age_stats(ages[name]) if name in ages else None
        out.append(
            f"| {name} | {t['motions']} | {t['succeeded']} | {t['aborted']} | "
            + " | ".join(str(t["stops"][c]) for c in CAUSES)
            + f" | {_fmt(t['final_error_mm_max'], 4)} | "
            f"{t['max_speed_mps']:.5f} | {_fmt(t['stroke_margin_mm_min'], 2)} | "
            + (f"{a['p50']:.2f} / {a['p99']:.2f} / {a['max']:.2f} ({a['n']})" if a else "-")
            + " |"
        )
    return out


# == stack workload ====================================================================


class StackRecorder:
    """Feeds the current motion's Trace from /joint_states, /leg_driver/setpoints and the
    driver's latch on /diagnostics (the client's executor thread); keeps the last lengths."""

    def __init__(self, client: StackClient, config: AssemblerConfig):
        self.trace = Trace(config)
        self.lengths: dict[str, float] = {}
        n = client.node
        n.create_subscription(JointState, "/joint_states", self._on_joints, STATE_QOS)
        n.create_subscription(JointState, "/leg_driver/setpoints", self._on_setpoints, STATE_QOS)
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, STATE_QOS)

    def _on_joints(self, msg) -> None:
        self.lengths = dict(zip(msg.name, msg.position))
        self.trace.lengths(np.array(msg.position))

    def _on_setpoints(self, msg) -> None:
        self.trace.velocities(np.array(msg.velocity))

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            if status.name == "leg_driver: safety":
                self.trace.latch(
                    next((kv.value for kv in status.values if kv.key == "latched"), "")
                )
            elif status.name in MONITORS and status.level != DiagnosticStatus.OK:
                self.trace.flag(status.name, level_name(status.level), status.message)


def _goal_state(client: StackClient, goal_id: str) -> int:
    msg = client.driver_status.msg
    return next(
        (
            s.status
            for s in (msg.status_list if msg else [])
            if str(uuid.UUID(bytes=bytes(s.goal_info.goal_id.uuid))) == goal_id
        ),
        GoalState.ACCEPTED,
    )


def _wait(predicate: Callable[[], Any], timeout: float) -> Any:
    deadline = time.monotonic() + timeout
    while not (value := predicate()) and time.monotonic() < deadline:
        time.sleep(POLL)
    return value


def _enable(enable: Callable[[], str]) -> None:
    """Enable (``enable()``: "" or why it was refused); ENABLE_TRIES tries, as a stale first
    sample after a stop is refused, as it must be."""
    for _ in range(ENABLE_TRIES):
        if not (refused := enable()):
            return
        time.sleep(ENABLE_RETRY_PAUSE)
    raise RuntimeError(f"bench soak: enable refused {ENABLE_TRIES} times: {refused}")


def stack_motion(
    client: StackClient, rec: StackRecorder, goals: Goals, config: AssemblerConfig, k: int
) -> dict[str, Any]:
    """One planned motion on the stack; its row."""
    rec.trace = trace = Trace(config, rec.trace.latched)
    t0 = time.monotonic()

    def enable() -> str:
        try:
            client.enable(True)
            return ""
        except StackError as e:
            return str(e)

    _enable(enable)
    failures = []
    for _ in range(PLAN_TRIES):
        _, goal = goals.draw()
        try:
            plan, trajectory = client.plan_trajectory(goal)
            break
        except StackError as e:
            failures.append(str(e))
    else:
        return trace.row(
            "PLAN FAILED",
            math.nan,
            config.velocity_max,
            motion=k,
            plan_failures=failures,
            seconds=time.monotonic() - t0,
        )
    t = trajectory.points[-1].time_from_start
    duration = t.sec + 1e-9 * t.nanosec
    try:
        # the reply reads "accepted as goal <uuid>"
        goal_id = client.send_trajectory(trajectory).rsplit(" ", 1)[1]
        client.execute()
        state = _wait(
            lambda: (s := _goal_state(client, goal_id)) in TERMINAL and s,
            MOTION_OVERRUN * duration + MOTION_MARGIN,
        )
        status = GoalState(state).name if state else "TIMED OUT"
    except StackError as e:
        status = f"NOT RUN: {e}"
    time.sleep(SETTLE)
    measured = rec.lengths
    final = dict(zip(trajectory.joint_names, trajectory.points[-1].positions))
    error = max(abs(measured[n] - final[n]) for n in final) if status == "SUCCEEDED" else math.nan
    return trace.row(
        status,
        error,
        config.velocity_max,
        motion=k,
        goal=np.round(goal, 6).tolist(),
        plan=plan.message,
        waypoints=len(trajectory.points),
        planned_s=duration,
        plan_failures=failures,
        seconds=time.monotonic() - t0,
    )


@contextlib.contextmanager
def sim_stack(
    method: str, log_path: Path, name: str, driver: tuple[tuple[str, str], ...] = ()
) -> Iterator[tuple[launch.Launch, StackClient]]:
    """The simulated stack as main_job starts it, on a ROS domain and CAN channel of its own
    (the planner with ``method``, the leg driver with the extra ``driver`` parameters), its
    output to ``log_path``, and a ready client ``name``; stopped on exit."""
    extra = {"planner": (("method", method),), "leg_driver": driver}
    specs = [
        dataclasses.replace(s, overrides=s.overrides + extra.get(s.name, ()))
        for s in launch.stack(
            "sim", launch.packaged_config_dir(), channel=f"{name}-{uuid.uuid4().hex[:8]}"
        )
    ]
    saved = os.environ.get("ROS_DOMAIN_ID")
    # the client's and, inherited, the nodes'
    os.environ["ROS_DOMAIN_ID"] = str(random.randint(1, 100))
    with open(log_path, "w") as log:
        stack = launch.Launch(specs, out=log)
        client = None
        try:
            stack.start()
            client = StackClient(name)
            client.wait_ready(READY)
            yield stack, client
        finally:
            if client is not None:
                client.close()
            stack.stop()
            os.environ.pop("ROS_DOMAIN_ID")
            os.environ.update({} if saved is None else {"ROS_DOMAIN_ID": saved})


def run_stack(args, config: AssemblerConfig, sink: Callable[[dict], None]) -> list[dict]:
    goals, rows = Goals(config, args.seed, GOAL_SPREAD), []
    log = Path(args.out) / "nodes.log"
    with sim_stack(args.method, log, "bench_soak") as (stack, client):
        rec = StackRecorder(client, config)
        for k in range(args.n):
            rows.append(stack_motion(client, rec, goals, config, k))
            sink(rows[-1])
            if stack.exited():
                raise RuntimeError(f"bench soak: {stack.exited()} exited (see {log})")
    return rows


# == driver workload ===================================================================


class AgeDriver(LegDriver):
    """A LegDriver that records, every cycle, the age (s) of the oldest leg's latest feedback
    or load-cell frame, which its safety monitor is about to judge (STALE_CYCLES periods)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.ages: list[float] = []  # list.append is atomic: the bench thread reads slices

    def _cycle(self, now: float) -> None:
        m = self._meas
        self.ages.append(
            max(float(np.max(m.ages("feedback", now))), float(np.max(m.ages("load_cell", now))))
        )
        super()._cycle(now)


class DriverRig:
    """An AgeDriver in this process and the simulator of ``variant`` on a fresh channel."""

    def __init__(self, variant: str, config: AssemblerConfig):
        channel = f"soak-{uuid.uuid4().hex[:8]}"
        interface = IPC_INTERFACE if variant == "process" else "virtual"
        settings = driver_config({"interface": interface, "channel": channel}, config)
        bus = can.Bus(interface=interface, channel=channel)
        self.sim = (
            SimProcess(channel, config)
            if variant == "process"
            else Simulator.open("virtual", channel, config)
        )
        # the driver's start collects and freezes the heap, holding the GIL: before an
        # in-process simulator runs (as the leg_driver node did)
        self.driver = AgeDriver(settings, bus, owns_bus=True)
        self.driver.start()
        if isinstance(self.sim, Simulator):
            self.sim.start()

    def enable(self) -> str:
        """ "" once enabled, else why not."""
        if not _wait(lambda: np.all(np.isfinite(self.driver.snapshot().forces)), FEEDBACK_WAIT):
            return f"no complete feedback within {FEEDBACK_WAIT:g} s"
        result = self.driver.enable(True)
        return "" if result.ok else result.message

    def close(self) -> None:
        self.driver.safe_stop()
        self.driver.close()
        self.sim.close()


def driver_motion(
    rig: DriverRig, goal: np.ndarray, trace: Trace, config: AssemblerConfig
) -> tuple[dict, np.ndarray]:
    """One linear leg move to ``goal`` (24,) m and HOLD s at rest, fed to ``trace``; its row and
    the ages (s) judged meanwhile."""
    d = rig.driver
    latch = d.snapshot().latch  # a stop after the last motion's last poll
    trace.latch(latch.text if latch else "")
    _enable(rig.enable)
    first, steal = len(d.ages), cpu_steal()
    start = d.snapshot().positions
    duration = float(np.max(np.abs(goal - start))) / (SPEED_FRACTION * config.velocity_max)
    result = d.submit(
        LEG_NAMES, [TrajectoryPoint(0.0, start.tolist()), TrajectoryPoint(duration, goal.tolist())]
    )
    if result.ok:
        result = d.execute()
    end = time.monotonic() + (1.1 * duration + 10.0 if result.ok else 0.0)
    status = "TIMED OUT" if result.ok else f"NOT RUN: {result.message}"
    hold_until = math.inf
    while time.monotonic() < min(end, hold_until):
        snap = d.snapshot()
        trace.lengths(snap.positions)
        trace.latch(snap.latch.text if snap.latch else "")
        if snap.setpoint_velocities is not None:
            trace.velocities(snap.setpoint_velocities)
        if hold_until == math.inf and snap.goals[-1].state not in (
            GoalState.ACCEPTED,
            GoalState.EXECUTING,
        ):
            status, hold_until = snap.goals[-1].state.name, time.monotonic() + HOLD
        time.sleep(POLL)
    snap = d.snapshot()
    error = float(np.max(np.abs(snap.positions - goal))) if status == "SUCCEEDED" else math.nan
    ages = np.array(d.ages[first:])
    return trace.row(
        status,
        error,
        config.velocity_max,
        planned_s=duration,
        ages_ms=age_stats(ages),
        steal_s=cpu_steal() - steal,
    ), ages


class BusyThread(threading.Thread):
    """Pure-Python work on a thread of this process: it contends for the GIL (CPython hands
    it over every switch interval) and allocates, so gc passes run, as a busy executor's."""

    def __init__(self):
        super().__init__(name="soak-busy", daemon=True)
        self.done = threading.Event()

    def run(self) -> None:
        keep: collections.deque = collections.deque(maxlen=BUSY_LIVE)
        while not self.done.is_set():
            keep.append({"k": list(range(16))})


class Load:
    """``with Load(kinds)``: the CPU load of ``--load`` while the block runs."""

    def __init__(self, kinds: list[str]):
        self.kinds = kinds

    def __enter__(self) -> "Load":
        self.thread = BusyThread() if "thread" in self.kinds else None
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
        self.process = (
            subprocess.Popen([sys.executable, "-c", NUMPY_LOOP], env=env)
            if "numpy" in self.kinds
            else None
        )
        if self.thread is not None:
            self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        if self.thread is not None:
            self.thread.done.set()
            self.thread.join(BUSY_JOIN)
        if self.process is not None:
            self.process.kill()
            self.process.wait()


def run_driver(
    args, config: AssemblerConfig, sink: Callable[[dict], None]
) -> tuple[list[dict], dict]:
    """Every variant of ``args.sim`` on the same motions, alternating by round; rows and ages
    (s) per variant."""
    rows: list[dict] = []
    ages: dict[str, list[np.ndarray]] = {v: [] for v in args.sim}
    blocks = np.array_split(np.arange(args.n), args.rounds)
    with Load(args.load):
        for r, block in enumerate(blocks):
            goals, legs = Goals(config, [args.seed, r], LEG_SPREAD), [rest_lengths(config)]
            # drawn before the motions: no planning in the driver's process meanwhile
            for _ in block:
                legs.append(goals.draw(legs[-1])[0])
            # ABBA: neither variant always first
            for variant in args.sim if r % 2 == 0 else args.sim[::-1]:
                rig, latched = DriverRig(variant, config), ""
                try:
                    for k, goal in zip(block, legs[1:]):
                        trace = Trace(config, latched)
                        row, judged = driver_motion(rig, goal, trace, config)
                        latched = trace.latched
                        rows.append(
                            {
                                "motion": int(k),
                                "variant": variant,
                                "round": r,
                                "realtime": rig.driver.snapshot().counters.get("realtime", 0),
                                **row,
                            }
                        )
                        ages[variant].append(judged)
                        sink(rows[-1])
                finally:
                    rig.close()
    return rows, {v: np.concatenate(a) if a else np.zeros(0) for v, a in ages.items()}


# == command line =======================================================================


def document(
    args, command: str, header: str, rows: list[dict], ages: dict[str, np.ndarray]
) -> list[str]:
    groups = collections.defaultdict(list)
    for r in rows:
        groups[r.get("variant", "stack")].append(r)
    if args.driver_only:
        what = (
            "Driver only (no ROS): a LegDriver (100 Hz, SCHED_FIFO 50 if allowed) in this "
            "process with the simulator in this process (`inprocess`, python-can's virtual bus) "
            f"or its own (`process`, the ipc bus), {args.n} motions per variant in {args.rounds} "
            "rounds of fresh driver and simulator, alternating ABBA, the same motions for both "
            f"(linear leg moves at {SPEED_FRACTION} x velocity_max between random valid stacks "
            f"within {1e3 * LEG_SPREAD:g} mm of the rest lengths per leg, seed {args.seed}, "
            f"{HOLD:g} s of hold after each). Load: {', '.join(args.load) or 'none'} (thread: a "
            f"busy Python thread in the driver's process keeping {BUSY_LIVE} objects alive; "
            "numpy: a 200 x 200 matmul loop in another process). Feedback age: what the monitor "
            "judges every cycle, the oldest leg's latest feedback or load-cell frame "
            "(limit 30 ms)."
        )
    else:
        what = (
            'The simulated stack (`launch.stack("sim")`: leg_driver with its simulator process, '
            f"state, planner with method `{args.method}`; own ROS domain and channel), {args.n} "
            "motions: each the planner's trajectory from the measured pose to the force-optimal "
            "pose of a random goal (end effector of a random valid stack within "
            f"{1e3 * GOAL_SPREAD:g} mm of the rest lengths per leg, seed {args.seed}), after an "
            "enable. Speeds: `/leg_driver/setpoints` velocities; lengths: `/joint_states`; "
            "stops: the driver's latch on `/diagnostics`."
        )
    lines = [
        "# Soak: random motions of the simulated robot, every stop counted",
        "",
        f"Command: `{command}`",
        "",
        header,
        "",
        what,
        "",
        "## Totals",
        "",
        *totals_table(groups, ages),
        "",
        "## Targets",
        "",
    ]
    for name, group in groups.items():
        lines += ([f"{name}:"] if len(groups) > 1 else []) + verdicts(
            totals(group), not args.driver_only
        )
    return lines + ["", "## Motions", "", *motion_table(rows), ""]


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="assembler bench soak", description=__doc__.splitlines()[0])
    p.add_argument(
        "-n", type=int, default=50, help="motions (per variant with --driver-only; default 50)"
    )
    p.add_argument("--seed", type=int, default=1, help="goal seed (default 1)")
    p.add_argument(
        "--method", choices=values(Method), default=Method.AUTO.value, help="the planner's (stack)"
    )
    p.add_argument(
        "--driver-only",
        action="store_true",
        help="no ROS: LegDriver + simulator in this process, the simulator as --sim",
    )
    p.add_argument(
        "--sim",
        nargs="+",
        choices=("inprocess", "process"),
        default=["inprocess", "process"],
        help="simulator variants, --driver-only (default both)",
    )
    p.add_argument(
        "--rounds", type=int, default=5, help="blocks the variants alternate in (default 5)"
    )
    p.add_argument(
        "--load",
        nargs="*",
        choices=("thread", "numpy"),
        default=[],
        help="CPU load alongside: thread (--driver-only) and/or numpy",
    )
    p.add_argument(
        "--out",
        default=DEFAULT_OUT,
        help=f"folder for motions.jsonl and summary.md ({DEFAULT_OUT})",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    p = parser()
    argv = sys.argv[1:] if argv is None else argv
    args = p.parse_args(argv)
    for bad, text in (
        (args.n < 1, f"-n: need at least 1 motion, got {args.n}"),
        (
            args.driver_only and not 1 <= args.rounds <= args.n,
            f"--rounds: need 1 .. n = {args.n}, got {args.rounds}",
        ),
        (
            not args.driver_only and "thread" in args.load,
            "--load thread needs --driver-only "
            "(the stack's driver runs in the leg_driver process)",
        ),
        (len(set(args.sim)) != len(args.sim), f"--sim: each variant once, got {args.sim}"),
    ):
        if bad:
            p.error(text)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    command = "assembler bench soak " + " ".join(argv)
    config, load_before, wall0 = load_config(), os.getloadavg(), time.monotonic()
    with open(out / "motions.jsonl", "w") as jsonl:

        def sink(row: dict) -> None:
            jsonl.write(json.dumps(row) + "\n")
            jsonl.flush()
            print(
                f"bench soak: motion {row['motion']} {row.get('variant', '')} {row['status']}, "
                f"{len(row['stops'])} stops",
                file=sys.stderr,
                flush=True,
            )

        if args.driver_only:
            rows, ages = run_driver(args, config, sink)
        else:
            rows, ages = run_stack(args, config, sink), {}
    wall = time.monotonic() - wall0
    doc = document(args, command, machine_line(load_before, f"{wall:.0f} s wall"), rows, ages)
    (out / "summary.md").write_text("\n".join(doc))
    print(
        "\n".join(
            line
            for line in doc
            if line.startswith(("|", "-", "#", "stack", "inprocess", "process"))
        )
    )
    print(f"bench soak: wrote {out / 'motions.jsonl'} and {out / 'summary.md'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
