"""Messages between the live system's processes without a helper thread or a lock (docs/runtime.md).

The motion computer runs at real-time priority on its own CPU. A :class:`multiprocessing.Queue` would
put a feeder thread into its process: an ordinary-priority thread that pickles and writes while holding
the interpreter's lock. When the scheduler preempts that thread (a busy CPU, a burst of other work), the
real-time loop waits for the lock it holds, for tens of milliseconds: measured here as 90 ms stalls of a
SCHED_FIFO loop, and 200 ms gaps in the host's frames. A :class:`Channel` is one connected pair of
``AF_UNIX`` datagram sockets (:func:`socket.socketpair`), both non-blocking: :meth:`Channel.send`
pickles the object and writes one datagram in the caller's own thread (a whole message or nothing, so a
full buffer drops and counts the message, never blocks and never leaves half a message); the other
process takes what has arrived with :meth:`Channel.recv` or :meth:`Channel.drain`, or waits for it with
:meth:`Channel.wait`. Both sockets travel to a child process given the channel at its start
(``multiprocessing``'s spawn context duplicates their descriptors into it).

A channel is one direction between trusted processes of one run: the sockets are anonymous (no path, no
port), so no other process on the machine can write to them.
"""

from __future__ import annotations

import pickle
import select
import socket
import time

MAX_MESSAGE_BYTES = 1 << 16  # a snapshot pickles to about 2 kB; larger messages are refused, counted
SEND_BUFFER_BYTES = 1 << 18  # a few hundred messages queued before one is dropped (the kernel may cap it)


class Channel:
    """One direction of pickled messages between two processes (see the module docstring)."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._tx, self._rx = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._tx.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER_BYTES)
        for s in (self._tx, self._rx):
            s.setblocking(False)
        self._buf = bytearray(MAX_MESSAGE_BYTES)
        self.sent = 0
        self.dropped = 0  # the receiver was behind (its buffer full): the message was not sent
        self.too_big = 0

    def send(self, obj) -> bool:
        """Write ``obj`` as one datagram; False (and counted) if it could not go now. Never blocks."""
        data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
        if len(data) > MAX_MESSAGE_BYTES:
            self.too_big += 1
            return False
        try:
            self._tx.send(data)
        except (BlockingIOError, InterruptedError):
            self.dropped += 1
            return False
        self.sent += 1
        return True

    def recv(self):
        """The oldest message that has arrived, or None. Never blocks."""
        try:
            n = self._rx.recv_into(self._buf)
        except (BlockingIOError, InterruptedError):
            return None
        return pickle.loads(memoryview(self._buf)[:n])

    def drain(self) -> list:
        """Every message that has arrived, oldest first. Never blocks."""
        out = []
        while (msg := self.recv()) is not None:
            out.append(msg)
        return out

    def newest(self):
        """The newest message that has arrived (the older ones are discarded), or None."""
        msg = None
        while (m := self.recv()) is not None:
            msg = m
        return msg

    def wait(self, timeout_s: float):
        """The oldest message, waiting up to ``timeout_s`` for one (None at the timeout)."""
        t_end = time.monotonic() + timeout_s
        while True:
            msg = self.recv()
            if msg is not None:
                return msg
            left = t_end - time.monotonic()
            if left <= 0.0:
                return None
            select.select([self._rx], [], [], left)

    def close(self) -> None:
        self._tx.close()
        self._rx.close()


__all__ = ["Channel", "MAX_MESSAGE_BYTES"]
