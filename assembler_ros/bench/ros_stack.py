"""``python -m assembler_ros.bench.ros_stack``: latencies of the ROS 2 stack over DDS.

Each part starts the nodes it needs as deployed (``assembler_ros.launch``) and talks to them
through a StackClient, on a ROS domain picked for the run: 1. ``/planner/plan_pose`` round
trip (target p50 <= 100 ms); 2. the state node fed JointStates at each of ``--rates``
(target >= 100 Hz, <= 2 ms), each rate then the same for ``bench.relay`` (the floor: no
FK); 3. CAN feedback -> /state/plates with the leg driver (``simulate:=true``). Prints the
tables, writes ``results.md`` with command, machine, load.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import os
import random
import re
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import IO, Any, Callable

import numpy as np
import yaml
from action_msgs.msg import GoalStatus
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseArray
from nav_msgs.srv import GetPlan
from rclpy.utilities import get_rmw_implementation_identifier
from sensor_msgs.msg import JointState

from assembler_ros.bench import machine_line, write_results
from assembler_ros.can.legs import LEG_NAMES
from assembler_ros.client import StackClient, StackError, pose_stamped
from assembler_ros.core.chain import compose
from assembler_ros.core.config import load_config
from assembler_ros.core.datasets import generate
from assembler_ros.core.kinematics import chain_leg_lengths, kinematic_violations
from assembler_ros.core.statics import leg_forces
from assembler_ros.core.transforms import make_transform, rotvec_to_matrix, taa_to_transform
from assembler_ros.launch import Launch, NodeSpec, packaged_config_dir, stack
from assembler_ros.nodes.common import STATE_QOS
from assembler_ros.nodes.conversions import linear_leg_move

DEFAULT_OUT = "bench/results/ros_stack"
PLAN_P50_TARGET = 0.100  # s, plan_pose round trip p50
STATE_RATE_TARGET = 100.0  # Hz the state node must keep up with
STATE_LATENCY_TARGET = 2e-3  # s, JointState -> /state/plates at that rate (judged on p99)
KEEP_UP = 0.99  # share of the JointStates that must come back as plates to count as kept up
REFUSED_REQUESTS = 20  # plan_pose requests refused before solving (frame_id "map")
SWEEP = 0.01  # m, each leg's back-and-forth amplitude in the end-to-end part
# s and stacks of one cycle of the motion fed to the state node
MOTION_PERIOD, MOTION_SAMPLES = 4.0, 1000
STARTUP_TIMEOUT = 90.0  # s for a node process to come up (imports, CasADi) on a loaded machine
WARMUP, DRAIN = 1.0, 0.5  # s of traffic before a measured window, s after it for the last messages
WAIT_POLL = 0.01  # s between polls of a wait's predicate
PLATES_PAUSE = 0.05  # s between JointStates until the state node's first plates
FIRST_PLATES_WAIT = 10.0  # s for the state node's first /state/plates
ENABLE_RETRY_PAUSE = 0.2  # s after a refused enable before the next try
ENABLE_WAIT = 15.0  # s for the actuators to report enabled
MOVE_WAIT = 10.0  # s for one sweep to end
SPEED_FRACTION = 0.8  # of velocity_max, each end-to-end sweep's leg speed
MAX_ABORTS = 10  # sweeps the driver may abort (and be re-enabled) in one end-to-end run
RUNNING = (GoalStatus.STATUS_ACCEPTED, GoalStatus.STATUS_EXECUTING)


def _pct(values, q: float) -> float:
    return float(np.percentile(values, q)) if len(values) else float("nan")


def _ms(s: float) -> str:
    return "-" if not np.isfinite(s) else f"{1e3 * s:.2f}"


def _cpu_seconds(pid: int) -> float:
    """s of CPU a process has used (utime + stime of all its threads, /proc)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def sim_specs(*names: str) -> list[NodeSpec]:
    """Those nodes of the sim stack, as deployed."""
    return [s for s in stack("sim", packaged_config_dir()) if s.name in names]


