#!/usr/bin/env python3
"""The timing error budget, measured (docs/timing.md): for each IMU transport and arrival-time
jitter, the bandwidth and phase-at-bandwidth errors the bench reaches

  - without a strobe, after calibrating the fixed latency (`sweepbench calibrate` on a run
    with benchsim's ideal IMU, then the paper IMU captured on the calibrated bench), and
  - with the strobe (sim GPIO), for comparison,

against the exact truth of the IMU alone (tests/tools/accuracy_report --imu-only). Every run is live:
benchsim, `sweepbench capture` through the real drivers, `sweepbench analyze --run`.

Usage: scripts/timing_table.py [--build build] [--latency-ms 2] [--jitter-ms 0.05,0.25,0.5]
Prints a Markdown table. Takes about 40 s per row on 2 cores.
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# physics-short.json's feedback scaling: 0.2 deg/V on a 16-bit +-5 V ADC (3 udeg per LSB).
ADC_GAIN_DEG_PER_V = 0.2


def scenario(model, average, latency_s, jitter_s, seed, transport, strobe):
    sc = json.load(open(os.path.join(ROOT, "sim/scenarios/physics-short.json")))
    sc["name"] = "timing-table"
    sc["seed"] = seed
    sc["table"]["limits"] = {"max_angle_deg": 5, "max_rate_dps": 300,
                             "max_accel_dps2": 100000, "f_max_hz": 200}
    sc["imu"]["model"] = model
    sc["imu"]["average"] = average
    sc["imu"]["latency_s"] = latency_s
    sc["imu"]["jitter_s"] = jitter_s
    sc["transports"] = {"iio": {}, "modbus_tcp": {}, "imu_serial": {}}
    if transport == "can":
        sc["transports"]["imu_can"] = {}
    if strobe:
        sc["transports"]["gpio"] = {}
        sc["gpio"] = {"imu_strobe": True}
    return sc


class Benchsim:
    def __init__(self, build, work, sc):
        self.work = work
        path = os.path.join(work, "scenario.json")
        json.dump(sc, open(path, "w"))
        self.endpoints = os.path.join(work, "endpoints.json")
        if os.path.exists(self.endpoints):
            os.remove(self.endpoints)  # the previous bench's
        self.err = open(os.path.join(work, "benchsim.err"), "w")
        self.proc = subprocess.Popen(
            [os.path.join(build, "sim/benchsim"), "--scenario", path, "--endpoints", self.endpoints],
            stdout=subprocess.DEVNULL, stderr=self.err)
        for _ in range(200):
            if os.path.exists(self.endpoints) and os.path.getsize(self.endpoints) > 0:
                try:
                    self.ep = json.load(open(self.endpoints))
                    break
                except json.JSONDecodeError:
                    pass
            time.sleep(0.05)
        else:
            raise RuntimeError("benchsim did not start")

    def close(self):
        self.proc.terminate()
        self.proc.wait()
        self.err.close()


def sweepbench(build, *args):
    r = subprocess.run([os.path.join(build, "daemon/sweepbench"), *args], capture_output=True,
                       text=True)
    if r.returncode != 0:
        raise RuntimeError("sweepbench %s: %s" % (" ".join(args), r.stderr.strip()))
    return r.stdout


def capture(build, bench, sim, out):
    sweepbench(build, "capture", "--config", bench, "--endpoints", sim.endpoints, "--seconds",
               "15", "--sweep", "2,150,12", "--amplitude-dps", "20", "--preroll-s", "1.5",
               "--out", out)


def measure(build, work, transport, latency_s, jitter_s, strobe, hint_s, seed):
    """One capture of the paper IMU; returns (bw error %, phase-at-bw error deg)."""
    base = "sim-%s%s.json" % (transport, "-strobe" if strobe else "")
    bench = json.load(open(os.path.join(ROOT, "config/benches", base)))
    bench["imu"]["latency_s"] = hint_s
    bench["adc"]["gain_deg_per_v"] = ADC_GAIN_DEG_PER_V
    bench_path = os.path.join(work, "bench-%s.json" % ("strobe" if strobe else "cal"))
    json.dump(bench, open(bench_path, "w"))
    sim = Benchsim(build, work, scenario("paper", 5, latency_s, jitter_s, seed, transport, strobe))
    try:
        run = os.path.join(work, "run-%s" % ("strobe" if strobe else "arrival"))
        capture(build, bench_path, sim, run)
    finally:
        sim.close()
    out = os.path.join(work, "out-%s.json" % ("strobe" if strobe else "arrival"))
    sweepbench(build, "analyze", "--run", run, "--f-min", "4", "--f-max", "140", "--json", out)
    rep = json.load(open(out))
    # The exact truth of the IMU alone (tests/tools/accuracy_report, same definitions).
    errors = os.path.join(work, "errors.json")
    subprocess.run([os.path.join(build, "tests/accuracy_report"), "--scenario",
                    os.path.join(work, "scenario.json"), "--result", out, "--imu-only",
                    "--f-lo", "4", "--f-hi", "140", "--json", errors],
                   capture_output=True, check=False)
    e = json.load(open(errors))
    return (e["bandwidth_error_percent"], e["phase_at_bandwidth_error_deg"],
            rep["run"]["time_source"]["response"])


def calibrate(build, work, transport, latency_s, jitter_s):
    bench_path = os.path.join(work, "bench-cal.json")
    bench = json.load(open(os.path.join(ROOT, "config/benches/sim-%s.json" % transport)))
    bench["imu"]["latency_s"] = 0.0
    bench["adc"]["gain_deg_per_v"] = ADC_GAIN_DEG_PER_V
    json.dump(bench, open(bench_path, "w"))
    sim = Benchsim(build, work, scenario("ideal", 1, latency_s, jitter_s, 5, transport, False))
    try:
        run = os.path.join(work, "run-cal")
        capture(build, bench_path, sim, run)
    finally:
        sim.close()
    res = os.path.join(work, "cal.json")
    sweepbench(build, "calibrate", "--run", run, "--json", res)
    return json.load(open(res))["residual_delay_s"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build", default=os.path.join(ROOT, "build"))
    ap.add_argument("--latency-ms", type=float, default=2.0)
    ap.add_argument("--jitter-ms", default="0.05,0.25,0.5")
    ap.add_argument("--transports", default="serial,can")
    a = ap.parse_args()
    print("| transport | latency | jitter (+-) | calibrated latency | no strobe: bandwidth error "
          "| no strobe: phase error at bandwidth | strobe: bandwidth error | strobe: phase error "
          "at bandwidth |")
    print("|---|---|---|---|---|---|---|---|")
    for transport in a.transports.split(","):
        for j_ms in [float(x) for x in a.jitter_ms.split(",")]:
            work = tempfile.mkdtemp(prefix="timing-table-")
            try:
                lat = a.latency_ms * 1e-3
                jit = j_ms * 1e-3
                tau = calibrate(a.build, work, transport, lat, jit)
                bw_a, ph_a, basis = measure(a.build, work, transport, lat, jit, False, tau, 17)
                # The strobe matcher's hint: a little under the calibrated least delay.
                bw_s, ph_s, _ = measure(a.build, work, transport, lat, jit, True,
                                        max(0.0, tau - 0.5e-3), 17)
                print("| %s (%s) | %.1f ms | %.2f ms | %.3f ms | %+.3f %% | %+.3f deg | %+.4f %% | "
                      "%+.4f deg |" % (transport, basis, a.latency_ms, j_ms, tau * 1e3, bw_a, ph_a,
                                       bw_s, ph_s), flush=True)
            finally:
                shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
