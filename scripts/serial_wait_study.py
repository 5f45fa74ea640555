#!/usr/bin/env python3
"""What a serial reader's wait after each read (bench config imu.read_wait_us) costs the arrival
timing (BENCHMARKS.md "Several units: the capture budget", docs/daemon.md imu.read_wait_us).

For each wait, interleaved: benchsim live with the paper IMU at 2 kHz output on its serial pty
(latency and jitter as given), `sweepbench capture` of 15 s (sim-serial.json with the wait), then
each sample's delay from its true sample instant (benchsim's truth: imu_counter0_monotonic_ns +
counter x imu_output_period_ns) to the host clock just before the read that delivered it. The
least delay is what the one-sided clock fit reads (docs/timing.md); printed over the run and
per 3 s window.

Usage: scripts/serial_wait_study.py [--build build] [--latency-ms 1] [--jitter-ms 0.2]
                                    [--runs 3] [--waits-us 0,1000,2000]
Takes about 25 s per capture; run it on a quiet machine (wake-ups are what it measures).
"""
import argparse
import json
import os
import shutil
import struct
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import timing_table as tt  # noqa: E402  (Benchsim, capture, scenario)


def read_rates(path):
    """(counter, t_host_before_ns) of every rate record (docs/run-directory.md)."""
    b = open(path, "rb").read()
    if b[:8] != b"SWBSTRM1":
        raise RuntimeError(path + ": not a stream file")
    off, out = 64, []
    while off + 24 <= len(b):
        magic, _, count, _, _ = struct.unpack_from("<IIIIQ", b, off)
        if magic != 0x4B4C4253:
            raise RuntimeError(path + ": bad block at %d" % off)
        for k in range(count):
            r = off + 24 + 64 * k
            out.append((struct.unpack_from("<I", b, r)[0], struct.unpack_from("<q", b, r + 8)[0]))
        off += 24 + 64 * count + 4
    return out


def delays_us(run, truth_file):
    live = json.load(open(truth_file))["live"]
    c0, per = live["imu_counter0_monotonic_ns"], live["imu_output_period_ns"]
    wrap = 65536 * per  # the wire counter wraps; the truth's output index does not
    out = []
    for cnt, t_before in read_rates(os.path.join(run, "streams/imu.sbs")):
        d = t_before - (c0 + cnt * per)
        out.append(((d + wrap / 2) % wrap - wrap / 2) / 1e3)
    return out, 1e9 / per


def one(build, latency_s, jitter_s, wait_us, seed):
    work = tempfile.mkdtemp(prefix="serial-wait-")
    try:
        bench = json.load(open(os.path.join(tt.ROOT, "config/benches/sim-serial.json")))
        bench["imu"]["latency_s"] = latency_s
        bench["imu"]["read_wait_us"] = wait_us
        bench["adc"]["gain_deg_per_v"] = tt.ADC_GAIN_DEG_PER_V
        bench_path = os.path.join(work, "bench.json")
        json.dump(bench, open(bench_path, "w"))
        sc = tt.scenario("paper", 5, latency_s, jitter_s, seed, "serial", False)
        sc["imu"]["internal_rate_hz"] = 10000.0
        sc["imu"]["decimation"] = 5
        sim = tt.Benchsim(build, work, sc)
        truth = sim.ep["truth"]
        try:
            run = os.path.join(work, "run")
            tt.capture(build, bench_path, sim, run)
        finally:
            sim.close()
        d, rate_hz = delays_us(run, truth)
        win = int(3 * rate_hz)
        mins = [min(d[k:k + win]) for k in range(0, len(d) - win + 1, win)]
        s = sorted(d)
        print("wait %5d us: %d samples, least delay %.1f us, 0.1 %% %.1f, median %.1f; per 3 s: %s"
              % (wait_us, len(d), s[0], s[len(s) // 1000], s[len(s) // 2],
                 " ".join("%.1f" % m for m in mins)), flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build", default=os.path.join(tt.ROOT, "build"))
    ap.add_argument("--latency-ms", type=float, default=1.0)
    ap.add_argument("--jitter-ms", type=float, default=0.2)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--waits-us", default="0,1000,2000")
    a = ap.parse_args()
    for k in range(a.runs):
        for w in [int(x) for x in a.waits_us.split(",")]:
            one(a.build, a.latency_ms * 1e-3, a.jitter_ms * 1e-3, w, 17 + k)
    return 0


if __name__ == "__main__":
    sys.exit(main())
