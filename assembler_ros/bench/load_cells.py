"""``assembler bench load-cells``: how fast the state node's load-cell checks answer a fault.

On the simulated stack (``bench.soak.sim_stack``: as main_job starts it, on a ROS domain and
CAN channel of its own), two kinds of trial, each injected through the leg driver's
simulator parameters and timed from the injection request (the parameter set sent: the
figure includes its round trip) to the report, on the bench's client:

- ``offset``: the robot enabled and holding; one random leg's load cell reads
  ``OFFSET_STEP`` N more (``simulate_spiked_legs`` / ``simulate_spike_force``). Measured: the
  first ``state: load cells`` report above OK that names the leg, and whether it named any
  other leg. Removed, the monitor must come back to OK before the next trial.
- ``contact``: during a motion to a random goal (as ``bench soak`` draws them), at a random
  share in [CONTACT_AT] of its planned duration, ``CONTACT_FORCE`` N on the end effector's
  origin (``simulate_external_force``) in a random direction: horizontal or straight down.
  Measured: the ``state: contact`` ERROR, the driver's latch naming the contact (the safe stop
  begun: the braking ramp at the driver's ``acceleration_max``) and rest (every leg within
  REST_TOL of its length REST_WINDOW earlier, from ``/joint_states``); the goal's end state.

Raw rows: ``trials.jsonl.gz`` (one per trial); ``results.md`` is rebuilt from them and
``run.json`` alone (``assembler bench report``).
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from sensor_msgs.msg import JointState

from assembler_ros.bench import raw
from assembler_ros.bench.soak import GOAL_SPREAD, Goals, sim_stack
from assembler_ros.can.legs import LEG_NAMES
from assembler_ros.client import StackClient, StackError
from assembler_ros.core.config import load_config
from assembler_ros.core.methods import Method, values
from assembler_ros.nodes.common import STATE_QOS
from assembler_ros.plotting import save_figure

ROWS, TABLE, FIGURE = "trials.jsonl.gz", "results.md", "load_cells.png"
DEFAULT_OUT = "bench/results/load_cells"
OFFSET_STEP = 10.0  # N, the load-cell fault to flag
OFFSET_TARGET = 1.0  # s, flagged naming the leg within this
CONTACT_FORCE = 30.0  # N on the end effector
CONTACT_TARGET = 0.2  # s, the motion stopped within this
CONTACT_AT = (0.3, 0.6)  # share of a motion's planned duration at which the force comes
FLAG_WAIT = 5.0  # s at most for a report (a miss is recorded, never waited for longer)
CLEAR_WAIT = 10.0  # s for the monitor to come back to OK after a fault is removed
REST_TOL = 2e-6  # m: a leg moved less than this in REST_WINDOW is at rest (wire: 1 um)
REST_WINDOW = 0.1  # s
POLL = 0.005  # s


class Watch:
    """Arrival times (time.monotonic) of the reports a trial waits for, on the client's
    executor thread: diagnostics by name, and the last time any leg moved."""

    def __init__(self, client: StackClient) -> None:
        self._lock = threading.Lock()
        # (arrival, name, level: the message's bytes, message, values)
        self.reports: list[tuple[float, str, Any, str, dict[str, str]]] = []
        self._lengths: list[tuple[float, np.ndarray]] = []
        client.node.create_subscription(DiagnosticArray, "/diagnostics", self._diag, STATE_QOS)
        client.node.create_subscription(JointState, "/joint_states", self._joints, STATE_QOS)

    def _diag(self, msg: DiagnosticArray) -> None:
        now = time.monotonic()
        with self._lock:
            for s in msg.status:
                values = {kv.key: kv.value for kv in s.values}
                self.reports.append(
                    (now, s.name, int.from_bytes(s.level, "big"), s.message, values)
                )

    def _joints(self, msg: JointState) -> None:
        now = time.monotonic()
        with self._lock:
            self._lengths.append((now, np.array(msg.position)))
            while self._lengths and self._lengths[0][0] < now - 10 * REST_WINDOW:
                self._lengths.pop(0)

    def first(self, after: float, name: str, predicate, timeout: float = FLAG_WAIT):
        """(time, level, message, values) of the first report ``name`` after ``after`` that
        satisfies ``predicate(level, message, values)``; None after ``timeout``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                for t, n, level, message, kv in self.reports:
                    if t > after and n == name and predicate(level, message, kv):
                        return t, level, message, kv
            time.sleep(POLL)
        return None

    def at_rest(self) -> bool:
        """Every leg within REST_TOL of its length REST_WINDOW ago."""
        with self._lock:
            if not self._lengths or self._lengths[-1][0] - self._lengths[0][0] < REST_WINDOW:
                return False
            now, last = self._lengths[-1]
            before = next(L for t, L in reversed(self._lengths) if t <= now - REST_WINDOW)
        return bool(np.max(np.abs(last - before)) < REST_TOL)


