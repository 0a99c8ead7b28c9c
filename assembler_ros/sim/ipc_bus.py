"""``ipc``: a python-can bus between the processes of one machine, over AF_UNIX sockets.

python-can's ``virtual`` bus only reaches buses of the same process, SocketCAN ``vcan``
needs AF_CAN in the kernel, and ``udp_multicast`` is IP traffic. This bus joins the peers
of a channel into a full mesh of SOCK_SEQPACKET connections in Linux's abstract socket
namespace (no files; scoped to the network namespace; a name is freed when its process
dies), so every frame a peer sends reaches every other peer in one hop, with no broker
process and no thread:

- a peer listens on the first free slot name ``\\0assembler-can/<channel>/<k>``
  (k < MAX_PEERS) and connects to every other slot that is bound; joins are serialised by
  holding the name ``.../join`` (bound, never listened on), so each pair of peers has
  exactly one connection;
- :meth:`IpcBus.send` first accepts pending connections (so a peer whose constructor has
  returned receives every frame sent after that), then writes the frame to each connection
  without blocking: a peer whose receive queue is full (SO_SNDBUF, about 2600 frames)
  misses it, counted in ``overflows``, as a SocketCAN receiver with a full buffer does;
- :meth:`IpcBus.recv` waits on the listener and the connections with ``select`` (its
  timeout has microsecond resolution; ``poll``'s has milliseconds, which would show in the
  driver's cycle timing). A peer that has gone is dropped from the mesh.

``can.Bus(interface="ipc", channel="assembler")`` (entry point ``can.interface`` in
setup.py). One frame is one SEQPACKET message: :data:`HEADER` (magic, flags, timestamp
epoch s stamped by the sender at send, arbitration id, dlc) then the data bytes (0..64).
A frame that does not parse is a :class:`can.CanOperationError` from ``recv``.
"""

from __future__ import annotations

import errno
import select
import socket
import struct
import threading
import time

import can

MAX_PEERS = 16  # slots per channel
NAME_PREFIX = b"\0assembler-can/"
CHANNEL_MAX = 80  # bytes of a channel name (an abstract socket name holds 107)
JOIN_TIMEOUT = 2.0  # s to wait for another peer's join to finish
CONNECT_TIMEOUT = 1.0  # s for one connect (a peer that no longer accepts)
SEND_BUFFER = 1 << 21  # bytes of queued frames per connection (kernel-capped by wmem_max)
HEADER = struct.Struct("<2sBdIB")  # magic, flags, timestamp (epoch s), arbitration id, dlc
MAGIC = b"C1"
DATA_MAX = 64  # bytes, CAN FD
CLASSIC_MAX = 8  # bytes, classic CAN
STANDARD_ID_BITS = 11  # arbitration id width, classic frame format
EXTENDED_ID_BITS = 29  # arbitration id width, extended frame format
JOIN_POLL = 0.001  # s between tries for the channel's join lock
PACKET_MAX = HEADER.size + DATA_MAX
_FLAGS = (
    "is_extended_id",
    "is_remote_frame",
    "is_error_frame",
    "is_fd",
    "bitrate_switch",
    "error_state_indicator",
)  # bit k of the flags byte


def slot_name(channel: str, slot: int | str) -> bytes:
    """The abstract socket name of one slot (or ``"join"``, the join lock) of ``channel``."""
    return NAME_PREFIX + channel.encode() + b"/" + str(slot).encode()


def pack(msg: can.Message, timestamp: float) -> bytes:
    """One frame on the wire; ValueError for a frame no CAN controller could send."""
    n = len(msg.data)
    limit = DATA_MAX if msg.is_fd else CLASSIC_MAX
    if n > limit:
        raise ValueError(
            f"ipc bus: {n} data bytes exceed the {'CAN FD' if msg.is_fd else 'classic CAN'} "
            f"maximum of {limit}"
        )
    id_bits = EXTENDED_ID_BITS if msg.is_extended_id else STANDARD_ID_BITS
    if not 0 <= msg.arbitration_id < 1 << id_bits:
        raise ValueError(
            f"ipc bus: arbitration id 0x{msg.arbitration_id:x} does not fit {id_bits} bits"
        )
    if not 0 <= msg.dlc <= limit:
        raise ValueError(f"ipc bus: dlc {msg.dlc} outside 0..{limit}")
    flags = sum(1 << k for k, name in enumerate(_FLAGS) if getattr(msg, name))
    return HEADER.pack(MAGIC, flags, timestamp, msg.arbitration_id, msg.dlc) + bytes(msg.data)


def unpack(packet: bytes, channel: str) -> can.Message:
    """A received frame; CanOperationError naming what is wrong with a malformed one."""
    if len(packet) > PACKET_MAX:
        raise can.CanOperationError(
            f"ipc bus {channel}: malformed frame: longer than {PACKET_MAX} bytes"
        )
    if len(packet) < HEADER.size or packet[:2] != MAGIC:
        raise can.CanOperationError(
            f"ipc bus {channel}: malformed frame: {len(packet)} bytes without the "
            f"{HEADER.size}-byte header {MAGIC!r}"
        )
    _, flags, timestamp, arbitration_id, dlc = HEADER.unpack_from(packet)
    fields = {name: bool(flags >> k & 1) for k, name in enumerate(_FLAGS)}
    data = packet[HEADER.size :]
    if len(data) > (DATA_MAX if fields["is_fd"] else CLASSIC_MAX):
        raise can.CanOperationError(f"ipc bus {channel}: malformed frame: {len(data)} data bytes")
    return can.Message(
        timestamp=timestamp,
        arbitration_id=arbitration_id,
        dlc=dlc,
        data=data,
        channel=channel,
        is_rx=True,
        **fields,
    )


