#!/usr/bin/env bash
# benchsim throughput (BENCHMARKS.md "benchsim throughput"): runs benchsim live on
# sim/scenarios/throughput.json (IMU 2 kHz x 3 axes on the serial pty AND the CAN socket, ADC
# at 10 kHz) for SECONDS with plain readers (tests/bench/benchsim_drain.cpp) draining the pty,
# the CAN socket and the IIO FIFO, a sweep commanded over Modbus; then reports benchsim's own
# per-worker lateness (printed on SIGTERM), its CPU use (/proc/PID/stat utime+stime over its
# wall time) and the readers' counts.
#
#   scripts/bench_benchsim.sh [BUILD_DIR] [SECONDS]      (defaults: build-phys, 60)
#
# Needs the targets benchsim and benchsim_drain built in BUILD_DIR.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="${1:-$root/build-phys}"
seconds="${2:-60}"
benchsim="$build/sim/benchsim"
drain="$build/tests/benchsim_drain"
for b in "$benchsim" "$drain"; do
  [[ -x "$b" ]] || { echo "bench_benchsim: $b not built" >&2; exit 2; }
done
work="$(mktemp -d /tmp/bench-benchsim-XXXXXX)"
trap 'rm -rf "$work"' EXIT

echo "machine: $(uname -srm); $(nproc) cores; $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //')"
echo "load average before: $(cut -d' ' -f1-3 /proc/loadavg)"
clk_tck="$(getconf CLK_TCK)"
t0="$(date +%s.%N)"
"$benchsim" --scenario "$root/sim/scenarios/throughput.json" --endpoints "$work/endpoints.json" \
  >"$work/stdout" 2>"$work/stderr" &
pid=$!
for _ in $(seq 1 200); do [[ -s "$work/endpoints.json" ]] && break; sleep 0.05; done
[[ -s "$work/endpoints.json" ]] || { echo "benchsim did not start:" >&2; cat "$work/stderr" >&2; exit 1; }
# The sweep ends 2 s before the readers stop, so the whole run is under load.
"$drain" --endpoints "$work/endpoints.json" --seconds "$seconds" \
  --sweep-s "$(awk -v s="$seconds" 'BEGIN{print s - 3.5}')" >"$work/drain.json"
t1="$(date +%s.%N)"
# utime + stime (fields 14, 15 of /proc/PID/stat; the name in field 2 has no spaces here).
read -r utime stime < <(awk '{print $14, $15}' "/proc/$pid/stat")
threads="$(awk '{print $20}' "/proc/$pid/stat")"
kill -TERM "$pid"
wait "$pid" || true
echo "load average after:  $(cut -d' ' -f1-3 /proc/loadavg)"
echo "command: scripts/bench_benchsim.sh $build $seconds"
awk -v u="$utime" -v s="$stime" -v hz="$clk_tck" -v t0="$t0" -v t1="$t1" -v th="$threads" 'BEGIN{
  cpu = (u + s) / hz; wall = t1 - t0;
  printf "benchsim cpu: user %.2f s, system %.2f s over %.1f s of its life = %.1f %% of one core (%d threads)\n",
         u / hz, s / hz, wall, 100 * cpu / wall, th }'
grep '^benchsim: ' "$work/stderr"
echo "readers: $(cat "$work/drain.json")"
