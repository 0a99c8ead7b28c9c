"""Plan plots (assembler_ros.plotting): a PNG for a planned path, an error without one."""

import numpy as np
import pytest

from assembler_ros.cli import BENT_OVER_GOAL
from assembler_ros.core.planner import PlanSettings, PlanStatus, plan
from assembler_ros.plotting import plot_trajectory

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