def _seqpacket() -> socket.socket:
    return socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)


class IpcBus(can.BusABC):
    """One peer of an ``ipc`` channel (thread-safe: one thread may receive while others send).

    Args:
        channel: the channel's name (any string up to CHANNEL_MAX bytes, e.g. ``assembler``).
    Attributes:
        overflows: frames not delivered to a peer whose receive queue was full.
    """

    def __init__(self, channel: str, **kwargs):
        if not isinstance(channel, str) or not 0 < len(channel.encode()) <= CHANNEL_MAX:
            raise ValueError(
                f"ipc bus: channel must be a name of 1..{CHANNEL_MAX} bytes, got {channel!r}"
            )
        self.channel = channel
        self.channel_info = f"ipc bus {channel}"
        self.overflows = 0
        self._lock = threading.Lock()  # the connection list; sends
        self._conns: list[socket.socket] = []
        self._listener = self._join()
        super().__init__(channel, **kwargs)  # last: it marks the bus open

    @property
    def peers(self) -> int:
        """The other peers connected now (those that joined since included)."""
        with self._lock:
            self._check_open()
            self._accept()
            return len(self._conns)

    # -- joining --

    def _join(self) -> socket.socket:
        lock = _seqpacket()
        try:
            deadline = time.monotonic() + JOIN_TIMEOUT
            while not _bound(lock, slot_name(self.channel, "join")):
                if time.monotonic() > deadline:
                    raise can.CanInitializationError(
                        f"ipc bus {self.channel}: another peer has been joining "
                        f"for {JOIN_TIMEOUT:g} s"
                    )
                time.sleep(JOIN_POLL)
            listener = _seqpacket()
            mine = next(
                (k for k in range(MAX_PEERS) if _bound(listener, slot_name(self.channel, k))), None
            )
            if mine is None:
                listener.close()
                raise can.CanInitializationError(
                    f"ipc bus {self.channel}: all {MAX_PEERS} peer slots are taken"
                )
            try:
                listener.listen(MAX_PEERS)
                listener.setblocking(False)
                for k in range(MAX_PEERS):
                    if k != mine and (conn := _connect(slot_name(self.channel, k))) is not None:
                        self._add(conn)
            except BaseException:
                for sock in [listener, *self._conns]:
                    sock.close()
                raise
            return listener
        finally:
            lock.close()

    def _add(self, conn: socket.socket) -> None:
        conn.setblocking(False)
        conn.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER)
        self._conns.append(conn)

    def _accept(self) -> None:
        """Take in every peer that has connected since (caller holds the lock)."""
        while True:
            try:
                conn, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            self._add(conn)

    def _drop(self, conn: socket.socket) -> None:
        """Forget a peer that has gone (caller holds the lock)."""
        if conn in self._conns:
            self._conns.remove(conn)
            conn.close()

    # -- python-can --

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Deliver ``msg`` to every other peer now (never blocks; ``timeout`` is not needed)."""
        packet = pack(msg, time.time())
        with self._lock:
            self._check_open()
            self._accept()
            for conn in list(self._conns):
                try:
                    conn.send(packet)
                except BlockingIOError:
                    self.overflows += 1
                except OSError:  # EPIPE, ECONNRESET: that peer has gone
                    self._drop(conn)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            with self._lock:
                self._check_open()
                waiting = [self._listener, *self._conns]
            left = None if deadline is None else max(deadline - time.monotonic(), 0.0)
            try:
                ready, _, _ = select.select(waiting, [], [], left)
            except (OSError, ValueError) as e:
                if all(
                    sock.fileno() >= 0 for sock in waiting
                ):  # not a connection a send dropped meanwhile
                    raise can.CanOperationError(
                        f"ipc bus {self.channel}: select failed: {e}"
                    ) from e
                ready = []
            with self._lock:
                self._check_open()
                for sock in ready:
                    if sock is self._listener:
                        self._accept()
                    elif (packet := self._read(sock)) is not None:
                        return unpack(packet, self.channel), False
            if deadline is not None and time.monotonic() >= deadline:
                return None, False

    def _read(self, conn: socket.socket) -> bytes | None:
        """One packet of ``conn``, or None if it has none or its peer has gone.

        The caller holds the lock.
        """
        if conn not in self._conns:
            return None
        try:
            packet = conn.recv(PACKET_MAX + 1)  # one byte more: an oversized packet shows as such
        except (BlockingIOError, InterruptedError):
            return None
        except OSError:
            packet = b""
        if not packet:  # EOF: SEQPACKET has no empty frames
            self._drop(conn)
            return None
        return packet

    def _check_open(self) -> None:
        if self._is_shutdown:
            raise can.CanOperationError(f"ipc bus {self.channel} is shut down")

    def shutdown(self) -> None:
        with self._lock:
            if self._is_shutdown:
                return
            super().shutdown()
            for sock in [self._listener, *self._conns]:
                sock.close()
            self._conns = []


def _bound(sock: socket.socket, name: bytes) -> bool:
    """Bind ``sock`` to ``name``; False if another socket holds the name."""
    try:
        sock.bind(name)
    except OSError as e:
        if e.errno != errno.EADDRINUSE:
            raise
        return False
    return True


def _connect(name: bytes) -> socket.socket | None:
    """A connection to the peer listening on ``name``, None if nobody does."""
    conn = _seqpacket()
    conn.settimeout(CONNECT_TIMEOUT)
    try:
        conn.connect(name)
    except (ConnectionRefusedError, FileNotFoundError):
        conn.close()
        return None
    except OSError as e:
        conn.close()
        raise can.CanInitializationError(
            f"ipc bus: cannot connect to peer {name[1:].decode()!r}: {e}"
        ) from None
    return conn