def relay_spec() -> NodeSpec:
    """The relay (``bench.relay``) in the state node's place, with its parameters file."""
    (state,) = sim_specs("state")
    return dataclasses.replace(state, module="assembler_ros.bench.relay")


class Part:
    """``with Part(log, specs)``: those node processes started and a fresh StackClient
    (``client``; ``state_topics`` as StackClient's); on exit the client is closed and every
    node stopped."""

    def __init__(self, log: IO[str], specs: list[NodeSpec], state_topics: bool = True):
        self.log = log
        self.specs = {s.name: s for s in specs}
        self.launch = Launch(specs, out=log)
        self._state_topics = state_topics

    def __enter__(self) -> "Part":
        self.client = StackClient("bench_ros_stack", state_topics=self._state_topics)
        try:
            self.launch.start()
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc) -> None:
        try:
            self.client.close()
        finally:
            self.launch.stop()

    def wait(
        self,
        predicate: Callable[[], Any],
        timeout: float,
        what: str,
        step: Callable[[], Any] = lambda: time.sleep(WAIT_POLL),
    ) -> Any:
        """Poll ``predicate`` (``step`` between polls) until true; RuntimeError naming ``what``
        after ``timeout`` s or as soon as a node has exited."""
        deadline = time.monotonic() + timeout
        while not (value := predicate()):
            if (gone := self.launch.exited()) or time.monotonic() > deadline:
                self.log.flush()
                tail = "\n".join(
                    Path(self.log.name).read_text(errors="replace").splitlines()[-30:]
                )
                raise RuntimeError(
                    f"bench ros_stack: {f'{gone} exited' if gone else 'timed out'} "
                    f"waiting for {what}:\n{tail}"
                )
            step()
        return value

    def check(self) -> None:
        """RuntimeError if a node has exited."""
        self.wait(lambda: not self.launch.exited(), 0.0, "the measurement to end")


class Record:
    """(stamp, receipt, rmw receive), epoch s, of every message of a topic, on a part's client."""

    def __init__(self, part: Part, msg_type, topic: str):
        self.rows: list[tuple[float, float, float]] = []  # list.append is atomic: no lock
        part.client.node.create_subscription(
            msg_type,
            topic,
            self._on_message,  # type: ignore[arg-type]  # rclpy's hint omits (msg, info) callbacks
            STATE_QOS,
        )

    def _on_message(self, msg, info) -> None:
        self.rows.append(
            (
                msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec,
                time.time(),
                1e-9 * info["received_timestamp"],
            )
        )

    def window(self, w0: float, w1: float) -> tuple[list[float], list[float]]:
        """Latencies (receipt, rmw receive) of the messages stamped in [w0, w1]."""
        rows = [r for r in list(self.rows) if w0 <= r[0] <= w1]
        return [r - s for s, r, _ in rows], [m - s for s, _, m in rows]


def bench_plan_pose(log: IO[str], requests: int) -> dict[str, Any]:
    goals = [g for g, _ in generate(load_config(), "uniform", requests + 1, seed=1)[0]]
    with Part(log, sim_specs("planner")) as part:
        client, status, refused = part.client, part.client.diagnostic("planner: status"), []
        part.wait(lambda: status.count, STARTUP_TIMEOUT, "planner status on /diagnostics")

        def plan(goal):
            try:
                return client.plan_pose(goal)
            except StackError as e:
                if "plan_pose failed" not in str(e):
                    raise
                return None

        # the first builds the CasADi model: reported on its own
        first, *plans = [plan(goal) for goal in goals]
        # answered at once, no solve; the reason on /diagnostics first
        for k in range(REFUSED_REQUESTS):
            request = GetPlan.Request(goal=pose_stamped(goals[k % len(goals)]))
            request.goal.header.frame_id = "map"
            t0 = time.monotonic()
            try:
                client.request("plan_pose", request)
                raise RuntimeError("bench ros_stack: a goal in frame 'map' was planned")
            except StackError as e:
                refused.append(time.monotonic() - t0)
                if "no report" in str(e):  # the time would include the client's 2 s wait for it
                    raise RuntimeError(
                        f"bench ros_stack: refused request without a report: {e}"
                    ) from None
        part.check()
    served = [p for p in plans if p]
    rtt, solve = (
        [p.round_trip for p in served],
        [float(p.values.get("solve_time_s", "nan")) for p in served],
    )
    return {
        "round_trips": rtt,
        "solve_times": solve,
        "overheads": [a - b for a, b in zip(rtt, solve)],
        "iterations": [int(p.values.get("iterations", 0)) for p in served],
        "refused": refused,
        "failed": len(plans) - len(served),
        "first": (first.round_trip, float(first.values.get("solve_time_s", "nan")))
        if first
        else (math.nan,) * 2,
    }


