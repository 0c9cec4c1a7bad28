"""``magcal ports``, ``magcal record`` and ``magcal emulate``: the sensor-unit connection."""

from __future__ import annotations

import queue
import signal
import sys
import threading
from pathlib import Path

from ..device.acquisition import Acquisition, AcquisitionStats
from ..device.emulator import EmulatedUnit
from ..device.protocols import PROTOCOLS
from ..device.writer import meta_path_for
from ..errors import InputError
from ..sensors import load_sensor

PROGRESS_INTERVAL_S = 0.5
NO_DATA_WARNING_S = 3.0
VIRTUAL_PORTS_NOTE = (
    "Virtual ports are not listed: type them with --port, e.g. the pseudo-terminal that "
    "'magcal emulate' prints (/dev/pts/N), a socat link, or a pyserial URL "
    "(socket://HOST:PORT, rfc2217://HOST:PORT, loop://).")


def register(commands) -> None:
    ports = commands.add_parser("ports", help="list serial ports")
    ports.set_defaults(run=run_ports)

    record = commands.add_parser("record", help="record from a sensor unit to a recording CSV")
    record.add_argument("--port", required=True, help="device path or pyserial URL")
    record.add_argument("--protocol", choices=PROTOCOLS,
                        help="wire protocol (default: the sensor description's)")
    record.add_argument("--sensor", help="sensor description id or JSON path "
                        "(default: the shipped one for the protocol)")
    record.add_argument("--seconds", type=float,
                        help="stop after this long (default: Ctrl-C or unplug)")
    record.add_argument("--rate", type=float, help="nominal rate in Hz, stamps text protocols "
                        "(default: the sensor description's)")
    record.add_argument("--baud", type=int, default=115200, help="baud rate (default 115200)")
    record.add_argument("-o", "--output", required=True, type=Path, help="recording CSV to write")
    record.set_defaults(run=run_record)

    emulate = commands.add_parser("emulate", help="a simulated sensor unit on a pseudo-terminal")
    emulate.add_argument("--protocol", choices=PROTOCOLS, default="binary-v1")
    emulate.add_argument("--sensor", help="sensor description (default: the protocol's)")
    emulate.add_argument("--rate", type=float, help="samples per second (default: the sensor's)")
    emulate.add_argument("--link", type=Path, help="also make a symlink to the port here")
    emulate.add_argument("--seconds", type=float, help="stream this long, then close the port")
    emulate.add_argument("--garbage", type=float, default=0.0,
                         help="fraction of frames preceded by line noise")
    emulate.add_argument("--drop", type=float, default=0.0, help="fraction of frames not sent")
    emulate.add_argument("--bad-crc", type=float, default=0.0,
                         help="fraction of frames corrupted (bad CRC; broken text line)")
    emulate.add_argument("--unplug-after", type=float,
                         help="close the port mid-frame after this many seconds")
    emulate.add_argument("--seed", type=int, default=0, help="simulation and fault seed")
    emulate.set_defaults(run=run_emulate)


def run_ports(args) -> int:
    from serial.tools import list_ports
    found = sorted(list_ports.comports(), key=lambda p: p.device)
    for port in found:
        print(f"{port.device}\t{port.description}\t{port.hwid}")
    if not found:
        print("no serial ports found")
    print(VIRTUAL_PORTS_NOTE)
    return 0


def run_record(args) -> int:
    sensor = load_sensor(args.sensor) if args.sensor else None
    if not (args.protocol or sensor):
        raise InputError(f"give --protocol (one of {', '.join(PROTOCOLS)}) or --sensor")
    if args.seconds is not None and args.seconds <= 0:
        raise InputError(f"--seconds {args.seconds} is not positive: give the duration to record")
    _interrupt_on_sigterm()
    acq = Acquisition(args.port, args.protocol, sensor, rate_hz=args.rate, baudrate=args.baud)
    writer = acq.record_to(args.output)  # before start: the recording has every sample
    try:
        acq.start()
    except InputError:
        writer.discard()
        raise
    try:
        disconnect = _watch(acq, args.seconds)
    finally:
        acq.stop()
    stats = acq.stats
    if not stats.samples:
        writer.discard()
        raise InputError(f"no valid {acq.protocol} samples from {args.port} ({stats.bytes} bytes "
                         "received): check --protocol, --baud and that the unit is streaming")
    print(_summary(stats, args.output))
    if disconnect:
        print(f"magcal record: {disconnect.message}; the recording up to then is in "
              f"{args.output}", file=sys.stderr)
        return 1 if args.seconds else 0  # shorter than asked: tell scripts
    return 0


def _watch(acq: Acquisition, seconds: float | None):
    """Show progress until the time is up, Ctrl-C, or a disconnect (returned)."""
    warned = False
    try:
        while True:
            try:
                event = acq.events.get(timeout=PROGRESS_INTERVAL_S)
            except queue.Empty:
                event = None
            stats = acq.stats
            print(f"\r{_progress(stats)}", end="", file=sys.stderr, flush=True)
            if event and event.kind == "disconnected":
                print(file=sys.stderr)
                return event
            if seconds and stats.elapsed_s >= seconds:
                break
            if not warned and not stats.samples and stats.elapsed_s > NO_DATA_WARNING_S:
                print(f"\nno valid samples yet from {acq.port}: is the unit streaming "
                      f"{acq.protocol}?", file=sys.stderr)
                warned = True
    except KeyboardInterrupt:
        pass
    print(file=sys.stderr)
    return None


def _progress(stats: AcquisitionStats) -> str:
    return (f"{stats.elapsed_s:7.1f} s  {stats.samples:8d} samples  {stats.rate_hz:7.1f} Hz  "
            f"gaps {stats.dropped}  CRC errors {stats.crc_errors}  malformed {stats.malformed}")


def _summary(stats: AcquisitionStats, output: Path) -> str:
    return (f"recorded {stats.samples} samples in {stats.elapsed_s:.1f} s "
            f"({stats.rate_hz:.1f} Hz achieved) to {output}: {stats.dropped} gaps (dropped "
            f"samples), {stats.crc_errors} CRC errors, {stats.malformed} malformed; counts in "
            f"{meta_path_for(output)}")


def run_emulate(args) -> int:
    sensor = load_sensor(args.sensor) if args.sensor else None
    unit = EmulatedUnit(args.protocol, args.rate, sensor, seconds=args.seconds,
                        garbage=args.garbage, drop=args.drop, bad_crc=args.bad_crc,
                        unplug_after=args.unplug_after, seed=args.seed, link=args.link)
    _interrupt_on_sigterm()
    unit.start()
    print(unit.port, flush=True)
    print(f"magcal emulate: streaming {unit.protocol} at {unit.rate_hz:g} Hz "
          f"({unit.sensor.id}) on {unit.port}; record it with\n"
          f"  magcal record --port {unit.port} --protocol {unit.protocol} --seconds 60 "
          "-o rec.csv\nCtrl-C stops.", file=sys.stderr, flush=True)
    try:
        while not unit.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        unit.stop()
    s = unit.stats
    print(f"magcal emulate: sent {s.sent} frames ({s.corrupted} corrupted), dropped {s.dropped}, "
          f"{s.garbage_bursts} garbage bursts, {s.lost_bytes} bytes lost (nobody reading)",
          file=sys.stderr)
    return 0


def _interrupt_on_sigterm() -> None:
    """Let ``kill`` end a recording or an emulator as cleanly as Ctrl-C does."""
    def interrupt(signum, frame):
        raise KeyboardInterrupt
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, interrupt)
