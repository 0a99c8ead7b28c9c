"""Plots of plans (matplotlib, written to PNG): the paper's Figure 9 for one trajectory."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.planner import PlanResult
from assembler_ros.core.trajectory import plate_distance


def plot_trajectory(
    config: AssemblerConfig, result: PlanResult, path: str | Path, title: str = ""
) -> Path:
    """Max |leg force| and the largest plate distance to the goal stack along the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if result.path is None or result.metrics is None or result.planned_metrics is None:
        raise ValueError(f"nothing to plot: {result.status.value} ({result.reason})")
    reports = result.path.reports
    x = result.timing.times if result.timing is not None else np.arange(len(reports))
    goal = reports[-1].T_base_plate
    force = [r.max_force for r in reports]
    dist = [plate_distance(r.T_base_plate, goal)[0] for r in reports]
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(x, force, color="tab:red", label="max |leg force|")
    ax.axhline(config.force_max, color="tab:red", ls=":", lw=0.8, label="f_max")
    ax.set_xlabel("time (s)" if result.timing is not None else "waypoint")
    ax.set_ylabel("force (N)", color="tab:red")
    ax2 = ax.twinx()
    ax2.plot(x, dist, color="tab:blue", label="max plate distance to goal")
    ax2.set_ylabel("distance (m)", color="tab:blue")
    m, p = result.metrics, result.planned_metrics
    ax.set_title(
        title
        or f"{result.method}: max {m.max_force:.0f} N, energy {m.energy:.0f} J; behaved "
        f"{p.behaved} as planned, {m.behaved} along every waypoint",
        fontsize=10,
    )
    lines = ax.get_lines() + ax2.get_lines()
    ax.legend(lines, [str(ln.get_label()) for ln in lines], fontsize=8, loc="upper center")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_execution(
    times: np.ndarray,
    measured: np.ndarray,
    predicted: np.ndarray,
    force_max: float,
    path: str | Path,
    title: str = "",
) -> Path:
    """Measured (load cells) against predicted (planner's statics) leg forces along an executed
    motion.

    Args:
        times: (K,) s since execute.
        measured, predicted: (K, 24) leg forces, N, compression positive.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6), sharex=True, height_ratios=(2, 1))
    top.plot(
        times, np.abs(measured).max(axis=1), color="tab:red", label="max |leg force|, measured"
    )
    top.plot(
        times,
        np.abs(predicted).max(axis=1),
        color="black",
        ls="--",
        lw=1.0,
        label="max |leg force|, predicted",
    )
    top.axhline(force_max, color="tab:red", ls=":", lw=0.8, label="f_max")
    top.set_ylabel("force (N)")
    top.legend(fontsize=8)
    top.set_title(title, fontsize=10)
    bottom.plot(times, np.abs(measured - predicted).max(axis=1), color="tab:blue")
    bottom.set_ylabel("max |measured - predicted| (N)", fontsize=8)
    bottom.set_xlabel("time since execute (s)")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
