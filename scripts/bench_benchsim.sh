#!/usr/bin/env bash
# benchsim throughput (BENCHMARKS.md "benchsim throughput"): runs benchsim live on SCENARIO for
# SECONDS with plain readers (tests/bench/benchsim_drain.cpp), a sweep commanded over Modbus;
# then reports benchsim's own per-worker lateness and per-transport counters (printed on
# SIGTERM), its CPU use (/proc/PID/stat utime+stime over its wall time) and the readers' counts.
#   - sim/scenarios/throughput.json (default): the IMU at 2 kHz x 3 axes on the serial pty AND
#     the CAN socket, ADC at 10 kHz; one reader drains the pty, the CAN socket and the IIO FIFO.
#   - a scenario with several IMUs (`imus`, e.g. sim/scenarios/throughput-8imu.json: 8 units,
#     4 serial ptys and 4 CAN positions each on a bus of its own, docs/benchsim.md "Several
#     IMUs on one table"): one reader per serial pty, one per CAN socket other than the
#     top-level one, and one for the top-level CAN socket and the IIO FIFO that also commands
#     the sweep. The CAN readers know the default layout's ids only: they check an offset-0
#     position's counters and count other offsets' frames as unknown_id; benchsim's own
#     per-position counters cover them all.
#
#   scripts/bench_benchsim.sh [BUILD_DIR] [SECONDS] [SCENARIO]
#                                  (defaults: build-phys, 60, sim/scenarios/throughput.json)
#
# Needs the targets benchsim and benchsim_drain built in BUILD_DIR.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="${1:-$root/build-phys}"
seconds="${2:-60}"
scenario="${3:-$root/sim/scenarios/throughput.json}"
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
"$benchsim" --scenario "$scenario" --endpoints "$work/endpoints.json" \
  >"$work/stdout" 2>"$work/stderr" &
pid=$!
for _ in $(seq 1 200); do [[ -s "$work/endpoints.json" ]] && break; sleep 0.05; done
[[ -s "$work/endpoints.json" ]] || { echo "benchsim did not start:" >&2; cat "$work/stderr" >&2; exit 1; }
# One endpoints file per reader: with several IMUs each serial pty alone and each CAN bus
# but the top-level one alone, the rest together; else everything in one.
python3 - "$work" <<'PY'
import json, sys
work = sys.argv[1]
ep = json.load(open(f"{work}/endpoints.json"))
if "imus" not in ep:
    json.dump(ep, open(f"{work}/ep-shared.json", "w"))
    sys.exit(0)
for e in ep["imus"]:
    if "imu_serial_pty" in e:
        json.dump({"imu_serial_pty": e["imu_serial_pty"]}, open(f"{work}/ep-{e['position']}.json", "w"))
    elif e.get("imu_can_socket") not in (None, ep.get("imu_can_socket")):
        json.dump({"imu_can_socket": e["imu_can_socket"]}, open(f"{work}/ep-{e['position']}.json", "w"))
shared = {k: ep[k] for k in ("modbus_tcp", "iio_dir", "iio_device", "imu_can_socket") if k in ep}
json.dump(shared, open(f"{work}/ep-shared.json", "w"))
PY
readers=()
for f in "$work"/ep-P*.json; do
  [[ -e "$f" ]] || continue
  "$drain" --endpoints "$f" --seconds "$seconds" >"${f%.json}.out" &
  readers+=($!)
done
# The sweep ends 2 s before the readers stop, so the whole run is under load.
"$drain" --endpoints "$work/ep-shared.json" --seconds "$seconds" \
  --sweep-s "$(awk -v s="$seconds" 'BEGIN{print s - 3.5}')" >"$work/ep-shared.out"
[[ ${#readers[@]} -eq 0 ]] || wait "${readers[@]}"
t1="$(date +%s.%N)"
# utime + stime (fields 14, 15 of /proc/PID/stat; the name in field 2 has no spaces here).
read -r utime stime < <(awk '{print $14, $15}' "/proc/$pid/stat")
threads="$(awk '{print $20}' "/proc/$pid/stat")"
kill -TERM "$pid"
wait "$pid" || true
echo "load average after:  $(cut -d' ' -f1-3 /proc/loadavg)"
echo "command: scripts/bench_benchsim.sh $build $seconds $scenario"
awk -v u="$utime" -v s="$stime" -v hz="$clk_tck" -v t0="$t0" -v t1="$t1" -v th="$threads" 'BEGIN{
  cpu = (u + s) / hz; wall = t1 - t0;
  printf "benchsim cpu: user %.2f s, system %.2f s over %.1f s of its life = %.1f %% of one core (%d threads)\n",
         u / hz, s / hz, wall, 100 * cpu / wall, th }'
grep '^benchsim: ' "$work/stderr"
for f in "$work"/ep-*.out; do
  n="$(basename "$f" .out)"
  echo "reader ${n#ep-}: $(cat "$f")"
done
