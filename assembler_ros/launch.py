"""A plain-Python launcher (no launch_ros here): the stack's nodes as child processes.

``launch/sim.py`` and ``launch/hardware.py`` are thin scripts over :func:`main`:

- ``sim``: leg_driver with the simulator in a process of its own (``simulate:=true``; both
  on the ``ipc`` bus, ``sim.ipc_bus``), state, planner;
- ``hardware``: leg_driver on SocketCAN ``can0`` (``--channel`` to change), state, planner.

One process per node, each with its parameter file from ``config/`` (``--config-dir`` for
another set) and the overrides here; their output is relayed line by line, prefixed with
the node's name. Ctrl-C or SIGTERM signals the leg driver first (its safe stop brakes and
holds the legs, on its own), then the planner and state node at once, all with SIGINT and a
bounded wait before SIGTERM and SIGKILL: no other node's shutdown delays the brake. If the
leg driver exits on its own the rest are stopped; a planner or state node that dies is
reported and the driver runs on. Exit status: 0 after a clean stop of every node, else 1.
"""

from __future__ import annotations

import argparse
import ctypes
import dataclasses
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO, Sequence

from assembler_ros.core.config import default_config_path

#: Signal order: the leg driver (the safe stop brakes the legs) first, then the rest at once.
DRIVER = "leg_driver"
STOP_ORDER = (DRIVER, "planner", "state")
EXIT_POLL = 0.02  # s between looks at the stopping processes
STOP_TIMEOUT = 10.0  # s after SIGINT before SIGTERM, then as long again before SIGKILL
WATCH_PERIOD = 0.2  # s between looks at the running nodes for one that exited
RELAY_JOIN = 2.0  # s for an output relay thread to drain a stopped node's last lines
_PR_SET_PDEATHSIG = 1


@dataclasses.dataclass(frozen=True)
class NodeSpec:
    """One node process: ``python -m module --ros-args --params-file params -p k:=v ...``."""

    name: str
    module: str
    params: Path
    overrides: tuple[tuple[str, str], ...] = ()

    def command(self) -> list[str]:
        cmd = [
            sys.executable,
            "-u",
            "-m",
            self.module,
            "--ros-args",
            "--params-file",
            str(self.params),
        ]
        for key, value in self.overrides:
            cmd += ["-p", f"{key}:={value}"]
        return cmd


def stack(
    variant: str,
    config_dir: Path,
    channel: str | None = None,
    assembler_config: Path | None = None,
) -> list[NodeSpec]:
    """The nodes of the ``sim`` or ``hardware`` variant, parameters from ``config_dir``."""
    if variant not in ("sim", "hardware"):
        raise ValueError(f"variant must be 'sim' or 'hardware', got {variant!r}")
    for name in ("leg_driver", "state", "planner"):
        if not (config_dir / f"{name}.yaml").is_file():
            raise FileNotFoundError(f"--config-dir: {config_dir / (name + '.yaml')} not found")
    robot = (("assembler_config", str(assembler_config)),) if assembler_config else ()
    # simulate: the leg driver starts the simulator in a process of its own, on the ipc bus
    if variant == "sim":
        bus = (("interface", "virtual"), ("channel", channel or "assembler"), ("simulate", "true"))
    else:
        bus = (("interface", "socketcan"), ("channel", channel or "can0"), ("simulate", "false"))
    return [
        NodeSpec(
            name,
            f"assembler_ros.nodes.{name}",
            config_dir / f"{name}.yaml",
            (bus if name == "leg_driver" else ()) + robot,
        )
        for name in ("leg_driver", "state", "planner")
    ]


