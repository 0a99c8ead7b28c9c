"""``assembler bench driver``: cycle timing of the leg driver with the simulator.

Driver and simulator run in this process on python-can's virtual bus (no sockets, no
ROS), the legs sweeping back and forth the whole time (so the load cells solve FK and
statics every cycle). For each rate: achieved rate, p50/p99/max period jitter, skipped
cycles, CPU (process, control thread, simulator thread), frames per second and the
measured bus load (worst-case bits of every frame seen on the bus) beside the planned
worst case. Targets: 100 Hz with p99 jitter <= 1 ms; 200 Hz sustained (achieved within
0.5% with no skipped cycle). Prints the table and writes ``results.md`` with the command.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
import uuid
from pathlib import Path

import can
import numpy as np

from assembler_ros.bench import machine_line, write_results
from assembler_ros.can.bus_load import frame_bits
from assembler_ros.can.legs import LEG_NAMES
from assembler_ros.core.config import load_config
from assembler_ros.driver.config import driver_config
from assembler_ros.driver.control import LegDriver
from assembler_ros.driver.safety import Level, Mode
from assembler_ros.driver.trajectory import TrajectoryPoint
from assembler_ros.sim.simulator import Simulator

SWEEP = 0.01  # m, each leg's back-and-forth amplitude
JITTER_TARGET = 1e-3  # s, p99 at 100 Hz
READY_TIMEOUT = 5.0  # s for the first frames of every leg
READY_POLL = 0.02  # s between looks at the driver for healthy feedback
SNIFF_PERIOD = 0.05  # s between drains of the bus sniffer
SPEED_FRACTION = 0.8  # of velocity_max, the sweeps' speed
TIMING_SPARE = 10  # cycles of the timing window beyond the run's
REENABLE_PATIENCE = 1.0  # s a re-enable after a safety stop may be refused before the run fails


@dataclasses.dataclass(frozen=True)
class RateResult:
    rate_hz: float
    seconds: float
    achieved_hz: float
    jitter_p50: float
    jitter_p99: float
    jitter_max: float
    overruns: int
    cpu_process: float  # share of one core
    cpu_driver: float
    cpu_sim: float
    frames_per_s: float
    load_measured: float
    load_planned: float
    realtime: bool
    stops: int  # safety stops during the run (each re-enabled to go on)
    stop_reason: str  # the first one's

    @property
    def sustained(self) -> bool:
        return self.achieved_hz >= 0.995 * self.rate_hz and self.overruns == 0 and self.stops == 0


def _thread_cpu(native_id: int) -> float:
    """s of CPU a thread of this process has used (utime + stime from /proc)."""
    fields = Path(f"/proc/self/task/{native_id}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _healthy(driver: LegDriver, timeout: float = READY_TIMEOUT) -> None:
    """Wait until every leg has reported and no ERROR condition stands (the start's first
    frames), or fail: an enable before then is refused."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        snap = driver.snapshot()
        if (
            np.all(np.isfinite(snap.positions))
            and np.all(np.isfinite(snap.forces))
            and snap.level < Level.ERROR
        ):
            return
        time.sleep(READY_POLL)
    raise RuntimeError(
        f"bench: no healthy feedback within {timeout} s: {driver.snapshot().message}"
    )


def _sweep(driver: LegDriver) -> tuple[np.ndarray, np.ndarray]:
    """(24,) m the legs are at, and (24,) m SWEEP away (odd legs out, even legs in)."""
    home = driver.snapshot().positions
    return home, home + SWEEP * np.where(np.arange(24) % 2, 1.0, -1.0)


def run_rate(rate_hz: float, seconds: float) -> RateResult:
    assembler = load_config()
    channel = f"bench-{uuid.uuid4().hex[:8]}"
    config = driver_config({"channel": channel, "rate_hz": rate_hz}, assembler)
    sim = Simulator.open("virtual", channel, assembler).start()
    sniffer = can.Bus(interface="virtual", channel=channel)
    driver = LegDriver(
        config,
        can.Bus(interface="virtual", channel=channel),
        owns_bus=True,
        timing_window=int(rate_hz * seconds) + TIMING_SPARE,
    ).start()
    try:
        _healthy(driver)
        result = driver.enable(True)
        if not result.ok:
            raise RuntimeError(f"bench: enable failed: {result.message}")
        home, away = _sweep(driver)
        duration = SWEEP / (SPEED_FRACTION * config.velocity_max)
        bits = frames = 0
        driver.reset_timing()  # measure the steady state only
        while sniffer.recv(timeout=0) is not None:  # nor the frames of the warm-up
            pass
        cpu0, wall0 = time.process_time(), time.monotonic()
        driver_tid, sim_tid = driver.native_thread_id, sim.native_thread_id
        assert driver_tid is not None and sim_tid is not None  # both started above
        threads = (driver_tid, sim_tid)
        tcpu0 = [_thread_cpu(t) for t in threads]
        k = stops = 0
        stop_reason = ""
        refused_since: float | None = None  # monotonic s of the first refused re-enable
        while time.monotonic() - wall0 < seconds:
            snap = driver.snapshot()
            # a safety stop: count it, re-arm, sweep on from where the legs are
            if snap.latch is not None:
                if refused_since is None:  # a new stop, not a refused re-enable of the last
                    stops += 1
                    stop_reason = stop_reason or snap.latch.text
                if not driver.enable(True).ok:
                    # still stale feedback (the same overload as the stop): try again next
                    # look, and give up only when it lasts
                    now = time.monotonic()
                    refused_since = refused_since or now
                    if now - refused_since > REENABLE_PATIENCE:
                        raise RuntimeError(
                            f"bench: re-enable after a stop refused for {REENABLE_PATIENCE:g} s: "
                            f"{driver.snapshot().message}"
                        )
                else:
                    refused_since = None
                    k = 0
                    home, away = _sweep(driver)
            elif snap.mode is Mode.HOLD:
                a, b = (home, away) if k % 2 == 0 else (away, home)
                driver.submit(
                    LEG_NAMES,
                    [TrajectoryPoint(0.0, a.tolist()), TrajectoryPoint(duration, b.tolist())],
                )
                driver.execute()
                k += 1
            while (msg := sniffer.recv(timeout=0)) is not None:
                frames += 1
                bits += frame_bits(msg.dlc) if not msg.is_error_frame else 0
            time.sleep(SNIFF_PERIOD)
        wall = time.monotonic() - wall0
        cpu = time.process_time() - cpu0
        tcpu = [_thread_cpu(t) - c for t, c in zip(threads, tcpu0)]
        timing = driver.timing()
        snap = driver.snapshot()
        return RateResult(
            rate_hz,
            wall,
            timing.rate_hz,
            timing.jitter_p50,
            timing.jitter_p99,
            timing.jitter_max,
            timing.overruns,
            cpu / wall,
            tcpu[0] / wall,
            tcpu[1] / wall,
            frames / wall,
            bits / wall / config.bitrate,
            config.bus_load.load,
            snap.counters.get("realtime", 0) > 0,
            stops,
            stop_reason,
        )
    finally:
        driver.safe_stop()
        driver.close()
        sim.close()
        sniffer.shutdown()