def smooth_motion(config) -> tuple[np.ndarray, np.ndarray]:
    """(MOTION_SAMPLES, 24) leg lengths m and model forces N of one cycle of a smooth
    periodic motion of valid stacks (every SP around its rest pose, +-2 cm, +-0.1 rad)."""
    rest = taa_to_transform(config.rest_pose)
    lengths, forces = [], []
    for k in range(MOTION_SAMPLES):
        a = 2 * np.pi * k / MOTION_SAMPLES + np.arange(config.num_sps) * np.pi / 2
        r = 0.1 * np.stack([np.sin(a), np.cos(a), 0.5 * np.sin(2 * a)], axis=1)
        p = 0.02 * np.stack([np.cos(a), np.sin(a), np.sin(a + 1.0)], axis=1)
        plates = compose(
            np.array([rest @ make_transform(rotvec_to_matrix(ri), pi) for ri, pi in zip(r, p)])
        )
        if violations := kinematic_violations(config, plates):
            raise RuntimeError(f"bench ros_stack: motion sample {k} is not valid: {violations[0]}")
        lengths.append(chain_leg_lengths(config, plates).ravel())
        forces.append(leg_forces(config, plates).ravel())
    return np.array(lengths), np.array(forces)


def bench_state_rates(
    log: IO[str], spec: NodeSpec, rates: list[float], seconds: float
) -> list[dict]:
    """The node of ``spec`` (the state node, or the relay in its place) fed JointStates at
    each rate; a lean client (no StackClient state topics): only its publisher, the
    /state/plates recorder and /diagnostics share this process."""
    lengths, forces = smooth_motion(load_config())
    t_origin, results = time.time(), []

    def publish(t: float) -> None:
        k = int((t - t_origin) / MOTION_PERIOD * MOTION_SAMPLES) % MOTION_SAMPLES
        msg = JointState(
            name=list(LEG_NAMES),
            position=lengths[k].tolist(),
            velocity=[0.0] * len(LEG_NAMES),
            effort=forces[k].tolist(),
        )
        sec, nanosec = divmod(time.time_ns(), 1_000_000_000)
        # the publish time: what latency is measured from
        msg.header.stamp = Time(sec=sec, nanosec=nanosec)
        pub.publish(msg)

    with Part(log, [spec], state_topics=False) as part:
        pid, fk = (
            part.launch.processes["state"].pid,
            part.client.diagnostic("state: forward kinematics"),
        )
        pub = part.client.node.create_publisher(JointState, "/joint_states", STATE_QOS)
        plates = Record(part, PoseArray, "/state/plates")
        part.wait(
            lambda: pub.get_subscription_count() > 0, STARTUP_TIMEOUT, "state node subscribed"
        )

        def publish_and_pause() -> None:
            publish(time.time())
            time.sleep(PLATES_PAUSE)

        part.wait(lambda: plates.rows, FIRST_PLATES_WAIT, "first /state/plates", publish_and_pause)
        for rate in rates:
            print(
                f"bench ros_stack: {spec.module} at {rate:g} Hz for {seconds:g} s ...",
                file=sys.stderr,
                flush=True,
            )
            period, start = 1.0 / rate, time.time()
            w0, w1 = start + WARMUP, start + WARMUP + seconds
            published, k, cpu = 0, 0, None
            # a fixed schedule, no bursts after a late wake
            while (target := start + k * period) <= w1:
                time.sleep(max(0.0, target - time.time()))
                t = time.time()
                publish(t)
                if w0 <= t <= w1:
                    published += 1
                    cpu = cpu or (_cpu_seconds(pid), time.monotonic())
                k = max(k + 1, int((time.time() - start) / period))
            node_cpu = (
                (_cpu_seconds(pid) - cpu[0]) / (time.monotonic() - cpu[1]) if cpu else math.nan
            )
            time.sleep(DRAIN)
            part.check()
            latencies, rmw = plates.window(w0, w1)
            values = {kv.key: kv.value for kv in fk.msg.values} if fk.msg else {}
            delivered = len(latencies) / published if published else 0.0
            results.append(
                {
                    "rate": rate,
                    "published_hz": published / seconds,
                    "out_hz": len(latencies) / seconds,
                    "delivered": delivered,
                    "latencies": latencies,
                    "rmw": rmw,
                    "cpu": node_cpu,
                    "kept_up": delivered >= KEEP_UP and published >= KEEP_UP * rate * seconds,
                    "fk_ms_mean": float(values.get("fk_ms_mean", "nan")),
                    "node_latency_ms_mean": float(values.get("latency_ms_mean", "nan")),
                    "fk_failures": int(values.get("fk_failures", 0)),
                }
            )
    return results


