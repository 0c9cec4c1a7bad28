"""The connect handshake of units that must be asked before they stream (MTi, Shimmer3).

A protocol with a handshake describes it as a pure generator of :class:`Exchange` steps
(``handshake(options)``, see :mod:`magcal.device.protocols`); :func:`run_handshake` drives it on
an open port, in the acquisition's reader thread: it writes ``ex.send``, reads until
``ex.expect`` says the reply is complete (or ``ex.timeout_s`` passes), sends the reply back into
the generator, and returns the metadata the generator returns plus the bytes read after the
last reply (data the unit already streams, for the decoder).

A required exchange left unanswered raises :class:`HandshakeError` naming the step; a refusal
(``expect`` raising DeviceError/InputError) propagates as it is.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Generator
from dataclasses import dataclass

from ..errors import DeviceError


@dataclass(frozen=True)
class Exchange:
    send: bytes                                     # written to the port first
    expect: Callable[[bytes], int | None] | None    # given the bytes received since `send`,
    # return the end index of the complete expected reply, or None while incomplete; raise
    # DeviceError (or InputError) for a refusal. None: send only, no reply awaited.
    timeout_s: float = 1.0
    what: str = ""          # named in messages: "GoToConfig", "inquiry"
    required: bool = True   # False: a missing reply is fine (the loop sends b"" back in)


@dataclass
class ConnectOptions:
    rate_hz: float | None = None   # requested output rate (None: the protocol's default)
    configure: bool = True         # False: just listen (a unit that is already streaming)
    baudrate: int | None = None    # the port's baud rate (a protocol may check its data fit)


Handshake = Generator[Exchange, bytes, dict[str, str]]


class HandshakeError(DeviceError):
    """A required step of the handshake got no (complete) reply in time."""

    def __init__(self, what: str, received: int):
        self.what, self.received = what, received
        super().__init__(f"no answer to {what or 'the handshake'} ({received} bytes received)")


def run_handshake(steps: Handshake, write: Callable[[bytes], object],
                  read: Callable[[], bytes], stopped: Callable[[], bool] = lambda: False,
                  on_step: Callable[[Exchange, bytes], None] | None = None,
                  clock: Callable[[], float] = time.monotonic) -> tuple[dict[str, str], bytes]:
    """Drive ``steps`` on a port: ``write`` sends, ``read`` returns what arrived (waiting up to
    its own short timeout). Returns ``(metadata, bytes after the last reply)``; returns early
    with what is known when ``stopped()`` becomes true. ``on_step(ex, reply)`` is called after
    each step (reply ``b""`` when none came)."""
    leftover, reply = b"", None
    try:
        exchange = next(steps)
        while True:
            if stopped():
                return {}, b""
            reply, leftover = _exchange(exchange, write, read, stopped, clock)
            if on_step:
                on_step(exchange, reply)
            exchange = steps.send(reply)
    except StopIteration as done:
        return dict(done.value or {}), leftover


def _exchange(ex: Exchange, write, read, stopped, clock) -> tuple[bytes, bytes]:
    """One step: ``(reply, bytes after it)``; ``(b"", b"")`` for an optional step unanswered."""
    if ex.send:
        write(ex.send)
    if ex.expect is None:
        return b"", b""
    received, deadline = bytearray(), clock() + ex.timeout_s
    while clock() < deadline and not stopped():
        received += read()
        end = ex.expect(bytes(received))
        if end is not None:
            return bytes(received[:end]), bytes(received[end:])
    if ex.required and not stopped():
        raise HandshakeError(ex.what, len(received))
    return b"", b""
