#!/usr/bin/env bash
# The main job, on the simulated bench:
#  1. a complete simulated acceptance test: benchsim (table over Modbus TCP, IMU over a serial
#     pty, angle feedback over an IIO-like FIFO) + sweepbenchd + `sweepbench run --wait`,
#     printing the verdict and writing the report (report.json, bode.csv, report.html);
#  2. the paper's experiment (PAPER.md, 240 s) simulated with exact truth and analysed by
#     `sweepbench analyze` with both methods, printed like the paper's Table 1.
#   scripts/demo.sh [OUT_DIR]        (default out/)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
out=${1:-$root/out}
"$root/scripts/deps.sh"
# Only the binaries this script runs (a fresh 2-core machine builds them in a fraction of the
# time of the whole tree with its tests); scripts/test.sh builds everything.
TARGETS="benchsim sweepbenchd sweepbench accuracy_report" "$root/scripts/build.sh"
bin=${BUILD_DIR:-$root/build}
mkdir -p "$out"

echo "== 1. acceptance test on the simulated bench (sim/scenarios/acceptance-demo.json, config/tests/sim-short-x.json)"
sim_dir=/tmp/sweepbench-sim          # config/benches/sim-serial.json reads its endpoints here
sock=$out/sweepbenchd.sock
rm -rf "$sim_dir" "$sock" && mkdir -p "$sim_dir"
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; }
trap cleanup EXIT
"$bin/sim/benchsim" --scenario "$root/sim/scenarios/acceptance-demo.json" \
  --endpoints "$sim_dir/endpoints.json" >"$out/benchsim.log" 2>&1 &
pids+=($!)
for _ in $(seq 100); do [[ -s $sim_dir/endpoints.json ]] && break; sleep 0.1; done
"$bin/daemon/sweepbenchd" --bench "$root/config/benches/sim-serial.json" --socket "$sock" \
  >"$out/sweepbenchd.log" 2>&1 &
pids+=($!)
for _ in $(seq 100); do [[ -S $sock ]] && break; sleep 0.1; done
set +e
"$bin/daemon/sweepbench" run "$root/config/tests/sim-short-x.json" --wait --socket "$sock"
verdict=$?
set -e
echo "(sweepbench run exit status $verdict: 0 pass, 1 fail, 2 error, 3 invalid, 4 retest; daemon log $out/sweepbenchd.log)"
cleanup
pids=()

echo
echo "== 2. the paper's experiment (sim/scenarios/paper.json) against exact truth"
paper=$out/paper
mkdir -p "$paper"
"$bin/daemon/sweepbench" simulate --scenario "$root/sim/scenarios/paper.json" --out "$paper"
"$bin/daemon/sweepbench" analyze --reference "$paper/reference.csv" --response "$paper/response.csv" \
  --reference-quantity rate --f-min 1 --f-max 180 --json "$paper/analysis.json" --csv "$paper/bode.csv"
"$bin/daemon/sweepbench" analyze --reference "$paper/reference.csv" --response "$paper/response.csv" \
  --reference-quantity rate --f-min 1 --f-max 180 --method paper --json "$paper/analysis-paper.json"
"$bin/tests/accuracy_report" --scenario "$root/sim/scenarios/paper.json" \
  --result "$paper/analysis.json" --paper-result "$paper/analysis-paper.json"
echo
echo "reports: the acceptance run's directory (above), $paper/analysis.json, $paper/bode.csv"
exit "$verdict"
