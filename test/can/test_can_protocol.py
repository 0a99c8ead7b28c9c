"""The DBC protocol: strict encoding, decoding, raw units (assembler_ros.can.protocol)."""

import can
import numpy as np
import pytest

from assembler_ros.can import protocol as P
from assembler_ros.can.protocol import ActuatorState, Command, Fault, ProtocolError, load_protocol


def received(msg: can.Message, t: float = 12.5) -> can.Message:
    """The frame as a receiver sees it (with a timestamp)."""
    return can.Message(
        arbitration_id=msg.arbitration_id,
        data=msg.data,
        is_extended_id=msg.is_extended_id,
        is_error_frame=msg.is_error_frame,
        timestamp=t,
    )


def test_frame_layout_ids_and_periods(proto):
    by_name = {m.name: m for m in proto.messages}
    assert len(by_name) == 1 + 1 + 8 + 8 + 8 + 3
    assert (
        by_name["HostCommand"].frame_id == 0x010 and by_name["HostCommand"].send_type == "OnEvent"
    )
    assert (
        by_name["HostHeartbeat"].frame_id == 0x080
        and by_name["HostHeartbeat"].send_type == "ControlCycle"
    )
    assert [by_name[f"HostSetpoint{k}"].frame_id for k in range(8)] == list(range(0x100, 0x108))
    assert [by_name[f"LoadCell{k}"].frame_id for k in range(8)] == list(range(0x180, 0x188))
    assert [by_name[f"ActuatorFeedback{k}"].frame_id for k in range(8)] == list(
        range(0x200, 0x208)
    )
    assert (
        by_name["ActuatorStatus2"].frame_id == 0x302
        and by_name["ActuatorStatus2"].cycle_time == 100
    )
    assert all(not m.is_extended_frame and m.length <= 8 for m in proto.messages)
    assert proto.length_range == (0.0, 1.048575)
    assert proto.force_full_scale == 1048.575


def test_raw_units_round_to_um_and_mN():
    assert P.meters_to_um(np.array([0.4804374, 0.0000005])).tolist() == [480437, 0]
    assert P.newtons_to_mN(np.array([-21.7833, 1.0005])).tolist() == [-21783, 1000]
    assert P.um_to_meters(np.array([480437])).tolist() == [0.480437]
    assert P.mN_to_newtons(np.array([-1500])).tolist() == [-1.5]
    with pytest.raises(ProtocolError, match="length of sp0_leg1 is not finite"):
        P.meters_to_um(np.array([0.4, np.nan]))


def test_setpoints_round_trip_per_group(proto):
    lengths = 0.38044 + 0.2 * np.arange(24) / 23
    frames = proto.setpoints(lengths)
    assert [f.arbitration_id for f in frames] == list(range(0x100, 0x108)) and all(
        f.dlc == 8 for f in frames
    )
    decoded = [proto.decode(received(f)) for f in frames]
    assert [d.group for d in decoded] == list(range(8))
    np.testing.assert_allclose(
        np.concatenate([d.positions for d in decoded]), lengths, atol=0.5e-6
    )
    assert decoded[0].timestamp == 12.5


def test_feedback_load_cells_status_round_trip(proto):
    lengths = np.full(24, 0.48)
    forces = np.linspace(-1000.0, 1000.0, 24)
    fb = [proto.decode(received(f)) for f in proto.feedback(lengths)]
    assert isinstance(fb[3], P.FeedbackFrame) and fb[3].positions.tolist() == [0.48] * 3
    lc = [proto.decode(received(f)) for f in proto.load_cells(forces)]
    np.testing.assert_allclose(np.concatenate([d.forces for d in lc]), forces, atol=0.5e-3)
    states = [ActuatorState(k % 4) for k in range(24)]
    faults = [Fault(k % 6) for k in range(24)]
    st = [proto.decode(received(f)) for f in proto.status(states, faults)]
    assert [f.arbitration_id for f in proto.status(states, faults)] == [0x300, 0x301, 0x302]
    assert sum((list(s.states) for s in st), []) == states
    assert sum((list(s.faults) for s in st), []) == faults


def test_command_and_heartbeat(proto):
    assert proto.decode(received(proto.command(Command.QUICK_STOP))).command is Command.QUICK_STOP
    assert proto.decode(received(proto.heartbeat(255))).counter == 255
    assert proto.command(Command.ENABLE).arbitration_id == 0x10


