"""Sensor-unit connection benchmark: loss, decoder throughput, latency, fault accounting.

Several units live (8 x 200 Hz, 60 s; --quick: 10 s) over each transport (pty, loopback
socket), of mixed protocols (by default every protocol with an emulated device model or
encoder that can stream at that rate: binary-v1 and the Xsens MTi's xsens-mtdata2, plus
shimmer3 where registered; units with a handshake are connected by their reader thread and
start streaming when it has configured them): the units run in a child process (as real
units are outside the recorder), each port has its own reader thread that decodes and
streams a recording to disk, as ``magcal record --port ... -o DIR`` does. Per unit: frames
sent, received, lost, sequence gaps; the recorder's CPU use (process time over wall time,
all threads); latency from the unit's write to the reader's read (same monotonic clock in
both processes) and the reader's time to decode and queue one read.

Over a real pseudo-terminal (EmulatedUnit -> pty -> pyserial -> Acquisition):
  * samples sent vs received at 200 Hz and 1000 Hz (binary-v1), end-to-end latency
    (emulator's send time to the reader's arrival time, same monotonic clock);
  * with 1 % garbage bursts and 1 % corrupted frames: good frames kept, bad ones counted.
Offline: decoder throughput per protocol in samples per CPU-second (time.process_time).

    python benchmarks/bench_device.py            # 8 units x 60 s; 10 s per single-unit run
    python benchmarks/bench_device.py --quick    # 8 units x 10 s; 2 s per single-unit run
    python benchmarks/bench_device.py --units 4 --rate 500 --multi-seconds 20
    python benchmarks/bench_device.py --protocols binary-v1   # the units of one protocol
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from magcal.device.acquisition import Acquisition
from magcal.device.emulator import EmulatedUnit, SampleSource, ptys_available
from magcal.device.handshake import ConnectOptions, run_handshake
from magcal.device.protocols import (
    PROTOCOL_INFO,
    PROTOCOLS,
    make_decoder,
    make_encoder,
    sensor_for_protocol,
)

BAUD = 921600  # what labs set MTis to for high rates (ptys and sockets do not enforce it)
MIXED = [name for name in ("binary-v1", "xsens-mtdata2", "shimmer3") if name in PROTOCOL_INFO]


def stream_over_pty(protocol: str, rate: float, seconds: float, **faults) -> dict:
    acq = Acquisition.simulated(protocol, rate, seconds=seconds, log_send_times=True, seed=1,
                                **faults)
    with acq:
        acq.wait(seconds + 10)
    samples, unit, stats = acq.buffer.drain(), acq.emulator.stats, acq.stats
    result = {"sent": unit.sent, "received": len(samples), "unit": unit, "stats": stats}
    if not faults and len(samples) == len(acq.emulator.send_log):
        sent_at = np.array([t for _, t in acq.emulator.send_log])
        latency_ms = 1e3 * (samples.arrival - sent_at)
        result["latency_ms"] = (np.median(latency_ms), np.percentile(latency_ms, 99))
    return result


def wire_bytes(protocol: str, sensor, n: int) -> bytes:
    """``n`` simulated samples as the protocol's unit sends them: its encoder's frames, or
    what its device model answers to the protocol's handshake (run in memory) followed by
    its data packets at its default rate."""
    info = PROTOCOL_INFO[protocol]
    if not info.device:
        frames = make_encoder(protocol, sensor).encode(*SampleSource(sensor, 1000.0).take(n))
        return b"".join(frames)
    unit, heard, inbox = info.device(), bytearray(), bytearray()

    def write(data: bytes) -> None:
        reply = unit.receive(data)
        heard.extend(reply)
        inbox.extend(reply)

    def read() -> bytes:
        out = bytes(inbox)
        inbox.clear()
        return out
    run_handshake(info.handshake(ConnectOptions()), write, read)
    return bytes(heard) + b"".join(unit.frames(*SampleSource(sensor, unit.rate_hz).take(n)))


def decoder_throughput(protocol: str, n: int = 100_000, chunk: int = 4096) -> float:
    sensor = sensor_for_protocol(protocol)
    data = wire_bytes(protocol, sensor, n)
    decoder = make_decoder(protocol, sensor)
    start = time.process_time()
    decoded = sum(len(decoder.feed(data[i:i + chunk])) for i in range(0, len(data), chunk))
    elapsed = time.process_time() - start
    # A decoder may hold its last packet until the next one confirms it (shimmer3).
    assert n - 1 <= decoded <= n, f"{protocol}: decoded {decoded} of {n}"
    return decoded / elapsed


def serve_units(count: int, rate: float, seconds: float, transport: str, folder: Path,
                protocols: list[str]) -> None:
    """The child process: ``count`` paused units; prints their ports, streams on 'go' (stdin),
    then saves each unit's send log and counts in ``folder``. Units with a handshake wait in
    config mode until their reader has configured them."""
    units = [EmulatedUnit(protocols[k % len(protocols)], rate, seed=k + 1, seconds=seconds,
                          transport=transport, log_send_times=True,
                          device_options=_config_mode(protocols[k % len(protocols)]))
             .start(paused=True) for k in range(count)]
    print(json.dumps([u.port for u in units]), flush=True)
    sys.stdin.readline()
    cpu0, wall0 = time.process_time(), time.monotonic()
    for unit in units:
        unit.resume()
    for unit in units:
        unit.wait()
    cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
    counts = {}
    for k, unit in enumerate(units):
        np.save(folder / f"send_{k}.npy", np.array([t for _, t in unit.send_log]))
        counts[unit.unit_id] = {"sent": unit.stats.sent, "lost_bytes": unit.stats.lost_bytes}
    (folder / "units.json").write_text(json.dumps({"units": counts, "cpu_s": cpu,
                                                   "wall_s": wall}))


def _config_mode(protocol: str) -> dict | None:
    return {"streaming": False} if PROTOCOL_INFO[protocol].device else None


def units_live(count: int, rate: float, seconds: float, transport: str,
               protocols: list[str]) -> dict:
    """``count`` units streamed live into one recorder (this process); see the docstring."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        child = subprocess.Popen(
            [sys.executable, __file__, "--serve", str(count), str(rate), str(seconds), transport,
             str(folder), ",".join(protocols)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            text=True)
        ports = json.loads(child.stdout.readline())
        units = [Acquisition(port, protocols[k % len(protocols)], rate_hz=rate, baudrate=BAUD)
                 for k, port in enumerate(ports)]
        for acq in units:
            acq.record_identified(lambda info, f=folder: f / f"{info.get('unit_id', 'x')}.csv")
            acq.start()
        cpu0, wall0 = time.process_time(), time.monotonic()
        child.stdin.write("go\n")
        child.stdin.flush()
        for acq in units:
            acq.wait(seconds + 30)
        cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
        child.wait(30)
        served = json.loads((folder / "units.json").read_text())
        rows = [_unit_row(k, acq, served, folder) for k, acq in enumerate(units)]
        for acq in units:
            acq.stop()
    return {"rows": rows, "cpu": cpu, "wall": wall, "child_cpu": served["cpu_s"],
            "child_wall": served["wall_s"]}


