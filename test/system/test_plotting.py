"""Plan plots (assembler_ros.plotting): a PNG for a planned path, an error without one."""

import numpy as np
import pytest

from assembler_ros.cli import BENT_OVER_GOAL
from assembler_ros.core.planner import PlanSettings, PlanStatus, plan
from assembler_ros.plotting import plot_leg_failure, plot_trajectory

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"  # the 8 bytes every PNG file starts with
FIG9_GOAL = np.array(BENT_OVER_GOAL)
FIG9_START = FIG9_GOAL * [-1, -1, 1, 1, 1, 1]
SHORT_GOAL = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])  # within reach, too short for 4 SPs


def test_plot_of_an_ok_plan_is_a_png(config, tmp_path):
    result = plan(config, FIG9_GOAL, FIG9_START, PlanSettings(method="naive"))
    assert result.status is PlanStatus.OK, result.reason
    out = plot_trajectory(config, result, tmp_path / "fig9.png")
    assert out == tmp_path / "fig9.png"
    data = out.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert len(data) > 1000  # an image, not just a header
    titled = plot_trajectory(config, result, str(tmp_path / "titled.png"), title="Figure 9, naive")
    assert titled.read_bytes()[:8] == PNG_SIGNATURE


def test_plot_of_a_failed_plan_raises(config, tmp_path):
    result = plan(config, SHORT_GOAL, FIG9_START, PlanSettings(method="naive"))
    assert result.status is PlanStatus.GOAL_INFEASIBLE
    with pytest.raises(ValueError, match="goal_infeasible"):
        plot_trajectory(config, result, tmp_path / "none.png")
    assert not (tmp_path / "none.png").exists()


def test_leg_failure_plot_marks_the_events_even_without_samples(tmp_path):
    t = np.linspace(0.0, 10.0, 200)
    lengths = 0.45 + 0.01 * np.sin(np.outer(t, np.arange(1, 25) / 10))
    lengths[t > 4.0, 9] = lengths[t <= 4.0, 9][-1]  # sp1_leg3 stops at 4 s
    efforts = 300 + 10 * np.cos(np.outer(t, np.ones(24)))
    events = [(4.0, "sp1_leg3 sticks"), (4.3, "safety stop"), (7.0, "executing")]
    out = plot_leg_failure(t, lengths, efforts, 9, events, 889.6, tmp_path / "a.png", "sp1_leg3")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000
    empty = plot_leg_failure(
        np.zeros(0), np.zeros((0, 24)), np.zeros((0, 24)), 9, [], 889.6, tmp_path / "b.png", "x"
    )
    assert empty.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