def _ok(level: Any, message: str, values: dict[str, str]) -> bool:
    return level == DiagnosticStatus.OK


def offset_trial(client: StackClient, watch: Watch, leg: str) -> dict[str, Any]:
    """One OFFSET_STEP on ``leg``'s load cell at rest; its row."""
    sent = time.monotonic()
    client.set_parameter("leg_driver", "simulate_spike_force", OFFSET_STEP)
    client.set_parameter("leg_driver", "simulate_spiked_legs", leg)
    flagged = watch.first(
        sent, "state: load cells", lambda lv, m, v: not _ok(lv, m, v) and leg in m
    )
    cleared_from = time.monotonic()
    client.set_parameter("leg_driver", "simulate_spiked_legs", "")
    cleared = watch.first(cleared_from, "state: load cells", _ok, CLEAR_WAIT)
    others = [] if flagged is None else [n for n in LEG_NAMES if n != leg and n in flagged[2]]
    return {
        "kind": "offset",
        "leg": leg,
        "force_N": OFFSET_STEP,
        "flag_s": None if flagged is None else flagged[0] - sent,
        "message": None if flagged is None else flagged[2],
        "other_legs_named": others,
        "cleared_s": None if cleared is None else cleared[0] - cleared_from,
    }


def contact_trial(
    client: StackClient, watch: Watch, goal: np.ndarray, direction: np.ndarray, share: float
) -> dict[str, Any]:
    """A motion to ``goal`` with CONTACT_FORCE N along ``direction`` (3,) from ``share`` of its
    planned duration on; its row."""
    client.enable(True)
    plan, trajectory = client.plan_trajectory(goal)
    t_end = trajectory.points[-1].time_from_start
    duration = t_end.sec + 1e-9 * t_end.nanosec
    client.send_trajectory(trajectory)
    client.execute()
    time.sleep(share * duration)
    force = (CONTACT_FORCE * direction).tolist()
    sent = time.monotonic()
    client.set_parameter("leg_driver", "simulate_external_force", force)
    detected = watch.first(sent, "state: contact", lambda lv, m, v: not _ok(lv, m, v))
    stopped = watch.first(
        sent, "leg_driver: safety", lambda lv, m, v: "contact" in v.get("latched", "")
    )
    rest = None
    deadline = time.monotonic() + FLAG_WAIT
    while stopped is not None and time.monotonic() < deadline:
        if watch.at_rest():
            rest = time.monotonic() - REST_WINDOW  # moved last at most this long ago
            break
        time.sleep(POLL)
    client.set_parameter("leg_driver", "simulate_external_force", [0.0, 0.0, 0.0])
    status = client.driver_status.msg
    end = status.status_list[-1].status if status and status.status_list else None
    time.sleep(1.0)  # the contact report clears while the robot holds
    return {
        "kind": "contact",
        "goal": np.round(goal, 6).tolist(),
        "force_N": force,
        "at_s": share * duration,
        "planned_s": duration,
        "detect_s": None if detected is None else detected[0] - sent,
        "stop_s": None if stopped is None else stopped[0] - sent,
        "rest_s": None if rest is None else rest - sent,
        "latched": None if stopped is None else stopped[3].get("latched"),
        "goal_status": end,
        "plan": plan.message,
    }


