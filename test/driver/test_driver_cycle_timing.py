"""Cycle timing statistics on synthetic cycle times (assembler_ros.driver.cycle_timing)."""

import numpy as np
import pytest

from assembler_ros.driver.cycle_timing import CycleTimer


def test_rate_jitter_and_work_from_recorded_cycles():
    timer = CycleTimer(period=0.01, window=100)
    assert timer.stats().rate_hz == 0.0
    late = {10: 0.002, 50: 0.0005}
    for k in range(101):
        t = 0.01 * k + late.get(k, 0.0)
        timer.started(t)
        timer.finished(t + 0.0002)
    s = timer.stats()
    assert s.cycles == 101 and s.window == 100
    assert s.rate_hz == pytest.approx(100.0)
    assert s.jitter_max == pytest.approx(0.002) and s.jitter_p50 == pytest.approx(0.0, abs=1e-12)
    assert s.jitter_p99 == pytest.approx(
        np.percentile([0.002, 0.002, 0.0005, 0.0005] + [0.0] * 96, 99)
    )
    assert s.work_p99 == pytest.approx(0.0002)
    timer.overran(3)
    timer.reset(0.005)
    assert timer.stats().overruns == 3 and timer.stats().window == 0 and timer.period == 0.005
