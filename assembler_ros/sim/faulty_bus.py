"""A host-side virtual bus whose transmit queue can be made to overflow.

SocketCAN reports a full transmit queue as ``ENOBUFS`` from ``send``; python-can raises it
as ``CanOperationError``. The virtual bus never fills, so this subclass fails ``send``
the same way while :meth:`FaultyBus.fill_tx_buffer` is in force. Give it to the driver
(``LegDriver(..., bus=FaultyBus(channel))``) to inject send-buffer-full errors.
"""

from __future__ import annotations

import errno
import os
import threading

import can
from can.interfaces.virtual import VirtualBus


class FaultyBus(VirtualBus):
    """``VirtualBus`` on ``channel`` plus an injectable transmit-buffer-full fault."""

    def __init__(self, channel: str, **kwargs):
        super().__init__(channel=channel, **kwargs)
        self._tx_full = threading.Event()
        self.refused = 0  # frames refused while full

    def fill_tx_buffer(self, full: bool = True) -> None:
        """While ``full``, every send raises CanOperationError(ENOBUFS) as SocketCAN does."""
        if full:
            self._tx_full.set()
        else:
            self._tx_full.clear()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._tx_full.is_set():
            self.refused += 1
            raise can.CanOperationError(
                f"Failed to transmit: {os.strerror(errno.ENOBUFS)}", errno.ENOBUFS
            )
        super().send(msg, timeout)
