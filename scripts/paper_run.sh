#!/usr/bin/env bash
# The paper's full experiment (PAPER.md: 1 -> 180 Hz in 240 s) as a live acceptance run on the
# simulated bench: benchsim (sim/scenarios/paper-live.json: table over Modbus TCP, the paper IMU
# on a serial pty with its sample strobe on the sim GPIO, the angle through a 24-bit ADC on the
# IIO FIFO) + sweepbenchd (config/benches/sim-serial-strobe.json) + `sweepbench run
# config/tests/sim-paper.json --wait`; then the run's result against the exact truth of the IMU
# alone (tests/tools/accuracy_report --imu-only). About 4.5 minutes.
#   scripts/paper_run.sh [OUT_DIR]        (default out/paper-run/)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
out=${1:-$root/out/paper-run}
"$root/scripts/deps.sh"
"$root/scripts/build.sh"
bin=$root/build
mkdir -p "$out"
sim_dir=/tmp/sweepbench-sim          # the sim bench configs read benchsim's endpoints here
sock=$out/sweepbenchd.sock
rm -rf "$sim_dir" "$sock" && mkdir -p "$sim_dir"
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; }
trap cleanup EXIT
"$bin/sim/benchsim" --scenario "$root/sim/scenarios/paper-live.json" \
  --endpoints "$sim_dir/endpoints.json" >"$out/benchsim.log" 2>&1 &
pids+=($!)
for _ in $(seq 100); do [[ -s $sim_dir/endpoints.json ]] && break; sleep 0.1; done
"$bin/daemon/sweepbenchd" --bench "$root/config/benches/sim-serial-strobe.json" --socket "$sock" \
  >"$out/sweepbenchd.log" 2>&1 &
pids+=($!)
for _ in $(seq 150); do [[ -S $sock ]] && break; sleep 0.1; done
set +e
"$bin/daemon/sweepbench" run "$root/config/tests/sim-paper.json" --wait --socket "$sock" \
  --json >"$out/run.json"
verdict=$?
set -e
cleanup
pids=()
run_dir=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["run_dir"])' "$out/run.json")
echo "run $run_dir: exit status $verdict (0 pass, 1 fail, 2 error)"
python3 -c 'import json,sys; json.dump(json.load(open(sys.argv[1]))["steps"][0], open(sys.argv[2], "w"))' \
  "$run_dir/report.json" "$out/step.json"
echo
"$bin/tests/accuracy_report" --scenario "$root/sim/scenarios/paper-live.json" \
  --result "$out/step.json" --imu-only --f-lo 1.2 --f-hi 171 || true
echo "reports: $run_dir/report.json, report.html, bode.csv"
exit "$verdict"
