"""Which unit is on a port: listen for the streaming protocols, then try the handshakes.

:func:`detect` opens the one port it is given (never another), listens first (a unit that
already streams is found without writing a byte to it), then runs each protocol's ``probe``
(an identifying handshake that leaves the unit's configuration alone; the protocol's handshake
where it has none, followed by its farewell), those marked ``probe_last`` last (the MTi's
framed commands hold bytes that a unit of single-byte commands, the Shimmer3, could obey).
The result names the protocol and what the unit said about itself, with one line for people.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import serial

from ..errors import InputError
from .acquisition import chunk_reader, open_port
from .handshake import ConnectOptions, run_handshake
from .protocols import PROTOCOL_INFO, make_decoder

MIN_FRAMES = 3  # decoded samples that make a protocol "heard"


@dataclass(frozen=True)
class Detection:
    protocol: str | None
    device_info: dict[str, str] = field(default_factory=dict)
    message: str = ""


def detect(port: str, *, baudrate: int | None = None, timeout_s: float = 3.0) -> Detection:
    """Find out which protocol the unit on ``port`` speaks (see the module docstring).
    InputError when the port cannot be opened."""
    deadline = time.monotonic() + timeout_s
    bauds = sorted({baudrate or info.baudrate for info in PROTOCOL_INFO.values()})
    for baud in bauds:
        with _Port(port, baud) as link:
            heard = _listen(link, min(1.0, timeout_s / 3))
            if heard:
                name, said = heard
                if PROTOCOL_INFO[name].probe:  # e.g. an MTi streaming: ask for its id too
                    said = {**said, **(_probe(link, name) or {})}
                return _found(port, baud, name, said)
            for name, info in sorted(PROTOCOL_INFO.items(), key=lambda item: item[1].probe_last):
                if info.handshake and (baudrate or info.baudrate) == baud \
                        and time.monotonic() < deadline:
                    said = _probe(link, name)
                    if said is not None:
                        return _found(port, baud, name, said)
    tried = ", ".join(PROTOCOL_INFO)
    return Detection(None, {}, f"nothing recognisable on {port} at {'/'.join(map(str, bauds))} "
                     f"baud (listened for, and asked, {tried}): check that the unit is powered "
                     "and connected to this port, its baud rate, and that no other program "
                     "holds the port")


class _Port:
    def __init__(self, port: str, baud: int):
        self.ser = open_port(port, baud)
        self.read = chunk_reader(self.ser)

    def __enter__(self) -> _Port:
        return self

    def __exit__(self, *exc) -> None:
        self.ser.close()


def _listen(link: _Port, seconds: float) -> tuple[str, dict[str, str]] | None:
    """The protocol whose decoder makes most of what arrives, without writing anything."""
    data, end = bytearray(), time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            data += link.read()
    except (serial.SerialException, OSError):
        pass
    best = None
    for name in PROTOCOL_INFO:
        decoder = make_decoder(name)
        decoder.feed(bytes(data))
        stats = decoder.stats
        good = stats.frames >= MIN_FRAMES and stats.frames > stats.malformed + stats.crc_errors
        if good and (best is None or stats.frames > best[0]):
            best = (stats.frames, name, dict(decoder.device_info))
    return best[1:] if best else None


def _probe(link: _Port, name: str) -> dict[str, str] | None:
    """What the unit said to ``name``'s probe, or None when it did not answer."""
    info = PROTOCOL_INFO[name]
    steps = info.probe() if info.probe else info.handshake(ConnectOptions())
    try:
        said, _ = run_handshake(steps, link.ser.write, link.read)
    except (InputError, serial.SerialException, OSError):
        return None
    finally:
        if not info.probe and info.farewell and info.farewell():
            link.ser.write(info.farewell())
    link.ser.reset_input_buffer()
    return {k: str(v) for k, v in said.items()}


def _found(port: str, baud: int, name: str, said: dict[str, str]) -> Detection:
    details = ", ".join(f"{k} {said[k]}" for k in ("model", "unit_id") if k in said)
    return Detection(name, said, f"{PROTOCOL_INFO[name].label} on {port} at {baud} baud"
                     + (f": {details}" if details else ""))
