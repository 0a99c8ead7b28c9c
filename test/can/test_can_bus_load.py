"""Bus-load arithmetic (assembler_ros.can.bus_load)."""

import pytest

from assembler_ros.can.bus_load import bus_load, frame_bits
from assembler_ros.can.protocol import ProtocolError


def test_worst_case_frame_bits():
    assert frame_bits(0) == 55 and frame_bits(1) == 65 and frame_bits(8) == 135
    with pytest.raises(ValueError, match="0..8"):
        frame_bits(9)


def test_load_at_100_and_200_hz_matches_the_documented_arithmetic(proto):
    # per cycle: heartbeat 65 + 24 eight-byte frames x 135 = 3305 bits;
    # fixed: status 3 x 135 x 10 Hz + command 65 x 10 Hz = 4700 bit/s
    low = bus_load(proto, 100.0)
    assert low.bits_per_s == pytest.approx(100 * 3305 + 4700)
    assert low.frames_per_s == pytest.approx(100 * 25 + 40)
    assert low.load == pytest.approx(0.3352) and low.ok
    high = bus_load(proto, 200.0)
    assert high.load == pytest.approx(0.6657) and high.ok
    assert high.max_rate_hz == pytest.approx((0.7e6 - 4700) / 3305)
    assert (
        "66.6% of 1 Mbit/s at 200 Hz" in high.describe()
        and "within the 70% limit" in high.describe()
    )


def test_a_rate_over_the_limit_is_flagged(proto):
    too_fast = bus_load(proto, 250.0)
    assert not too_fast.ok and "EXCEEDS the 70% limit" in too_fast.describe()
    assert not bus_load(proto, 100.0, bitrate=250_000).ok
    assert bus_load(proto, 100.0, max_load=0.3).ok is False


def test_bad_arguments_and_frames_without_a_rate(proto):
    with pytest.raises(ValueError, match="rate_hz > 0"):
        bus_load(proto, 0.0)
    status = proto.db.get_message_by_name("ActuatorStatus0")
    saved = status.cycle_time
    status.cycle_time = None
    try:
        with pytest.raises(
            ProtocolError, match="ActuatorStatus0: send type 'Cyclic' with cycle time None"
        ):
            bus_load(proto, 100.0)
    finally:
        status.cycle_time = saved