def _unit_row(k: int, acq: Acquisition, served: dict, folder: Path) -> dict:
    samples, stats = acq.buffer.drain(), acq.stats
    unit_id = acq.device_info.get("unit_id", "?")
    sent_at = np.load(folder / f"send_{k}.npy")
    row = {"unit": unit_id, "protocol": acq.protocol,
           "sent": served["units"][unit_id]["sent"], "received": len(samples),
           "gaps": stats.dropped, "crc": stats.crc_errors, "written": acq.last_writer.samples,
           "latency_ms": (float("nan"),) * 3,
           "decode_us": 1e6 * stats.decode_s / max(stats.samples, 1),
           "max_decode_ms": stats.max_decode_ms}
    if len(samples) == len(sent_at):
        latency = 1e3 * (samples.arrival - sent_at)
        row["latency_ms"] = (np.median(latency), np.percentile(latency, 99), latency.max())
    return row


def print_units_live(count: int, rate: float, seconds: float, protocols: list[str]) -> None:
    print(f"{count} units x {rate:g} Hz live for {seconds:g} s, {' / '.join(protocols)}, one "
          "reader thread per unit, recordings streamed to disk")
    print(f"{'transport':>9} {'protocol':>13} {'unit':>9} {'sent':>7} {'received':>9} "
          f"{'written':>8} {'lost':>5} {'gaps':>5} {'latency ms median':>18} {'p99':>6} {'max':>6} "
          f"{'decode us/sample':>17} {'max ms':>7}")
    load = _load()
    transports = ["pty", "socket"] if ptys_available() else ["socket"]
    for transport in transports:
        result = units_live(count, rate, seconds, transport, protocols)
        for r in result["rows"]:
            median, p99, worst = r["latency_ms"]
            print(f"{transport:>9} {r['protocol']:>13} {r['unit']:>9} {r['sent']:7d} "
                  f"{r['received']:9d} {r['written']:8d} {r['sent'] - r['received']:5d} "
                  f"{r['gaps']:5d} {median:18.2f} {p99:6.2f} {worst:6.1f} {r['decode_us']:17.1f} "
                  f"{r['max_decode_ms']:7.2f}")
        sent = sum(r["sent"] for r in result["rows"])
        lost = sum(r["sent"] - r["received"] for r in result["rows"])
        print(f"{transport:>9} {'':>13} {'all':>9} {sent:7d} {sent - lost:9d} {'':8} {lost:5d}   "
              f"recorder CPU {100 * result['cpu'] / result['wall']:.0f} % of one core "
              f"({result['cpu']:.1f} s in {result['wall']:.1f} s); emulators (child) "
              f"{100 * result['child_cpu'] / result['child_wall']:.0f} %")
    print(f"machine: {_cores()} cores; load average (1, 5, 15 min) before: "
          f"{', '.join(f'{x:.1f}' for x in load)}\n")