def bench_end_to_end(log: IO[str], seconds: float) -> dict[str, Any]:
    velocity_max = load_config().velocity_max
    part = Part(log, sim_specs("leg_driver", "state"))

    def enabled() -> bool:
        try:
            client.enable()
            return True
        except StackError:
            time.sleep(ENABLE_RETRY_PAUSE)
            return False

    def goal_status(goal_id: str) -> int:
        msg = client.driver_status.msg
        return next(
            (
                s.status
                for s in (msg.status_list if msg else [])
                if str(uuid.UUID(bytes=bytes(s.goal_info.goal_id.uuid))) == goal_id
            ),
            RUNNING[0],
        )

    def ended(goal_id: str) -> int | bool:
        """The goal's status once it has left RUNNING, else False."""
        return (s := goal_status(goal_id)) not in RUNNING and s

    def abort_reason(goal_id: str) -> str:
        """From the driver's /diagnostics "leg_driver: trajectory" (goal id -> "STATE: text")."""

        def find(msg):
            return next(
                (
                    kv.value.split(": ", 1)[-1]
                    for kv in msg.values
                    if kv.key == goal_id and not kv.value.startswith(("ACCEPTED", "EXECUTING"))
                ),
                None,
            )

        try:
            text = find(
                client.diagnostic("leg_driver: trajectory").wait(
                    -math.inf, 2.0, "abort reason", find
                )
            )
        except StackError:
            return "reason not reported"
        return re.sub(
            r"sp\d_leg\d(, sp\d_leg\d)+", lambda m: f"{m.group(0).count('_leg')} legs", text
        )

    def move(goal: np.ndarray) -> str:
        """Send and execute a linear move from the measured lengths to ``goal``; its goal id."""
        start = np.array(client.joint_states.msg.position)
        accepted = client.send_trajectory(
            linear_leg_move(list(LEG_NAMES), start, goal, SPEED_FRACTION * velocity_max)
        )
        client.execute()
        return accepted.rsplit(" ", 1)[1]  # "accepted as goal <uuid>"

    with part:
        client = part.client  # the helpers above use it
        params = yaml.safe_load(part.specs["leg_driver"].params.read_text())["leg_driver"][
            "ros__parameters"
        ]
        joint_states, plates = (
            Record(part, JointState, "/joint_states"),
            Record(part, PoseArray, "/state/plates"),
        )
        part.wait(
            lambda: (
                client.driver_status.count and client.joint_states.count and client.plates.count
            ),
            STARTUP_TIMEOUT,
            "leg driver status and /state/plates from its joint states",
        )
        part.wait(enabled, ENABLE_WAIT, "actuators enabled")
        home = np.array(client.joint_states.msg.position)
        away = home + SWEEP * np.where(np.arange(len(home)) % 2, 1.0, -1.0)
        print(f"bench ros_stack: end to end for {seconds:g} s ...", file=sys.stderr, flush=True)
        moves, aborts, w0, w1 = 0, [], None, None
        while w1 is None or time.time() < w1:
            goal_id = move(away if moves % 2 == 0 else home)
            moves += 1
            if w0 is None:
                w0 = time.time() + 0.1  # the legs are moving
                w1 = w0 + seconds
            state = part.wait(functools.partial(ended, goal_id), MOVE_WAIT, "end of the move")
            # not succeeded: the driver's safety stopped it; note why, re-arm, go on
            if state != GoalStatus.STATUS_SUCCEEDED:
                aborts.append(abort_reason(goal_id))
                print(
                    f"bench ros_stack: sweep ended with status {state}: {aborts[-1]}; re-enabling",
                    file=sys.stderr,
                    flush=True,
                )
                if len(aborts) > MAX_ABORTS:
                    raise RuntimeError(f"bench ros_stack: {len(aborts)} sweeps aborted: {aborts}")
                part.wait(enabled, ENABLE_WAIT, "actuators re-enabled")
        time.sleep(DRAIN)
        part.check()
        assert w0 is not None and w1 is not None  # set by the first move
        (js, _), (pl, pl_rmw) = joint_states.window(w0, w1), plates.window(w0, w1)
    return {
        "seconds": w1 - w0,
        "joint_states": js,
        "plates": pl,
        "plates_rmw": pl_rmw,
        "moves": moves,
        "aborts": aborts,
        "publish_rate_hz": float(params["publish_rate_hz"]),
        "rate_hz": float(params["rate_hz"]),
    }


