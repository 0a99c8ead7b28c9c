"""The injectable transmit-buffer-full bus (assembler_ros.sim.faulty_bus)."""

import errno
import uuid

import can
import pytest

from assembler_ros.sim.faulty_bus import FaultyBus


def test_send_fails_with_enobufs_while_full_and_recovers():
    channel = f"fb-{uuid.uuid4().hex[:8]}"
    bus, peer = FaultyBus(channel), can.Bus(interface="virtual", channel=channel)
    try:
        msg = can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=False)
        bus.send(msg)
        assert peer.recv(1.0) is not None
        bus.fill_tx_buffer()
        with pytest.raises(can.CanOperationError) as info:
            bus.send(msg)
        assert info.value.error_code == errno.ENOBUFS and "No buffer space" in str(info.value)
        assert bus.refused == 1 and peer.recv(0.05) is None
        bus.fill_tx_buffer(False)
        bus.send(msg)
        assert peer.recv(1.0) is not None
    finally:
        bus.shutdown()
        peer.shutdown()
