#!/usr/bin/env bash
# The capture budget of several units in one sweep (BENCHMARKS.md "Several units: the capture
# budget"): benchsim live on sim/scenarios/throughput-8imu.json (8 IMUs at 2 kHz output x 3
# axes: P1-P4 on serial ptys, P5-P8 each on a CAN bus of its own; the angle ADC at 10 kHz), `sweepbench
# capture` of every stream with config/benches/sim-throughput-8imu.json for SECONDS while a
# sweep runs, then `sweepbench analyze --run` of all 8 units. Reports the capture's CPU (its
# own getrusage, in capture.json: every driver thread, the recorder and the settle) as a share
# of one core, each capture thread's share over the middle half of the capture, the samples
# recorded and lost per unit, benchsim's lateness, and the analysis wall time for all units.
#
#   scripts/bench_capture_units.sh [BUILD_DIR] [SECONDS]      (defaults: build, 60)
#   BENCH_CONFIG=FILE scripts/bench_capture_units.sh ...      (a variant of the bench config)
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="${1:-$root/build}"
seconds="${2:-60}"
benchsim="$build/sim/benchsim"
sweepbench="$build/daemon/sweepbench"
for b in "$benchsim" "$sweepbench"; do
  [[ -x "$b" ]] || { echo "bench_capture_units: $b not built" >&2; exit 2; }
done
work="$(mktemp -d /tmp/bench-capture-units-XXXXXX)"
trap '[[ ${pid:-0} -gt 0 ]] && kill -TERM "$pid" 2>/dev/null; rm -rf "$work"' EXIT

echo "machine: $(uname -srm); $(nproc) cores; $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //')"
echo "load average before: $(cut -d' ' -f1-3 /proc/loadavg)"
"$benchsim" --scenario "$root/sim/scenarios/throughput-8imu.json" \
  --endpoints "$work/endpoints.json" >"$work/benchsim.out" 2>"$work/benchsim.err" &
pid=$!
for _ in $(seq 1 200); do [[ -s "$work/endpoints.json" ]] && break; sleep 0.05; done
[[ -s "$work/endpoints.json" ]] || { echo "benchsim did not start:" >&2; cat "$work/benchsim.err" >&2; exit 1; }
# The sweep fills the capture but for 1.5 s at each end (preroll 1 s, postroll 0.5 s).
sweep_s="$(awk -v s="$seconds" 'BEGIN{print s - 3}')"
"$sweepbench" capture --config "${BENCH_CONFIG:-$root/config/benches/sim-throughput-8imu.json}" \
  --endpoints "$work/endpoints.json" --seconds "$seconds" --sweep "1,180,$sweep_s" \
  --amplitude-dps 10 --out "$work/run" >"$work/capture.json" &
cpid=$!
# Per-thread CPU (utime + stime of /proc/PID/task/*/stat) over the middle half of the capture.
thread_cpu() { for t in /proc/$cpid/task/*; do
  echo "$(basename "$t") $(tr ' ' _ <"$t/comm") $(awk '{print $14 + $15}' "$t/stat")"; done; }
sleep "$(awk -v s="$seconds" 'BEGIN{print s / 4}')"
thread_cpu >"$work/threads0" 2>/dev/null || true
t0="$(date +%s.%N)"
sleep "$(awk -v s="$seconds" 'BEGIN{print s / 2}')"
thread_cpu >"$work/threads1" 2>/dev/null || true
t1="$(date +%s.%N)"
wait "$cpid"
kill -TERM "$pid"
wait "$pid" || true
pid=0
echo "load average after capture: $(cut -d' ' -f1-3 /proc/loadavg)"
echo "command: scripts/bench_capture_units.sh $build $seconds"
python3 - "$work/capture.json" <<'PY'
import json, sys
c = json.load(open(sys.argv[1]))
cpu = c["cpu_user_s"] + c["cpu_system_s"]
print(f"capture cpu: user {c['cpu_user_s']:.2f} s, system {c['cpu_system_s']:.2f} s over "
      f"{c['wall_s']:.1f} s wall = {100 * cpu / c['wall_s']:.1f} % of one core")
lost = 0
for name, n in sorted(c["imu_samples_by_stream"].items()):
    k = c["counters"][name]
    lost += k["lost_samples"]
    print(f"  {name}: {n} samples recorded, lost {k['lost_samples']}, overruns {k['overruns']}, "
          f"kernel_dropped_frames {k.get('kernel_dropped_frames', 0)}")
a = c["counters"]["adc"]
print(f"  adc: {c['adc_samples']} samples recorded, overruns {a.get('overruns', 0)}")
print(f"IMU samples lost in all: {lost}")
PY
echo "capture threads, share of one core over the middle half ($(awk -v a="$t0" -v b="$t1" 'BEGIN{printf "%.1f", b - a}') s):"
join <(sort "$work/threads0") <(sort "$work/threads1") |
  awk -v w="$(awk -v a="$t0" -v b="$t1" 'BEGIN{print b - a}')" -v hz="$(getconf CLK_TCK)" \
    '{printf "  %-14s %5.1f %%\n", $2, 100 * ($5 - $3) / hz / w}' | sort -k1,1 -s
grep '^benchsim: lateness' "$work/benchsim.err" || true
start="$(date +%s.%N)"
"$sweepbench" analyze --run "$work/run" --f-min 1.2 --f-max 171 --json "$work/units.json" \
  >"$work/analyze.txt"
end="$(date +%s.%N)"
cat "$work/analyze.txt"
awk -v a="$start" -v b="$end" 'BEGIN{printf "analysis of all units after the sweep: %.2f s wall\n", b - a}'
