"""Benchmarks; the results header and the writing of ``results.md`` they share."""

from __future__ import annotations

import datetime
import os
import platform
import sys
from pathlib import Path


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_line(load_before: tuple[float, float, float], details: str = "") -> str:
    """When and where the run was (``details`` after the OS), with the load average
    ``load_before`` (os.getloadavg()) the run started with and the one at this call."""
    n = os.cpu_count()
    load = (
        " / ".join(f"{v:.2f}" for v in load_before),
        " / ".join(f"{v:.2f}" for v in os.getloadavg()),
    )
    return (
        f"Run {datetime.datetime.now().astimezone():%Y-%m-%d %H:%M %Z} "
        f"on {n} cores ({_cpu_model()}), "
        f"Python {platform.python_version()}, {platform.system()} {platform.release()}"
        f"{'; ' + details if details else ''}. "
        f"Load average (1 / 5 / 15 min) {load[0]} before, {load[1]} "
        f"after (the machine's other work included; {n} = every core busy)."
    )


def write_results(out_dir: str | Path, lines: list[str], label: str) -> Path:
    """``out_dir/results.md`` from ``lines``; says so on stderr as ``bench <label>``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "results.md"
    path.write_text("\n".join(lines).rstrip("\n") + "\n")
    print(f"bench {label}: wrote {path}", file=sys.stderr)
    return path
