"""``magcal ports``, ``magcal record`` and ``magcal emulate``: the sensor-unit connection.

Several units: ``magcal record --port P1 --port P2 ... -o DIR`` runs one reader thread per
port (each decodes and streams its own file; measured in benchmarks/bench_device.py) and
names each recording after the unit's id, as the unit says it in the stream or as
``--unit-id`` gives it (one per ``--port``, in order), else after the port.
``magcal emulate --units N`` serves N simulated units (seeds S..S+N-1) side by side.

Units with a connect handshake (``--protocol xsens-mtdata2``: an Xsens MTi) are configured by
the reader thread at ``--rate`` (``--listen``: recorded as they already stream); a unit that
does not answer ends the command with one line naming the port, protocol, baud rate and what to
check. ``--segment`` (one per ``--port``) goes into each recording's ``# segment:`` line.
"""

from __future__ import annotations

import queue
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path, PurePath

from ..device.acquisition import Acquisition, AcquisitionStats, DeviceEvent
from ..device.emulator import TRANSPORTS, EmulatedUnit
from ..device.protocols import PROTOCOL_INFO, PROTOCOLS
from ..device.writer import check_writable, meta_path_for
from ..errors import InputError
from ..outputs import safe_name
from ..sensors import load_sensor

PROGRESS_INTERVAL_S = 0.5
#: Progress into a log (stderr not a terminal): a plain line this often, no carriage returns.
LOG_PROGRESS_INTERVAL_S = 10.0
NO_DATA_WARNING_S = 3.0
VIRTUAL_PORTS_NOTE = (
    "Virtual ports are not listed: type them with --port, e.g. the pseudo-terminal that "
    "'magcal emulate' prints (/dev/pts/N), a socat link, or a pyserial URL "
    "(socket://HOST:PORT, rfc2217://HOST:PORT, loop://).")


def register(commands) -> None:
    ports = commands.add_parser("ports", help="list serial ports")
    ports.set_defaults(run=run_ports)

    detect = commands.add_parser("detect", help="which unit is on a port (listens, then tries "
                                 "the handshakes there)")
    detect.add_argument("port", help="device path or pyserial URL")
    detect.add_argument("--baud", type=int, help="baud rate (default: each protocol's)")
    detect.add_argument("--timeout", type=float, default=3.0, help="seconds (default 3)")
    detect.set_defaults(run=run_detect)

    record = commands.add_parser("record", help="record from a sensor unit to a recording CSV")
    record.add_argument("--port", required=True, action="append",
                        help="device path or pyserial URL; repeat it to record several units "
                        "at once (then -o is a folder)")
    record.add_argument("--unit-id", action="append",
                        help="the unit's id for the recording's metadata (default: what the "
                        "unit says in the stream, if it does); one per --port, in order")
    record.add_argument("--segment", action="append",
                        help="the body segment the unit is on (e.g. 'left thigh'), for the "
                        "recording's metadata; one per --port, in order")
    record.add_argument("--protocol", choices=PROTOCOLS,
                        help="wire protocol (default: the sensor description's): "
                        + _protocol_help())
    record.add_argument("--listen", action="store_true",
                        help="units with a connect handshake (xsens-mtdata2): do not configure "
                        "the unit, record it as it already streams")
    record.add_argument("--sensor", help="sensor description id or JSON path "
                        "(default: the shipped one for the protocol)")
    record.add_argument("--seconds", type=float,
                        help="stop after this long (default: Ctrl-C or unplug)")
    record.add_argument("--rate", type=float, help="nominal rate in Hz, stamps text protocols; "
                        "the output rate a unit with a handshake is set to (MTi: a divisor "
                        "of 400, field at up to 100 Hz; default: the protocol's or the sensor "
                        "description's)")
    record.add_argument("--baud", type=int, help="baud rate (default: the protocol's, 115200; "
                        "921600 is common for an MTi)")
    record.add_argument("-o", "--output", required=True, type=Path,
                        help="recording CSV to write; with several ports (or an existing "
                        "folder) the folder for one <unit_id>.csv per unit")
    record.set_defaults(run=run_record)

    emulate = commands.add_parser("emulate", help="simulated sensor units on pseudo-terminals "
                                  "(or loopback sockets)")
    emulate.add_argument("--protocol", choices=PROTOCOLS, default="binary-v1",
                         help=_protocol_help())
    emulate.add_argument("--config-mode", action="store_true",
                         help="units with a handshake: power up in config mode (silent until "
                         "told to measure) instead of measuring at --rate")
    emulate.add_argument("--no-answer", action="store_true",
                         help="units with a handshake: stream but never answer (a unit whose "
                         "receive line is not connected)")
    emulate.add_argument("--sensor", help="sensor description (default: the protocol's)")
    emulate.add_argument("--rate", type=float, help="samples per second (default: the sensor's)")
    emulate.add_argument("--link", type=Path, help="also make a symlink to the port here")
    emulate.add_argument("--seconds", type=float, help="stream this long, then close the port")
    emulate.add_argument("--time-scale", type=float, default=1.0, metavar="K",
                         help="play the simulated motion K times faster (the unit's clock "
                              "still counts the nominal rate; --seconds stays wall-clock)")
    emulate.add_argument("--garbage", type=float, default=0.0,
                         help="fraction of frames preceded by line noise")
    emulate.add_argument("--drop", type=float, default=0.0, help="fraction of frames not sent")
    emulate.add_argument("--bad-crc", type=float, default=0.0,
                         help="fraction of frames corrupted (bad CRC; broken text line)")
    emulate.add_argument("--unplug-after", type=float,
                         help="close the port mid-frame after this many seconds")
    emulate.add_argument("--seed", type=int, default=0,
                         help="the unit: its calibration, mounting and motion timing (0: the "
                         "paper's unit), noise and faults")
    emulate.add_argument("--unit-id", help="the id the unit sends in its stream "
                         "(default SIM-<seed>, e.g. SIM-0003)")
    emulate.add_argument("--units", type=int, default=1,
                         help="serve this many units side by side, seeds SEED, SEED+1, ... "
                         "(one port per line on stdout)")
    emulate.add_argument("--transport", choices=TRANSPORTS,
                         help="pty (default where available) or socket "
                         "(socket://127.0.0.1:PORT; the default on Windows)")
    emulate.add_argument("--tcp-port", type=int, default=0,
                         help="socket transport: the first unit's TCP port (default: free ports)")
    emulate.add_argument("--truth", type=Path, help="write the unit's calibration truth (JSON) "
                         "here; several units: one file each, <stem>-<unit_id>.json")
    emulate.set_defaults(run=run_emulate)