def _table(results: list[RateResult]) -> list[str]:
    rows = [
        "| rate Hz | achieved Hz | jitter p50 ms | jitter p99 ms | jitter max ms | "
        "skipped cycles | "
        "CPU process % | CPU control thread % | CPU simulator thread % | frames/s | "
        "bus load measured % | "
        "bus load planned (worst case) % | safety stops |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in results:
        rows.append(
            f"| {r.rate_hz:g} | {r.achieved_hz:.2f} | {1e3 * r.jitter_p50:.3f} | "
            f"{1e3 * r.jitter_p99:.3f} | "
            f"{1e3 * r.jitter_max:.3f} | {r.overruns} | {100 * r.cpu_process:.1f} | "
            f"{100 * r.cpu_driver:.1f} | {100 * r.cpu_sim:.1f} | {r.frames_per_s:.0f} | "
            f"{100 * r.load_measured:.1f} | {100 * r.load_planned:.1f} | {r.stops} |"
        )
    return rows


def _verdicts(results: list[RateResult]) -> list[str]:
    out = []
    for r in results:
        if r.rate_hz == 100:
            ok = r.jitter_p99 <= JITTER_TARGET
            out.append(
                f"- 100 Hz with p99 jitter <= 1 ms: {'met' if ok else 'MISSED'} "
                f"(p99 {1e3 * r.jitter_p99:.3f} ms)"
            )
        if r.rate_hz == 200:
            out.append(
                f"- 200 Hz sustained: {'met' if r.sustained else 'MISSED'} "
                f"({r.achieved_hz:.2f} Hz achieved, {r.overruns} skipped cycles, "
                f"{r.stops} safety stops" + (f"; first: {r.stop_reason}" if r.stops else "") + ")"
            )
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="assembler bench driver", description=__doc__.splitlines()[0]
    )
    parser.add_argument(
        "--seconds", type=float, default=30.0, help="measured time per rate (default 30)"
    )
    parser.add_argument(
        "--rates", type=float, nargs="+", default=[100.0, 200.0], help="control rates, Hz"
    )
    parser.add_argument("--out", default="bench/results/driver", help="folder for results.md")
    args = parser.parse_args(argv)
    if args.seconds <= 0:
        parser.error(f"--seconds: need a positive time, got {args.seconds}")
    argv = sys.argv[1:] if argv is None else argv
    via_cli = Path(sys.argv[0]).name == "assembler"
    command = (
        "assembler bench driver " if via_cli else "python -m assembler_ros.bench.driver "
    ) + " ".join(argv)
    load_before = os.getloadavg()
    results = []
    for rate in args.rates:
        print(f"bench driver: {rate:g} Hz for {args.seconds:g} s ...", file=sys.stderr, flush=True)
        results.append(run_rate(rate, args.seconds))
    lines = _table(results) + [""] + _verdicts(results)
    print("\n".join(lines))
    rt = (
        "SCHED_FIFO 50 (control) / 40 (simulator)"
        if all(r.realtime for r in results)
        else "normal scheduling"
    )
    doc = [
        "# Leg driver cycle timing: driver + simulator on python-can's virtual bus",
        "",
        f"Command: `{command.strip()}`",
        "",
        machine_line(load_before, f"threads: {rt}"),
        "",
        "The legs sweep +-10 mm back and forth all the time "
        "(load cells: FK + statics every cycle). Jitter is",
        "|actual period - nominal| between consecutive cycle starts; "
        "CPU is a share of one core; frames/s and",
        "the measured load count every frame on the bus at its worst-case length "
        "(55 + 10 x DLC bits).",
        "",
        *lines,
        "",
    ]
    write_results(args.out, doc, "driver")
    return 0


if __name__ == "__main__":
    sys.exit(main())