def _stats(values: list[float], *q: float) -> list[str]:
    return [*(_ms(_pct(values, p)) for p in q), _ms(max(values, default=math.nan))]


def _table(head: str, rows: list[list[str]]) -> list[str]:
    return [
        f"| {head} |",
        "|" + " --- |" * (head.count("|") + 1),
        *("| " + " | ".join(r) + " |" for r in rows),
    ]


def _verdicts(plan: dict, rates: list[dict], floor: list[dict]) -> list[str]:
    p50 = _pct(plan["round_trips"], 50)
    out = [
        f"- plan_pose round trip p50 <= {1e3 * PLAN_P50_TARGET:.0f} ms: "
        f"{'met' if p50 <= PLAN_P50_TARGET else 'MISSED'} (p50 {_ms(p50)} ms over "
        f"{len(plan['round_trips'])} served requests; {plan['failed']} failed)"
    ]
    target = (
        f"state node >= {STATE_RATE_TARGET:g} Hz with <= {1e3 * STATE_LATENCY_TARGET:g} ms latency"
    )
    at = next((r for r in rates if r["rate"] == STATE_RATE_TARGET), None)
    relay = next((r for r in floor if r["rate"] == STATE_RATE_TARGET), None)
    if at is None:
        out.append(f"- {target}: not measured ({STATE_RATE_TARGET:g} Hz not among --rates)")
    else:

        def verdict(q: float) -> str:
            v = _pct(at["latencies"], q)
            met = at["kept_up"] and v <= STATE_LATENCY_TARGET
            return f"p{q:g} {'met' if met else 'MISSED'} ({_ms(v)} ms)"

        floor_text = (
            f"; the relay (no FK) at the same rate: p50 {_ms(_pct(relay['latencies'], 50))} ms, "
            f"p99 {_ms(_pct(relay['latencies'], 99))} ms"
            if relay
            else ""
        )
        out.append(
            f"- {target} (with >= {100 * KEEP_UP:g}% delivered): {verdict(50)}, {verdict(99)}; "
            f"{at['out_hz']:.1f} Hz out, {100 * at['delivered']:.1f}% delivered{floor_text}"
        )
    kept, tried = (
        [r["rate"] for r in rates if r["kept_up"]],
        ", ".join(f"{r['rate']:g}" for r in rates),
    )
    out.append(
        f"- highest rate the state node kept up with (>= {100 * KEEP_UP:g}% delivered): "
        f"{f'{max(kept):g} Hz' if kept else 'none'} of {tried} Hz tried"
    )
    return out