def _child_setup() -> None:
    """In the child before exec: default, unblocked SIGINT / SIGTERM (a mask or SIG_IGN
    survives exec, and the parent's threads, rclpy's among them, may block them), and
    SIGTERM if the launcher is killed outright (Linux PR_SET_PDEATHSIG; SIGKILL runs no
    finally)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


class Launch:
    """The running processes of a stack; ``out`` receives their relayed output."""

    def __init__(self, specs: Sequence[NodeSpec], out: IO[str] = sys.stdout) -> None:
        self.specs = list(specs)
        self.out = out
        self.processes: dict[str, subprocess.Popen] = {}
        self._relays: list[threading.Thread] = []
        self._lock = threading.Lock()

    def start(self) -> "Launch":
        for spec in self.specs:
            # own session: a terminal's Ctrl-C reaches the launcher only, which stops the
            # nodes in STOP_ORDER rather than all at once
            p = subprocess.Popen(
                spec.command(),
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                bufsize=1,
                start_new_session=True,
                preexec_fn=_child_setup,
            )
            self.processes[spec.name] = p
            relay = threading.Thread(target=self._relay, args=(spec.name, p.stdout), daemon=True)
            relay.start()
            self._relays.append(relay)
            self._say(f"started {spec.name} (pid {p.pid}): {' '.join(spec.command()[2:])}")
        return self

    def _say(self, text: str, name: str = "launch") -> None:
        with self._lock:
            print(f"[{name}] {text}", file=self.out, flush=True)

    def _relay(self, name: str, stream: IO[str]) -> None:
        for line in stream:
            self._say(line.rstrip("\n"), name)

    def exited(self) -> dict[str, int]:
        """Nodes that have exited, with their exit status."""
        return {n: p.returncode for n, p in self.processes.items() if p.poll() is not None}

    def wait(self, stop_event: threading.Event) -> None:
        """Block until ``stop_event`` is set or the leg driver exits. A planner or state node
        that dies is reported and left dead: the driver finishes or holds its motion under
        its own safety monitor, and stopping it would gain nothing."""
        reported: set[str] = set()
        while not stop_event.wait(WATCH_PERIOD):
            gone = self.exited()
            for name in sorted(set(gone) - reported - {DRIVER}):
                self._say(
                    f"{name} exited with {gone[name]}; "
                    "the leg driver runs on (Ctrl-C stops the stack)"
                )
                reported.add(name)
            if DRIVER in gone or (gone and DRIVER not in self.processes):
                self._say(f"{DRIVER} exited with {gone.get(DRIVER)}: stopping the rest")
                return

    def stop(self, timeout: float = STOP_TIMEOUT) -> dict[str, int]:
        """Stop every node: SIGINT to all, in STOP_ORDER, then SIGTERM and SIGKILL to those still
        running ``timeout`` s after the last; each exit is reported as it happens. Their exit
        statuses."""
        order = sorted(
            self.processes,
            key=lambda n: STOP_ORDER.index(n) if n in STOP_ORDER else len(STOP_ORDER),
        )
        for name in order:
            if self.processes[name].poll() is not None:
                self._say(f"{name} stopped (exit {self.processes[name].returncode})")
        pending = [n for n in order if self.processes[n].poll() is None]
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if not pending:
                break
            self._say(f"stopping: {sig.name} to {', '.join(pending)}")
            for name in pending:
                self.processes[name].send_signal(sig)
            deadline = time.monotonic() + timeout
            while pending and (sig is signal.SIGKILL or time.monotonic() < deadline):
                for name in [n for n in pending if self.processes[n].poll() is not None]:
                    pending.remove(name)
                    self._say(f"{name} stopped (exit {self.processes[name].returncode})")
                time.sleep(EXIT_POLL)
            for name in pending:
                self._say(f"{name} still running {timeout:g} s after {sig.name}")
        for relay in self._relays:
            relay.join(RELAY_JOIN)
        return {n: p.returncode for n, p in self.processes.items()}


def packaged_config_dir() -> Path:
    return default_config_path().parent


def parser(variant: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=f"launch/{variant}.py",
        description=f"Start the {variant} Assembler stack: leg_driver, state, planner.",
    )
    p.add_argument(
        "--config-dir",
        type=Path,
        default=None,
        help="folder with leg_driver.yaml, state.yaml, planner.yaml "
        "(default: the packaged config/)",
    )
    p.add_argument(
        "--assembler-config",
        type=Path,
        default=None,
        help="robot description for every node (default: the packaged config/assembler.yaml)",
    )
    p.add_argument(
        "--channel",
        default=None,
        help="CAN channel (sim: virtual channel name 'assembler'; hardware: 'can0')",
    )
    return p


def main(variant: str, argv: list[str] | None = None) -> int:
    args = parser(variant).parse_args(argv)
    try:
        specs = stack(
            variant, args.config_dir or packaged_config_dir(), args.channel, args.assembler_config
        )
    except (ValueError, FileNotFoundError) as e:
        print(f"launch/{variant}.py: error: {e}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    launch = Launch(specs)
    try:
        launch.start()
        launch.wait(stop)
    finally:
        codes = launch.stop()
    clean = stop.is_set() and all(rc in (0, -signal.SIGINT) for rc in codes.values())
    return 0 if clean else 1


def run_script(variant: str) -> None:
    """Entry of ``launch/<variant>.py``, installed or run from a source tree."""
    sys.exit(main(variant, sys.argv[1:]))