def _protocol_help() -> str:
    return "; ".join(f"{name}: {info.label}" for name, info in PROTOCOL_INFO.items())


def run_ports(args) -> int:
    from serial.tools import list_ports
    found = sorted(list_ports.comports(), key=lambda p: p.device)
    for port in found:
        print(f"{port.device}\t{port.description}\t{port.hwid}")
    if not found:
        print("no serial ports found")
    print(VIRTUAL_PORTS_NOTE)
    return 0


def run_detect(args) -> int:
    """One line: the protocol and what the unit said; exit 1 when nothing was recognised."""
    from ..device.detect import detect
    found = detect(args.port, baudrate=args.baud, timeout_s=args.timeout)
    print(found.message)
    if found.protocol:
        print(f"record it with: magcal record --port {args.port} --protocol {found.protocol}"
              + (f" --baud {args.baud}" if args.baud else "") + " --seconds 60 -o rec.csv")
    return 0 if found.protocol else 1


def run_record(args) -> int:
    sensor = load_sensor(args.sensor) if args.sensor else None
    if not (args.protocol or sensor):
        raise InputError(f"give --protocol (one of {', '.join(PROTOCOLS)}) or --sensor")
    if args.seconds is not None and args.seconds <= 0:
        raise InputError(f"--seconds {args.seconds} is not positive: give the duration to record")
    unit_ids = _per_port(args.unit_id, len(args.port), "--unit-id", "the units' own ids")
    segments = _per_port(args.segment, len(args.port), "--segment", "no segment")
    metas = [{k: v for k, v in (("unit_id", u), ("segment", s)) if v}
             for u, s in zip(unit_ids, segments, strict=True)]
    _interrupt_on_sigterm()
    if len(args.port) > 1 or args.output.is_dir():
        return _record_many(args, sensor, metas)
    return _record_one(args, sensor, metas[0])


def _per_port(given: list[str] | None, ports: int, option: str, default: str) -> list:
    if not given:
        return [None] * ports
    if len(given) != ports:
        raise InputError(f"{len(given)} {option} for {ports} --port: give one per port, in the "
                         f"same order, or none ({default})")
    return list(given)


def _acquisition(args, sensor, port: str) -> Acquisition:
    return Acquisition(port, args.protocol, sensor, rate_hz=args.rate, baudrate=args.baud,
                       configure=not args.listen)