def run(n: int, seed: int, method: str, out_dir: Path) -> list[dict[str, Any]]:
    config = load_config()
    rng = np.random.default_rng(seed)
    goals = Goals(config, seed, GOAL_SPREAD)
    rows: list[dict[str, Any]] = []
    with sim_stack(method, out_dir / "nodes.log", "bench_load_cells") as (stack, client):
        watch = Watch(client)
        client.enable(True)
        time.sleep(1.0)  # the monitor's first window at rest
        for k in range(n):
            rows.append({"trial": k, **offset_trial(client, watch, str(rng.choice(LEG_NAMES)))})
            print(f"bench load-cells: {rows[-1]}", file=sys.stderr, flush=True)
        for k in range(n):
            if rng.random() < 0.5:
                a = rng.uniform(0, 2 * math.pi)
                direction = np.array([math.cos(a), math.sin(a), 0.0])
            else:
                direction = np.array([0.0, 0.0, -1.0])
            share = float(rng.uniform(*CONTACT_AT))
            try:
                row = contact_trial(client, watch, goals.draw()[1], direction, share)
            except StackError as e:
                row = {"kind": "contact", "error": str(e)}
            rows.append({"trial": k, **row})
            print(f"bench load-cells: {rows[-1]}", file=sys.stderr, flush=True)
            if stack.exited():
                raise RuntimeError(f"bench load-cells: {stack.exited()} exited")
    return rows


def _stats(values: list[float]) -> str:
    if not values:
        return "-"
    ms = 1e3 * np.array(values)
    return f"{np.median(ms):.0f} / {ms.max():.0f}"