def _cores() -> int:
    return os.cpu_count() or 0


def _load() -> tuple[float, ...]:
    return os.getloadavg() if hasattr(os, "getloadavg") else ()


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--serve":
        count, rate, seconds, transport, folder, protocols = sys.argv[2:8]
        serve_units(int(count), float(rate), float(seconds), transport, Path(folder),
                    protocols.split(","))
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="10 s for the units live (not 60 s); 2 s single-unit runs (not 10 s)")
    parser.add_argument("--units", type=int, default=8)
    parser.add_argument("--rate", type=float, default=200.0)
    parser.add_argument("--multi-seconds", type=float, help="override the units-live duration")
    parser.add_argument("--only-multi", action="store_true", help="skip the single-unit runs")
    parser.add_argument("--protocols", default=",".join(MIXED),
                        help=f"the units' protocols, in turn (default {','.join(MIXED)})")
    args = parser.parse_args()
    seconds = 2.0 if args.quick else 10.0
    print_units_live(args.units, args.rate, args.multi_seconds or (10.0 if args.quick else 60.0),
                     args.protocols.split(","))
    if args.only_multi:
        return

    print(f"Loss and latency over a pty, binary-v1, {seconds:g} s per run")
    print(f"{'rate Hz':>8} {'sent':>7} {'received':>9} {'lost':>5} {'gaps':>5} "
          f"{'latency median ms':>18} {'p99 ms':>7}")
    for rate in (200.0, 1000.0):
        r = stream_over_pty("binary-v1", rate, seconds)
        median, p99 = r.get("latency_ms", (float("nan"), float("nan")))
        print(f"{rate:8.0f} {r['sent']:7d} {r['received']:9d} {r['sent'] - r['received']:5d} "
              f"{r['stats'].dropped:5d} {median:18.2f} {p99:7.2f}")

    print("\nDecoder throughput (offline, 100k samples fed in 4 KiB chunks)")
    print(f"{'protocol':>13} {'samples per CPU-second':>24}")
    for protocol in PROTOCOLS:
        print(f"{protocol:>13} {decoder_throughput(protocol):24,.0f}")

    print(f"\nFaults over a pty at 1000 Hz, {seconds:g} s: "
          "1 % garbage bursts, 1 % corrupted frames")
    print("(bad: binary-v1 corrupted frames vs CRC errors; text: corrupted + garbage lines vs "
          "malformed lines)")
    print(f"{'protocol':>10} {'good sent':>10} {'good kept':>10} {'bad sent':>9} "
          f"{'bad counted':>12} {'garbage bytes':>14} {'skipped bytes':>14}")
    for protocol in ("binary-v1", "motioncal"):
        r = stream_over_pty(protocol, 1000.0, seconds, garbage=0.01, bad_crc=0.01)
        s, unit = r["stats"], r["unit"]
        if protocol == "binary-v1":  # raw line noise between frames: skipped bytes only
            bad_sent, bad_counted = unit.corrupted, s.crc_errors
        else:  # each corrupted line and each garbage line is one rejected line
            bad_sent, bad_counted = unit.corrupted + unit.garbage_bursts, s.malformed + s.ignored
        print(f"{protocol:>10} {unit.sent - unit.corrupted:10d} {r['received']:10d} "
              f"{bad_sent:9d} {bad_counted:12d} {unit.garbage_bytes:14d} {s.skipped_bytes:14d}")


if __name__ == "__main__":
    main()
