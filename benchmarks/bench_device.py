"""Sensor-unit connection benchmark: loss, decoder throughput, latency, fault accounting.

Over a real pseudo-terminal (EmulatedUnit -> pty -> pyserial -> Acquisition):
  * samples sent vs received at 200 Hz and 1000 Hz (binary-v1), end-to-end latency
    (emulator's send time to the reader's arrival time, same monotonic clock);
  * with 1 % garbage bursts and 1 % corrupted frames: good frames kept, bad ones counted.
Offline: decoder throughput per protocol in samples per CPU-second (time.process_time).

    python benchmarks/bench_device.py            # 10 s per pty run
    python benchmarks/bench_device.py --quick    # 2 s per pty run (smoke test)
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from magcal.device.acquisition import Acquisition
from magcal.device.emulator import SampleSource
from magcal.device.protocols import PROTOCOLS, make_decoder, make_encoder, sensor_for_protocol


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


def decoder_throughput(protocol: str, n: int = 100_000, chunk: int = 4096) -> float:
    sensor = sensor_for_protocol(protocol)
    frames = make_encoder(protocol, sensor).encode(*SampleSource(sensor, 1000.0).take(n))
    data = b"".join(frames)
    decoder = make_decoder(protocol, sensor)
    start = time.process_time()
    decoded = sum(len(decoder.feed(data[i:i + chunk])) for i in range(0, len(data), chunk))
    elapsed = time.process_time() - start
    assert decoded == n, f"{protocol}: decoded {decoded} of {n}"
    return n / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2 s runs instead of 10 s")
    seconds = 2.0 if parser.parse_args().quick else 10.0

    print(f"Loss and latency over a pty, binary-v1, {seconds:g} s per run")
    print(f"{'rate Hz':>8} {'sent':>7} {'received':>9} {'lost':>5} {'gaps':>5} "
          f"{'latency median ms':>18} {'p99 ms':>7}")
    for rate in (200.0, 1000.0):
        r = stream_over_pty("binary-v1", rate, seconds)
        median, p99 = r.get("latency_ms", (float("nan"), float("nan")))
        print(f"{rate:8.0f} {r['sent']:7d} {r['received']:9d} {r['sent'] - r['received']:5d} "
              f"{r['stats'].dropped:5d} {median:18.2f} {p99:7.2f}")

    print("\nDecoder throughput (offline, 100k samples fed in 4 KiB chunks)")
    print(f"{'protocol':>10} {'samples per CPU-second':>24}")
    for protocol in PROTOCOLS:
        print(f"{protocol:>10} {decoder_throughput(protocol):24,.0f}")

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