def format_table(meta: dict[str, Any], rows: list[dict[str, Any]]) -> str:
    """results.md from run.json's facts and the raw rows."""
    offsets = [r for r in rows if r["kind"] == "offset"]
    contacts = [r for r in rows if r["kind"] == "contact"]
    flag = [r["flag_s"] for r in offsets if r["flag_s"] is not None]
    named_alone = sum(r["flag_s"] is not None and not r["other_legs_named"] for r in offsets)
    stop = [r["stop_s"] for r in contacts if r.get("stop_s") is not None]
    detect = [r["detect_s"] for r in contacts if r.get("detect_s") is not None]
    rest = [r["rest_s"] for r in contacts if r.get("rest_s") is not None]
    offset_met = len(flag) == len(offsets) > 0 and max(flag) <= OFFSET_TARGET
    contact_met = len(stop) == len(contacts) > 0 and max(stop) <= CONTACT_TARGET
    lines = [
        "# Load-cell checks on the simulated robot: time to flag a fault",
        "",
        f"Command: `{meta['command'].strip()}`",
        "",
        f"{meta['machine']} {meta['wall_time_s']:.0f} s wall; seed {meta['seed']}; "
        f"planner method {meta['method']}.",
        "",
        "Times from the injection request (a leg_driver parameter set) to the report's "
        "arrival at the bench's client; median / max ms.",
        "",
        "| trial | n | detected | reported (median / max ms) | target | verdict |",
        "| --- | --- | --- | --- | --- | --- |",
        f"| {OFFSET_STEP:g} N offset step on one load cell, at rest: `state: load cells` "
        f"names the leg | {len(offsets)} | {len(flag)} ({named_alone} naming that leg alone) | "
        f"{_stats(flag)} | <= {OFFSET_TARGET:g} s | {'met' if offset_met else 'MISSED'} |",
        f"| {CONTACT_FORCE:g} N on the end effector during a motion: the driver's safe stop "
        f"names the contact | {len(contacts)} | {len(stop)} | {_stats(stop)} | "
        f"<= {CONTACT_TARGET:g} s | {'met' if contact_met else 'MISSED'} |",
        f"| same: `state: contact` ERROR | {len(contacts)} | {len(detect)} | {_stats(detect)} "
        "| - | - |",
        f"| same: every leg at rest (the braking ramp ends) | {len(contacts)} | {len(rest)} | "
        f"{_stats(rest)} | - | - |",
        "",
        "## Trials",
        "",
        "| trial | kind | injected | reported ms | report |",
        "| --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        if r["kind"] == "offset":
            t = "-" if r["flag_s"] is None else f"{1e3 * r['flag_s']:.0f}"
            lines.append(
                f"| {r['trial']} | offset | +{r['force_N']:g} N on {r['leg']} | {t} | "
                f"{r['message'] or 'not flagged'} |"
            )
        elif "error" in r:
            lines.append(f"| {r['trial']} | contact | - | - | not run: {r['error']} |")
        else:
            t = "-" if r["stop_s"] is None else f"{1e3 * r['stop_s']:.0f}"
            f = np.round(r["force_N"], 1).tolist()
            lines.append(
                f"| {r['trial']} | contact | {f} N at {r['at_s']:.1f} s of {r['planned_s']:.1f} s "
                f"| {t} | {r['latched'] or 'not stopped'} |"
            )
    return "\n".join(lines) + "\n"


def plot(rows: list[dict[str, Any]], out_dir: Path) -> list[Path]:
    """Each trial's report time against its target."""
    import matplotlib.pyplot as plt

    series = [
        ("offset", "flag_s", f"{OFFSET_STEP:g} N offset: flagged", OFFSET_TARGET),
        ("contact", "detect_s", "contact: state ERROR", None),
        ("contact", "stop_s", f"{CONTACT_FORCE:g} N contact: safe stop begun", CONTACT_TARGET),
        ("contact", "rest_s", "contact: at rest", None),
    ]
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for k, (kind, key, label, target) in enumerate(series):
        t = [1e3 * r[key] for r in rows if r["kind"] == kind and r.get(key) is not None]
        ax.plot(t, np.full(len(t), k), "o", alpha=0.6, label=f"{label} ({len(t)})")
        if target is not None:
            ax.plot([1e3 * target] * 2, [k - 0.35, k + 0.35], "r-", lw=2)
    ax.plot([], [], "r-", lw=2, label="target")
    ax.set_yticks(range(len(series)), [s[2] for s in series], fontsize=8)
    ax.set(xlabel="ms from the injection request", title="Load-cell checks: time to report")
    ax.set_xlim(0, 1.1e3 * max(OFFSET_TARGET, CONTACT_TARGET))
    ax.legend(fontsize=7, loc="upper right")
    return [save_figure(fig, out_dir / FIGURE)]


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="assembler bench load-cells", description=__doc__.splitlines()[0]
    )
    p.add_argument("-n", type=int, default=10, help="trials of each kind (default 10)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--method", choices=values(Method), default=Method.AUTO.value)
    p.add_argument("--out", type=Path, default=Path(DEFAULT_OUT))
    return p


def main(argv: list[str]) -> int:
    p = parser()
    args = p.parse_args(argv)
    if args.n < 1:
        p.error(f"-n: need at least 1 trial, got {args.n}")
    args.out.mkdir(parents=True, exist_ok=True)
    start = raw.started()
    rows = run(args.n, args.seed, args.method, args.out)
    config = load_config()
    meta = raw.run_meta(
        "load_cells",
        " ".join(["assembler bench load-cells", *argv]),
        "the simulated stack",
        start,
        config,
        n=args.n,
        seed=args.seed,
        method=args.method,
    )
    raw.save_run(args.out, meta, ROWS, rows, TABLE, format_table, plot)
    return 0
