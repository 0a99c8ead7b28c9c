"""The ``ipc`` python-can bus between processes (assembler_ros.sim.ipc_bus; AF_UNIX, no IP)."""

import multiprocessing
import os
import signal
import socket
import time

import can
import pytest

from assembler_ros.sim import ipc_bus
from assembler_ros.sim.ipc_bus import HEADER, MAGIC, slot_name

SPAWN = multiprocessing.get_context("spawn")  # a fresh interpreter: no bus state inherited by fork
FRAMES = [  # every field the bus carries
    can.Message(arbitration_id=0x123, data=b"\x01\x02\x03", is_extended_id=False),
    can.Message(arbitration_id=0x1ABCDEF0, data=bytes(8), is_extended_id=True),
    can.Message(arbitration_id=0x7FF, is_remote_frame=True, dlc=4, is_extended_id=False),
    can.Message(
        arbitration_id=0x40, data=bytes(range(8)), is_error_frame=True, is_extended_id=True
    ),
    can.Message(
        arbitration_id=0x10,
        data=bytes(range(64)),
        is_fd=True,
        bitrate_switch=True,
        error_state_indicator=True,
        is_extended_id=False,
    ),
    can.Message(arbitration_id=0x0, data=b"", is_extended_id=False),
]


def fields(msg: can.Message) -> tuple:
    return (
        msg.arbitration_id,
        msg.is_extended_id,
        msg.is_remote_frame,
        msg.is_error_frame,
        msg.is_fd,
        msg.bitrate_switch,
        msg.error_state_indicator,
        msg.dlc,
        bytes(msg.data),
    )


def _peer(channel, conn, send_ids, expect):
    """Another process's peer: joins and says so, waits for the go, sends one frame per id
    of ``send_ids``, reports (fields, timestamp, channel) of the first ``expect`` frames it
    receives, then waits for the word to leave."""
    bus = can.Bus(interface="ipc", channel=channel)
    conn.send("joined")
    conn.recv()
    for i in send_ids:
        bus.send(can.Message(arbitration_id=i, data=bytes([i]), is_extended_id=False))
    got, deadline = [], time.monotonic() + 10.0
    while len(got) < expect and time.monotonic() < deadline:
        if (msg := bus.recv(0.1)) is not None:
            got.append((fields(msg), msg.timestamp, msg.channel))
    conn.send(got)
    conn.recv()
    bus.shutdown()


class Peers:
    """Peer processes on one channel, each driven over a pipe."""

    def __init__(self, channel, *specs):
        self.pipes, self.processes = [], []
        for send_ids, expect in specs:
            mine, theirs = SPAWN.Pipe()
            process = SPAWN.Process(
                target=_peer, args=(channel, theirs, send_ids, expect), daemon=True
            )
            process.start()
            self.pipes.append(mine)
            self.processes.append(process)
        for pipe in self.pipes:
            assert pipe.poll(30.0), "a peer process did not join"
            assert pipe.recv() == "joined"

    def go(self):
        for pipe in self.pipes:
            pipe.send("go")

    def reports(self):
        out = []
        for pipe in self.pipes:
            assert pipe.poll(15.0), "a peer process did not report"
            out.append(pipe.recv())
        return out

    def close(self):
        for pipe, process in zip(self.pipes, self.processes):
            if process.is_alive():
                pipe.send("leave")
            process.join(5.0)
            if process.is_alive():
                process.kill()
                process.join()


@pytest.fixture
def peers(channel):
    made = []

    def make(*specs):
        made.append(Peers(channel, *specs))
        return made[-1]

    yield make
    for p in made:
        p.close()


def test_frames_cross_processes_intact(channel, peers):
    with can.Bus(interface="ipc", channel=channel) as bus:
        other = peers(([], len(FRAMES)))
        other.go()
        t0 = time.time()
        for msg in FRAMES:
            bus.send(msg)
        t1 = time.time()
        (got,) = other.reports()
    assert [f for f, _, _ in got] == [fields(m) for m in FRAMES]
    assert all(t0 <= t <= t1 for _, t, _ in got)  # stamped by the sender at send, epoch s
    assert {c for _, _, c in got} == {channel}


