"""Plots of plans (matplotlib, written to PNG).

The right panel of the paper's Figure 9 (max |leg force| and max plate distance to the goal
along a path: :func:`draw_progress`, used by :func:`plot_trajectory` for one plan and by
``bench.bent_over`` for two), and measured against predicted forces along an execution.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Sequence

import numpy as np

from assembler_ros.core.config import AssemblerConfig
from assembler_ros.core.planner import PlanResult
from assembler_ros.core.trajectory import plate_distance


@dataclasses.dataclass(frozen=True)
class Progress:
    """One path's progression, K waypoints: x (K,) the abscissa (s, or a fraction of the
    motion); force (K,) N, max |leg force|; distance (K,) m, the largest global-frame
    plate distance to the path's last pose (26); label names the path in the legend ("" for
    a lone path); ls: its line style."""

    x: np.ndarray
    force: np.ndarray
    distance: np.ndarray
    label: str = ""
    ls: str = "-"


def draw_progress(ax, curves: Sequence[Progress], force_max: float, legend_loc: str):
    """Max |leg force| (N, left axis, with f_max) and max plate distance to the goal (m, a
    twin right axis) of each path on ``ax``, one legend for both axes. Returns the twin."""
    twin = ax.twinx()
    for c in curves:
        name = f", {c.label}" if c.label else ""
        ax.plot(c.x, c.force, color="tab:red", ls=c.ls, label=f"max |leg force|{name}")
        twin.plot(
            c.x, c.distance, color="tab:blue", ls=c.ls, label=f"max plate distance to goal{name}"
        )
    ax.axhline(force_max, color="tab:red", ls=":", lw=0.8, label="f_max")
    ax.set_ylabel("force (N)", color="tab:red")
    twin.set_ylabel("distance (m)", color="tab:blue")
    lines = ax.get_lines() + twin.get_lines()
    ax.legend(lines, [str(ln.get_label()) for ln in lines], fontsize=8, loc=legend_loc)
    return twin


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
    force = np.array([r.max_force for r in reports])
    dist = np.array([plate_distance(r.T_base_plate, goal)[0] for r in reports])
    fig, ax = plt.subplots(figsize=(8, 4))
    draw_progress(ax, [Progress(x, force, dist)], config.force_max, "upper center")
    ax.set_xlabel("time (s)" if result.timing is not None else "waypoint")
    m, p = result.metrics, result.planned_metrics
    ax.set_title(
        title
        or f"{result.method}: max {m.max_force:.0f} N, energy {m.energy:.0f} J; behaved "
        f"{p.behaved} as planned, {m.behaved} along every waypoint",
        fontsize=10,
    )
    return save_figure(fig, path)


NARROW_DECADES = 20.0  # a factor axis spanning less than this ratio is labelled densely


def draw_factor_share(ax, factors: np.ndarray, label: str, colour: str) -> None:
    """The share (%) of cases whose improvement factor is at least x, against x."""
    f = np.sort(factors)
    ax.plot(f, 100 * (1 - np.arange(len(f)) / len(f)), color=colour, label=f"{label} ({len(f)})")


def factor_axes(ax, title: str, xlabel: str, cases: str, reference: float, note: str) -> None:
    """A panel B of Figures 7, 10 and 11: log factor axis labelled 1, 2, 5, 10, ...; the
    share of ``cases`` on y; a dotted line at ``reference`` (``note`` in the legend)."""
    ax.axvline(reference, color="k", ls=":", lw=0.8, label=note)
    ax.set(xscale="log", ylim=(0, 101), title=title, xlabel=xlabel)
    ax.set_ylabel(f"% of {cases} with at least this factor")
    low, high = ax.get_xlim()
    log_ticks(ax.xaxis, dense=high / low < NARROW_DECADES)
    ax.legend(fontsize=7)


def log_ticks(axis, dense: bool = False) -> None:
    """A log axis labelled at 1, 2 and 5 times each power of ten (``dense``: at evenly
    spaced round values, for a range within about a decade), in plain numbers (the default
    labels only the powers, or crowds the minor ticks)."""
    import matplotlib.ticker

    axis.set_major_locator(
        matplotlib.ticker.MaxNLocator(7)
        if dense
        else matplotlib.ticker.LogLocator(subs=(1.0, 2.0, 5.0))
    )
    axis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
    axis.set_minor_formatter(matplotlib.ticker.NullFormatter())


def save_figure(fig, path: str | Path) -> Path:
    """``fig`` laid out, written to ``path`` (PNG, 110 dpi) and closed."""
    import matplotlib.pyplot as plt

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


def plot_leg_failure(
    times: np.ndarray,
    lengths: np.ndarray,
    efforts: np.ndarray,
    leg: int,
    events: list[tuple[float, str]],
    force_max: float,
    path: str | Path,
    name: str,
) -> Path:
    """A run with a failed leg: max |leg force| and every leg's length against time, the
    failed leg highlighted and each event (the failure, the stop, the new motion) marked.

    Args:
        times: (K,) s since the first execute; lengths (K, 24) m; efforts (K, 24) N.
        leg: the failed leg's flat index; events: (s, label).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    if len(times):
        top.plot(times, np.abs(efforts).max(axis=1), color="tab:red", label="max |leg force|")
        others = [k for k in range(lengths.shape[1]) if k != leg]
        bottom.plot(times, lengths[:, others], color="0.75", lw=0.7)
        bottom.plot([], [], color="0.75", lw=0.7, label="the other legs")
        bottom.plot(times, lengths[:, leg], color="tab:purple", lw=2.0, label=f"{name} (failed)")
    top.axhline(force_max, color="tab:red", ls=":", lw=0.8, label="f_max")
    for k, (t, label) in enumerate(events):
        colour = f"C{k + 2}"
        for ax in (top, bottom):
            ax.axvline(t, color=colour, ls="--", lw=1.0)
        top.plot([], [], color=colour, ls="--", label=f"{t:.1f} s: {label}")
    top.set(ylabel="force (N)", title=f"Leg failure: {name} sticks, is locked, the motion goes on")
    bottom.set(xlabel="time since the first execute (s)", ylabel="leg length (m)")
    top.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    if len(times):  # no samples, no lines to name
        bottom.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return save_figure(fig, path)