def _record_one(args, sensor, meta: dict[str, str]) -> int:
    port = args.port[0]
    acq = _acquisition(args, sensor, port)
    check_writable(args.output)
    # Before start: the recording has every sample; its header waits for the unit's id.
    acq.record_identified(lambda info: args.output, meta or None)
    acq.start()
    try:
        disconnect = _watch(acq, args.seconds)
    finally:
        acq.stop()
    if acq.failure:  # the unit did not answer its handshake: nothing was recorded
        acq.discard_recording()
        raise InputError(acq.failure)
    stats = acq.stats
    if not stats.samples:
        acq.discard_recording()
        raise InputError(f"no valid {acq.protocol} samples from {port} ({stats.bytes} bytes "
                         "received): check --protocol, --baud and that the unit is streaming")
    _report_errors(acq)
    print(_summary(stats, args.output))
    if disconnect:
        print(f"magcal record: {disconnect.message}; the recording up to then is in "
              f"{args.output}", file=sys.stderr)
        return 1 if args.seconds else 0  # shorter than asked: tell scripts
    return 0


class _Progress:
    """One progress line: rewritten in place (carriage return) on a terminal; into a log, a
    plain line every :data:`LOG_PROGRESS_INTERVAL_S`."""

    def __init__(self):
        self.terminal = sys.stderr.isatty()
        self.last = -LOG_PROGRESS_INTERVAL_S

    def show(self, text: str) -> None:
        if self.terminal:
            print(f"\r{text}", end="", file=sys.stderr, flush=True)
        elif time.monotonic() - self.last >= LOG_PROGRESS_INTERVAL_S:
            print(text, file=sys.stderr, flush=True)
            self.last = time.monotonic()

    def end(self) -> None:
        if self.terminal:
            print(file=sys.stderr)


def _watch(acq: Acquisition, seconds: float | None):
    """Show progress until the time is up, Ctrl-C, or a disconnect (returned)."""
    warned, progress = False, _Progress()
    try:
        while True:
            try:
                event = acq.events.get(timeout=PROGRESS_INTERVAL_S)
            except queue.Empty:
                event = None
            stats = acq.stats
            progress.show(_progress(stats))
            if event and event.kind == "failed":
                progress.end()
                return None
            if event and event.kind == "disconnected":
                progress.end()
                return event
            if seconds and stats.elapsed_s >= seconds:
                break
            if not warned and not stats.samples and stats.elapsed_s > NO_DATA_WARNING_S:
                progress.end()
                print(f"no valid samples yet from {acq.port}: is the unit streaming "
                      f"{acq.protocol}?", file=sys.stderr)
                warned = True
    except KeyboardInterrupt:
        pass
    progress.end()
    return None


def _record_many(args, sensor, metas: list[dict[str, str]]) -> int:
    """One reader thread and one streamed recording per port; see the module docstring."""
    folder = _output_folder(args.output)
    names = RecordingNames(folder)
    units = []
    for port, meta in zip(args.port, metas, strict=False):
        acq = _acquisition(args, sensor, port)
        unit_id = meta.get("unit_id")
        acq.record_identified(lambda info, p=port, u=unit_id: names.claim(
            u or info.get("unit_id"), p), meta or None)
        units.append(acq)
    _start_all(units)
    try:
        ended = _watch_many(units, args.seconds)
    finally:
        for acq in units:
            acq.stop()
    return _report_many(units, ended, args.seconds)


def _output_folder(folder: Path) -> Path:
    if folder.exists() and not folder.is_dir():
        raise InputError(f"-o {folder} is a file: with several --port give a folder, one "
                         "recording per unit goes there")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError as exc:
        raise InputError(f"cannot write in {folder} ({exc.strerror or exc}): choose a "
                         "writable folder") from None
    return folder


def _start_all(units: list[Acquisition]) -> None:
    """Open every port, or none: a port that cannot be opened stops the others unrecorded."""
    for index, acq in enumerate(units):
        try:
            acq.start()
        except InputError:
            for started in units[:index]:
                started.discard_recording()  # first: stopping would write what it holds
                started.stop()
            raise


class RecordingNames:
    """``<unit_id>.csv`` (or the port's name) in a folder, each name given once (thread-safe:
    the reader threads ask when their unit has identified itself)."""

    def __init__(self, folder: Path):
        self.folder = folder
        self._taken: set[str] = set()
        self._lock = threading.Lock()

    def claim(self, unit_id: str | None, port: str) -> Path:
        base = safe_name(unit_id) if unit_id else port_name(port)
        with self._lock:
            name, k = base, 2
            while name.lower() in self._taken:
                name, k = f"{base}-{k}", k + 1
            self._taken.add(name.lower())
        return self.folder / f"{name}.csv"


