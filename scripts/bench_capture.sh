#!/bin/sh
# Capture benchmark (BENCHMARKS.md "Capture"): benchsim live with the IMU at 2 kHz output
# (3 axes, serial or CAN) and the ADC at 10 kHz; `sweepbench capture` records SECONDS (default
# 60) to a run directory; prints the capture's own summary (getrusage CPU of the capture
# process, counters, samples) and benchsim's counters. Usage:
#   scripts/bench_capture.sh BUILD_DIR [serial|can] [SECONDS]
set -eu
build=${1:?build dir}
transport=${2:-serial}
seconds=${3:-60}
src=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d /tmp/bench-capture-XXXXXX)
cat > "$work/scenario.json" <<JSON
{
  "name": "bench-capture", "seed": 3,
  "sweep": {"kind": "log", "f_start_hz": 1, "f_end_hz": 200, "duration_s": 50,
            "preroll_s": 2, "postroll_s": 1},
  "table": {"amplitude": 10, "amplitude_unit": "deg/s", "ramp_s": 0.5},
  "reference": {"quantity": "angle", "rate_hz": 10000,
                "adc": {"bits": 16, "range_v": 10, "gain_deg_per_v": 1}},
  "imu": {"model": {"preset": "paper"}, "internal_rate_hz": 2000, "average": 1,
          "decimation": 1, "latency_s": 0.001, "jitter_s": 0.0002},
  "transports": {"imu_can": {}, "iio": {"buffer_length": 16384}}
}
JSON
"$build/sim/benchsim" --scenario "$work/scenario.json" --endpoints "$work/endpoints.json" \
  > /dev/null 2> "$work/benchsim.err" &
sim=$!
trap 'kill $sim 2>/dev/null; wait $sim 2>/dev/null; rm -rf "$work"' EXIT
i=0; while [ ! -s "$work/endpoints.json" ] && [ $i -lt 100 ]; do sleep 0.1; i=$((i+1)); done
echo "command: sweepbench capture --config config/benches/sim-$transport.json --seconds $seconds"
"$build/daemon/sweepbench" capture --config "$src/config/benches/sim-$transport.json" \
  --endpoints "$work/endpoints.json" --seconds "$seconds" --out "$work/run"
du -sh "$work/run/streams"
kill $sim; wait $sim || true
grep -E "imu_serial|imu_can|iio" "$work/benchsim.err" || true