def _document(
    command: str, header: str, plan: dict, rates: list[dict], floor: list[dict], e2e: dict, args
) -> list[str]:
    plan_rows = _table(
        "plan_pose | n | p50 ms | p95 ms | max ms",
        [
            [label, str(len(plan[key])), *_stats(plan[key], 50, 95)]
            for label, key in (
                ("round trip (client -> /planner/plan_pose -> client)", "round_trips"),
                ("planner solve time (its /diagnostics solve_time_s)", "solve_times"),
                ("round trip - solve time (DDS + node overhead)", "overheads"),
                ("round trip, refused before solving (frame_id map)", "refused"),
            )
        ]
        + [
            [
                "first request (builds the CasADi model; not in the rows above)",
                "1",
                _ms(plan["first"][0]),
                "-",
                "-",
            ]
        ],
    )
    state_rows = _table(
        "node | rate Hz | published Hz | /state/plates Hz | delivered % | latency p50 ms | "
        "latency p99 ms | latency max ms | rmw receive p50 ms | rmw receive p99 ms | "
        "node latency mean ms | node FK mean ms | FK failures | node CPU % | kept up",
        [
            [
                node,
                f"{r['rate']:g}",
                f"{r['published_hz']:.1f}",
                f"{r['out_hz']:.1f}",
                f"{100 * r['delivered']:.1f}",
                *_stats(r["latencies"], 50, 99),
                *_stats(r["rmw"], 50, 99)[:2],
                *(
                    f"{r[k]:.3f}" if np.isfinite(r[k]) else "-"
                    for k in ("node_latency_ms_mean", "fk_ms_mean")
                ),
                str(r["fk_failures"]) if node == "state" else "-",
                f"{100 * r['cpu']:.0f}",
                "yes" if r["kept_up"] else "no",
            ]
            for node, results in (("state", rates), ("relay", floor))
            for r in results
        ],
    )
    e2e_rows = _table(
        "latency (from the CAN receive time = JointState stamp) | n | rate Hz | p50 ms | p99 ms | "
        "max ms",
        [
            [
                label,
                str(len(e2e[key])),
                f"{len(e2e[key]) / e2e['seconds']:.1f}",
                *_stats(e2e[key], 50, 99),
            ]
            for label, key in (
                ("CAN receive -> /joint_states received here (driver side)", "joint_states"),
                ("CAN receive -> /state/plates received here (end to end)", "plates"),
                ("CAN receive -> /state/plates, rmw receive timestamp", "plates_rmw"),
            )
        ],
    )
    aborts, js50, pl50 = e2e["aborts"], _pct(e2e["joint_states"], 50), _pct(e2e["plates"], 50)
    aborts_text = (
        f"{len(aborts)} of {e2e['moves']} sweeps were aborted by the driver's safety "
        f"({'; '.join(sorted(set(aborts)))}), re-enabled and went on, their latencies included."
        if aborts
        else "Every sweep succeeded."
    )
    return [
        "# ROS 2 stack latencies: plan_pose, state node, CAN feedback to plate poses",
        "",
        f"Command: `{command.strip()}`",
        "",
        header,
        "",
        "Each node in its own process, started by `assembler_ros.launch` from the sim stack's "
        "specs (`python -u -m assembler_ros.nodes.<node> --ros-args --params-file "
        "config/<node>.yaml`), only those a part needs: state node and leg driver on a "
        "SingleThreadedExecutor, planner on a MultiThreadedExecutor of 4 threads (its "
        "measured-pose subscription on a single-threaded node of its own). Each part's client "
        "is a fresh `StackClient` (SingleThreadedExecutor on a background thread), which also "
        "carries the part's publisher and recording subscriptions. Wall clock; receipt = start "
        "of the recording callback, so it includes the client's executor; rmw receive = "
        "MessageInfo `received_timestamp`, without it.",
        "",
        "## 1. plan_pose round trip",
        "",
        f"{args.requests} goals of the Uniform dataset (seed 1, reachable) after one first "
        "request, one at a time with `StackClient.plan_pose` (goal in `base_link`; "
        "`config/planner.yaml`: one OPT start). Round trip = `Plan.round_trip`; solve time = "
        "the planner's `solve_time_s` for the same request; the difference is DDS plus the "
        "node's work around the solve (conversions, latched plates and markers, the "
        "/diagnostics report, all before it answers). Refused requests (goal in frame `map`, no "
        "solve: the service overhead alone) are timed around `StackClient.request` up to its "
        "StackError; its wait for the reason on /diagnostics adds little, as the planner "
        "publishes that before answering.",
        "",
        *plan_rows,
        "",
        f"Served {len(plan['round_trips'])}, failed {plan['failed']}; IPOPT iterations median "
        f"{int(np.median(plan['iterations'])) if plan['iterations'] else 0}; the first request's "
        f"solve time {_ms(plan['first'][1])} ms "
        "(the rest of its round trip is mostly the model build).",
        "",
        "## 2. State node: forward kinematics rate and latency",
        "",
        f"JointStates of the 24 legs (valid stacks moving smoothly, a {MOTION_PERIOD:g} s cycle "
        "of every SP around its rest pose by +-2 cm and +-0.1 rad; efforts the model's leg "
        f"forces, so the load-cell check runs) on a fixed schedule, {args.seconds:g} s per rate "
        f"after {WARMUP:g} s of warm-up, stamped with the publish time, which the state node "
        "copies into `/state/plates`: latency = receipt here - stamp (DDS both ways, the node's "
        "executor, FK of the 4 SPs, publishing; its statics, force check and diagnostics come "
        "after the plates). This part's client subscribes no state topics "
        "(`StackClient(state_topics=False)`): only its publisher, the plates recorder and "
        "/diagnostics share this process. Delivered = plates received / JointStates published "
        f"in the window; kept up = >= {100 * KEEP_UP:g}% delivered at the nominal rate. Node "
        "latency mean: its `latency_ms_mean` (JointState rmw receive to plates published, in "
        "the node, last 100, /diagnostics); node FK mean: its `fk_ms_mean`; node CPU: the "
        "node's process, share of one core. Row `relay`: `assembler_ros.bench.relay` in the "
        "state node's place, run right after it at each rate; it answers each JointState with "
        "fixed plates (the same rclpy/DDS path and PoseArray conversion, no FK): the floor of "
        "this latency on this machine.",
        "",
        *state_rows,
        "",
        "## 3. End to end: CAN feedback frame to published plate poses",
        "",
        "Leg driver (`simulate:=true`: its simulator process on the ipc bus; rate_hz "
        f"{e2e['rate_hz']:g}) and state node; the legs sweep +-{1e3 * SWEEP:g} mm "
        f"at {SPEED_FRACTION:g} x "
        f"velocity_max ({e2e['moves']} moves in {e2e['seconds']:.1f} s, "
        f"`StackClient.send_trajectory` + `execute`). {aborts_text} The driver stamps each "
        "JointState with the CAN receive time of its newest feedback frame (epoch; on the ipc "
        "bus, when the simulator sends it), the state node copies it: latency = receipt of "
        "`/state/plates` here - stamp. It includes the control cycle that takes the frame in, "
        "the wait for the driver's publishing timer (publish_rate_hz "
        f"{e2e['publish_rate_hz']:g}: 0 to {1e3 / e2e['publish_rate_hz']:g} ms), DDS to the "
        "state node, its executor, FK, statics and publishing, DDS to this process and its "
        f"executor. The driver-side row (p50 {_ms(js50)} ms) is the part up to `/joint_states`; "
        f"the rest of the end-to-end p50 of {_ms(pl50)} ms ({_ms(pl50 - js50)} ms) is the state "
        "node and the second hop. No target.",
        "",
        *e2e_rows,
        "",
        "## Targets",
        "",
        *_verdicts(plan, rates, floor),
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m assembler_ros.bench.ros_stack", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--requests", type=int, default=50, help="plan_pose requests (default 50)")
    parser.add_argument(
        "--seconds",
        type=float,
        default=10.0,
        help="measured time per state-node rate and of the end-to-end run (default 10)",
    )
    parser.add_argument(
        "--rates",
        type=float,
        nargs="+",
        default=[100.0, 200.0, 500.0],
        help="JointState rates fed to the state node, Hz (default 100 200 500)",
    )
    parser.add_argument(
        "--out", default=DEFAULT_OUT, help=f"folder for results.md (default {DEFAULT_OUT})"
    )
    args = parser.parse_args(argv)
    for bad, text in (
        (args.requests < 1, f"--requests: need at least 1, got {args.requests}"),
        (args.seconds <= 0, f"--seconds: need a positive time, got {args.seconds}"),
        (any(r <= 0 for r in args.rates), f"--rates: need positive rates, got {args.rates}"),
    ):
        if bad:
            parser.error(text)
    command = "python -m assembler_ros.bench.ros_stack " + " ".join(
        sys.argv[1:] if argv is None else argv
    )
    domain_id, saved = random.randint(1, 100), os.environ.get("ROS_DOMAIN_ID")
    # for the client and, inherited, every node process
    os.environ["ROS_DOMAIN_ID"] = str(domain_id)
    load_before, wall0 = os.getloadavg(), time.monotonic()
    try:
        with (
            tempfile.TemporaryDirectory(prefix="bench-ros-stack-") as tmp,
            open(Path(tmp) / "nodes.log", "w") as log,
        ):
            print(f"bench ros_stack: plan_pose x {args.requests} ...", file=sys.stderr, flush=True)
            plan = bench_plan_pose(log, args.requests)
            (state,) = sim_specs("state")
            rates, floor = [], []
            # the relay right after the state node: the same machine conditions
            for rate in args.rates:
                rates += bench_state_rates(log, state, [rate], args.seconds)
                floor += bench_state_rates(log, relay_spec(), [rate], args.seconds)
            e2e = bench_end_to_end(log, args.seconds)
    finally:
        os.environ.pop("ROS_DOMAIN_ID")
        os.environ.update({} if saved is None else {"ROS_DOMAIN_ID": saved})
    netns = (
        "private network namespace (loopback only)"
        if os.environ.get("ASSEMBLER_NETNS") == "1"
        else "host network"
    )
    header = machine_line(
        load_before,
        f"ROS 2 Jazzy (rclpy), RMW {get_rmw_implementation_identifier()}, "
        f"ROS_DOMAIN_ID {domain_id}, {netns}; {time.monotonic() - wall0:.0f} s wall",
    )
    doc = _document(command, header, plan, rates, floor, e2e, args)
    tables = [
        line
        for line in doc[doc.index("## 1. plan_pose round trip") :]
        if not line or line[0] in "#|-"
    ]
    # the tables and targets, without the prose
    print(re.sub(r"\n{3,}", "\n\n", "\n".join(tables)))
    write_results(args.out, doc, "ros_stack")
    return 0


if __name__ == "__main__":
    sys.exit(main())