def test_every_frame_reaches_every_other_peer(channel, peers):
    with can.Bus(interface="ipc", channel=channel) as sniffer:
        two = peers(
            ([1], 2), ([2], 2)
        )  # each of them sends one frame and hears the other's and ours
        assert sniffer.peers == 2
        two.go()
        sniffer.send(can.Message(arbitration_id=3, data=b"\x03", is_extended_id=False))
        heard = sorted(fields(m)[0] for m in iter(lambda: sniffer.recv(1.0), None))
        reports = two.reports()
    assert heard == [1, 2]  # not our own
    assert [sorted(f[0] for f, _, _ in r) for r in reports] == [[2, 3], [1, 3]]


def test_a_frame_no_controller_could_send_is_refused(channel):
    with can.Bus(interface="ipc", channel=channel) as bus:
        for msg, reason in [
            (
                can.Message(arbitration_id=1, data=bytes(9), is_extended_id=False),
                "9 data bytes exceed the classic CAN maximum of 8",
            ),
            (
                can.Message(arbitration_id=1, data=bytes(65), is_fd=True),
                "65 data bytes exceed the CAN FD maximum",
            ),
            (
                can.Message(arbitration_id=0x800, is_extended_id=False),
                "arbitration id 0x800 does not fit 11 bits",
            ),
        ]:
            with pytest.raises(ValueError, match=reason):
                bus.send(msg)


def test_malformed_and_oversized_frames_are_clear_errors_and_the_bus_goes_on(channel):
    with can.Bus(interface="ipc", channel=channel) as bus:
        raw = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        raw.connect(slot_name(channel, 0))  # a peer that does not speak the protocol
        try:
            raw.send(b"junk")
            with pytest.raises(
                can.CanOperationError, match="malformed frame: 4 bytes without the 16-byte header"
            ):
                bus.recv(1.0)
            raw.send(HEADER.pack(MAGIC, 0, 0.0, 1, 8) + bytes(200))
            with pytest.raises(
                can.CanOperationError, match="malformed frame: longer than 80 bytes"
            ):
                bus.recv(1.0)
            raw.send(HEADER.pack(MAGIC, 0, 0.0, 1, 9) + bytes(9))
            with pytest.raises(can.CanOperationError, match="malformed frame: 9 data bytes"):
                bus.recv(1.0)
            raw.send(ipc_bus.pack(FRAMES[0], 1.0))
            assert fields(bus.recv(1.0)) == fields(FRAMES[0])
        finally:
            raw.close()


def test_a_dead_peer_neither_hangs_nor_fails_the_others(channel, peers):
    with can.Bus(interface="ipc", channel=channel) as bus:
        other = peers(([], 1))
        assert bus.peers == 1
        os.kill(other.processes[0].pid, signal.SIGKILL)
        other.processes[0].join(5.0)
        t0 = time.monotonic()
        bus.send(FRAMES[0])  # to nobody now: no error, as on a bus whose other node is off
        assert bus.recv(0.2) is None and time.monotonic() - t0 < 1.0
        assert bus.peers == 0


def test_slots_run_out_with_a_clear_error_and_shutdown_is_final(channel):
    buses = [can.Bus(interface="ipc", channel=channel) for _ in range(ipc_bus.MAX_PEERS)]
    try:
        with pytest.raises(
            can.CanInitializationError, match=f"all {ipc_bus.MAX_PEERS} peer slots are taken"
        ):
            can.Bus(interface="ipc", channel=channel)
        assert buses[0].peers == ipc_bus.MAX_PEERS - 1
    finally:
        for bus in buses:
            bus.shutdown()
    with pytest.raises(can.CanOperationError, match="is shut down"):
        buses[0].send(FRAMES[0])
    with pytest.raises(ValueError, match="channel must be a name of 1..80 bytes"):
        can.Bus(interface="ipc", channel="")