def port_name(port: str) -> str:
    """``/dev/ttyUSB0`` -> ``ttyUSB0``, ``/dev/pts/3`` -> ``pts-3``, ``COM3`` -> ``COM3``,
    ``socket://127.0.0.1:5000`` -> ``socket-127.0.0.1-5000``."""
    if "://" in port:
        return safe_name(port)
    parts = PurePath(port).parts
    return safe_name("-".join(parts[2:]) if parts[:2] == ("/", "dev") else PurePath(port).name)


def _watch_many(units: list[Acquisition], seconds: float | None) -> dict[int, DeviceEvent]:
    """Progress until the time is up, Ctrl-C, or every unit has stopped; the disconnects."""
    ended: dict[int, DeviceEvent] = {}
    start, next_progress, warned = time.monotonic(), 0.0, False
    progress = _Progress()
    try:
        while True:
            _collect_events(units, ended)
            elapsed = time.monotonic() - start
            if elapsed >= next_progress:
                progress.show(_progress_many(units, elapsed, ended))
                next_progress = elapsed + PROGRESS_INTERVAL_S
            if (seconds and elapsed >= seconds) or not any(a.running for a in units):
                break
            if not warned and elapsed > NO_DATA_WARNING_S:
                warned = _warn_silent(units)
            time.sleep(0.05)
    except KeyboardInterrupt:
        pass
    _collect_events(units, ended)
    progress.end()
    return ended


def _collect_events(units: list[Acquisition], ended: dict[int, DeviceEvent]) -> None:
    for index, acq in enumerate(units):
        while not acq.events.empty():
            event = acq.events.get_nowait()
            if event.kind == "disconnected":
                ended[index] = event
                print(f"\nmagcal record: {_unit_label(acq)} disconnected ({event.cause}): "
                      "check its cable and power; the other units go on", file=sys.stderr)
            elif event.kind == "failed":
                ended[index] = event
                print(f"\nmagcal record: {event.message} The other units go on.",
                      file=sys.stderr)
            elif event.kind == "error":
                print(f"\nmagcal record: {_unit_label(acq)}: {event.message}", file=sys.stderr)


def _warn_silent(units: list[Acquisition]) -> bool:
    silent = [acq.port for acq in units if not acq.stats.samples]
    if silent:
        print(f"\nno valid samples yet from {', '.join(silent)}: are these units streaming "
              f"{units[0].protocol}?", file=sys.stderr)
    return True


def _unit_label(acq: Acquisition) -> str:
    unit_id = acq.device_info.get("unit_id")
    return f"unit {unit_id} on {acq.port}" if unit_id else f"unit on {acq.port}"


def _progress_many(units: list[Acquisition], elapsed: float, ended: dict) -> str:
    stats = [acq.stats for acq in units]
    return (f"{elapsed:7.1f} s  {len(units)} units ({len(units) - len(ended)} streaming)  "
            f"{sum(s.samples for s in stats):9d} samples  gaps {sum(s.dropped for s in stats)}  "
            f"CRC errors {sum(s.crc_errors for s in stats)}  "
            f"malformed {sum(s.malformed for s in stats)}")


def _report_many(units: list[Acquisition], ended: dict[int, DeviceEvent],
                 seconds: float | None) -> int:
    """One line per unit; exit 2 if none recorded, 1 if one stopped early or recorded
    nothing (with --seconds: any disconnect; without: some units but not all), else 0."""
    silent = []
    for index, acq in enumerate(units):
        stats, writer = acq.stats, acq.last_writer
        if not stats.samples or writer is None:
            acq.discard_recording()
            silent.append(index)
            if acq.failure:
                continue  # said when it happened
            print(f"magcal record: no valid {acq.protocol} samples from {acq.port} "
                  f"({stats.bytes} bytes received): no recording for it; check --protocol, "
                  "--baud and that the unit is streaming", file=sys.stderr)
            continue
        _report_errors(acq)
        print(_summary(stats, writer.path))
        if index in ended:
            print(f"magcal record: {_unit_label(acq)} stopped after {writer.last_time:.1f} s of "
                  f"samples: {ended[index].cause or 'disconnected'}; its recording up to then "
                  f"is in {writer.path}", file=sys.stderr)
    if len(silent) == len(units):
        if len(units) == 1 and units[0].failure:
            raise InputError(units[0].failure)
        raise InputError(f"no valid samples from any of {', '.join(a.port for a in units)}: "
                         "check --protocol, --baud and that the units are streaming")
    short = set(ended) | set(silent)
    if short and (seconds or len(short) < len(units)):
        return 1
    return 0