def test_strict_encoding_refuses_out_of_range_never_wraps(proto):
    with pytest.raises(ProtocolError, match=r"HostSetpoint1 \(legs sp0_leg3..sp0_leg5\).*1048575"):
        proto.setpoints(np.concatenate([np.full(3, 0.5), [1.1], np.full(20, 0.5)]))
    with pytest.raises(ProtocolError, match="greater than or equal to 0"):
        proto.feedback(np.full(24, -0.001))
    with pytest.raises(ProtocolError, match="LoadCell7"):
        proto.load_cells(np.concatenate([np.zeros(23), [1048.6]]))
    with pytest.raises(ProtocolError, match="Counter"):
        proto.heartbeat(256)
    with pytest.raises(ProtocolError, match="expected 24 values"):
        proto.setpoints(np.full(23, 0.5))


@pytest.mark.parametrize(
    "msg, reason",
    [
        (
            can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False),
            "0x123: unknown id",
        ),
        (
            can.Message(arbitration_id=0x100, data=bytes(7), is_extended_id=False),
            r"HostSetpoint0 \(0x100\): 7 data bytes",
        ),
        (can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=True), "extended"),
        (
            can.Message(arbitration_id=0x100, is_remote_frame=True, dlc=8, is_extended_id=False),
            "remote frame",
        ),
        (
            can.Message(arbitration_id=0x100, data=bytes(8), is_fd=True, is_extended_id=False),
            "CAN FD",
        ),
        (
            can.Message(
                arbitration_id=0x300, data=bytes([4, 0, 0, 0, 0, 0, 0, 0]), is_extended_id=False
            ),
            r"ActuatorStatus0.State0: undefined value 4",
        ),
        (
            can.Message(
                arbitration_id=0x301,
                data=bytes([0, 6 << 3, 0, 0, 0, 0, 0, 0]),
                is_extended_id=False,
            ),
            r"ActuatorStatus1.Fault1: undefined value 6",
        ),
        (
            can.Message(arbitration_id=0x010, data=bytes([3]), is_extended_id=False),
            "HostCommand.Command: undefined value 3",
        ),
        (
            can.Message(arbitration_id=0x40, data=bytes(3), is_error_frame=True),
            "3 data bytes, expected 8",
        ),
        (
            can.Message(arbitration_id=0x800, data=bytes(8), is_error_frame=True),
            "outside the error classes",
        ),
    ],
)
def test_malformed_frames_raise_protocol_error_with_reason(proto, msg, reason):
    with pytest.raises(ProtocolError, match=reason):
        proto.decode(msg)


def test_error_frames_are_classified(proto):
    bus_off = proto.decode(received(P.error_frame(P.ERR_BUSOFF)))
    assert bus_off.fatal and bus_off.description == "bus-off" and bus_off.timestamp == 12.5
    passive = proto.decode(P.error_frame(P.ERR_CRTL, P.CRTL_RX_PASSIVE))
    assert passive.fatal and passive.description == "controller; controller: rx error-passive"
    warning = proto.decode(P.error_frame(P.ERR_CRTL, P.CRTL_TX_WARNING))
    assert not warning.fatal and "tx warning" in warning.description
    assert not proto.decode(P.error_frame(P.ERR_LOSTARB | P.ERR_ACK)).fatal
    assert proto.decode(P.error_frame(P.ERR_TX_TIMEOUT)).fatal


def test_a_dbc_that_does_not_match_the_code_is_refused(tmp_path):
    text = P.default_dbc_path().read_text()
    broken = tmp_path / "broken.dbc"
    broken.write_text(text.replace("ActuatorFeedback7", "Feedback7"))
    with pytest.raises(ProtocolError, match="message ActuatorFeedback7 is missing"):
        load_protocol(broken)
    renamed = tmp_path / "renamed.dbc"
    renamed.write_text(
        text.replace(
            "SG_ Force2_mN : 42|21@1- (1,0) [-1048576|1048575]",
            "SG_ Force3_mN : 42|21@1- (1,0) [-1048576|1048575]",
            1,
        )
    )
    with pytest.raises(
        ProtocolError, match=r"LoadCell0 has signals \['Force0_mN', 'Force1_mN', 'Force3_mN'\]"
    ):
        load_protocol(renamed)
    wrong_enum = tmp_path / "enum.dbc"
    wrong_enum.write_text(text.replace('2 "QUICK_STOP" ;', '2 "HALT" ;', 1))
    with pytest.raises(ProtocolError, match="HostCommand.Command values"):
        load_protocol(wrong_enum)
    garbage = tmp_path / "garbage.dbc"
    garbage.write_text("not a dbc")
    with pytest.raises(ProtocolError, match="not a valid DBC"):
        load_protocol(garbage)
    with pytest.raises(ProtocolError, match="cannot read"):
        load_protocol(tmp_path / "missing.dbc")
