"""Decoder fuzz: any frame decodes or raises ProtocolError, nothing else (hypothesis)."""

import can
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from assembler_ros.can.protocol import ProtocolError, load_protocol

PROTO = load_protocol()
KNOWN_IDS = [m.frame_id for m in PROTO.messages]


@st.composite
def frames(draw):
    extended = draw(st.booleans())
    error = draw(st.booleans())
    remote = not error and draw(st.booleans())
    fd = not error and not remote and draw(st.booleans())
    arbitration_id = draw(
        st.one_of(st.sampled_from(KNOWN_IDS), st.integers(0, 0x1FFFFFFF if extended else 0x7FF))
    )
    size = draw(
        st.sampled_from(
            [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64] if fd else range(9)
        )
    )
    data = b"" if remote else draw(st.binary(min_size=size, max_size=size))
    dlc = draw(st.one_of(st.just(len(data) if not remote else size), st.integers(0, 15)))
    return can.Message(
        arbitration_id=arbitration_id,
        is_extended_id=extended,
        is_error_frame=error,
        is_remote_frame=remote,
        is_fd=fd,
        data=data,
        dlc=dlc,
        check=False,
        timestamp=draw(st.floats(0, 2e9)),
    )


@settings(max_examples=1500, deadline=None)
@given(frames())
def test_random_frames_decode_or_raise_protocol_error(msg):
    try:
        frame = PROTO.decode(msg)
    except ProtocolError as e:
        assert str(e)
        return
    # what decoded is well-formed: finite SI values of the right shape
    for name in ("positions", "forces"):
        if hasattr(frame, name):
            values = getattr(frame, name)
            assert values.shape == (3,) and np.all(np.isfinite(values))


@settings(max_examples=500, deadline=None)
@given(st.sampled_from(KNOWN_IDS), st.binary(min_size=8, max_size=8))
def test_every_valid_frame_re_encodes_to_its_signal_bits(frame_id, payload):
    m = PROTO.db.get_message_by_frame_id(frame_id)
    data = payload[: m.length]
    try:
        frame = PROTO.decode(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))
    except ProtocolError as e:
        assert "undefined value" in str(e)  # only an enum outside its value table
        return
    raw = m.decode(data, decode_choices=False, scaling=False)
    assert (
        m.decode(m.encode(raw, scaling=False, strict=True), decode_choices=False, scaling=False)
        == raw
    )
    assert getattr(frame, "group", 0) == (frame_id & 0xF if frame_id >= 0x100 else 0)