def _report_errors(acq: Acquisition) -> None:
    """Error events the watch did not show (e.g. a recording that could not be opened)."""
    while not acq.events.empty():
        event = acq.events.get_nowait()
        if event.kind == "error":
            print(f"magcal record: {event.message}", file=sys.stderr)


def _progress(stats: AcquisitionStats) -> str:
    return (f"{stats.elapsed_s:7.1f} s  {stats.samples:8d} samples  {stats.rate_hz:7.1f} Hz  "
            f"gaps {stats.dropped}  CRC errors {stats.crc_errors}  malformed {stats.malformed}")


def _summary(stats: AcquisitionStats, output: Path) -> str:
    return (f"recorded {stats.samples} samples in {stats.elapsed_s:.1f} s "
            f"({stats.rate_hz:.1f} Hz achieved) to {output}: {stats.dropped} gaps (dropped "
            f"samples), {stats.crc_errors} CRC errors, {stats.malformed} malformed; counts in "
            f"{meta_path_for(output)}")


def run_emulate(args) -> int:
    units = _emulated_units(args)
    _interrupt_on_sigterm()
    try:
        for unit in units:
            unit.start()
            print(unit.port, flush=True)
        _save_truths(units, args.truth)
        ports = " ".join(f"--port {u.port}" for u in units)
        baud = getattr(units[0].device, "baudrate", None)
        ports += f" --baud {baud}" if baud else ""
        target = "rec.csv" if len(units) == 1 else "recordings/"
        print(f"magcal emulate: serving {units[0].protocol} at {units[0].rate_hz:g} Hz "
              f"({units[0].sensor.id}) over {units[0].transport}: "
              + ", ".join(f"{u.unit_id or 'unit'} on {u.port}" for u in units)
              + f"; record with\n  magcal record {ports} --protocol {units[0].protocol} "
              f"--rate {units[0].rate_hz:g} --seconds 60 -o {target}\nCtrl-C stops.",
              file=sys.stderr, flush=True)
        while not all(unit.wait(0.5 / len(units)) for unit in units):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        for unit in units:
            unit.stop()
    for unit in units:
        s = unit.stats
        print(f"magcal emulate: {unit.unit_id or unit.port}: sent {s.sent} frames "
              f"({s.corrupted} corrupted), dropped {s.dropped}, {s.garbage_bursts} garbage "
              f"bursts, {s.lost_bytes} bytes lost (nobody reading)", file=sys.stderr)
    return 0


def _emulated_units(args) -> list[EmulatedUnit]:
    if args.units < 1:
        raise InputError(f"--units {args.units}: give at least 1")
    sensor = load_sensor(args.sensor) if args.sensor else None
    options = _device_options(args)
    units = []
    for k in range(args.units):
        suffix = f"-{k + 1}" if args.units > 1 else ""
        unit_id = args.unit_id + suffix if args.unit_id else None
        link = args.link.with_name(args.link.name + suffix) if args.link else None
        tcp_port = args.tcp_port + k if args.tcp_port else 0
        units.append(EmulatedUnit(
            args.protocol, args.rate, sensor, seconds=args.seconds, garbage=args.garbage,
            drop=args.drop, bad_crc=args.bad_crc, unplug_after=args.unplug_after,
            seed=args.seed + k, link=link, unit_id=unit_id, transport=args.transport,
            tcp_port=tcp_port, time_scale=args.time_scale, device_options=options))
    return units


def _device_options(args) -> dict | None:
    """--config-mode / --no-answer for a device model (units with a handshake)."""
    if not PROTOCOL_INFO[args.protocol].device:
        if args.config_mode or args.no_answer:
            raise InputError(f"--config-mode and --no-answer are for units with a connect "
                             f"handshake; {args.protocol} units just stream")
        return None
    if args.unit_id:
        raise InputError(f"--unit-id: an emulated {args.protocol} unit says its own id when "
                         "asked (drawn from --seed): leave --unit-id out")
    options = {"streaming": False} if args.config_mode else {}
    return {**options, "answers": False} if args.no_answer else options


def _save_truths(units: list[EmulatedUnit], path: Path | None) -> None:
    if not path:
        return
    for unit in units:
        target = path if len(units) == 1 else path.with_name(
            f"{path.stem}-{safe_name(unit.unit_id or str(unit.seed))}{path.suffix}")
        unit.truth.save(target)


def _interrupt_on_sigterm() -> None:
    """Let ``kill`` end a recording or an emulator as cleanly as Ctrl-C does."""
    def interrupt(signum, frame):
        raise KeyboardInterrupt
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, interrupt)
