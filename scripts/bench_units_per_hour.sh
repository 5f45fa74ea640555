#!/usr/bin/env bash
# Units per hour for the paper's test (config/tests/sim-paper.json: 1 -> 180 Hz in 240 s) on one
# simulated bench, before and after the two throughput levers of issue 14, each measured as a
# real daemon run on benchsim (sweepbenchd + `sweepbench run --wait`):
#   before   one unit per run, the test's 240 s sweep  (sim-serial-strobe bench, paper-live)
#   4 units  the four-unit fixture, the same 240 s sweep (sim-four-units bench, the paper's
#            table and reference on sim/scenarios/four-units.json's four IMUs)
#   plan     one unit, the sweep `sweepbench plan` proposes for this test and IMU
#   4 + plan the four-unit fixture at the plan's sweep
# Each line: the run's wall time (report.json wall_s: arming, rest, sweep, settling, analysis,
# reports), its verdicts, and units per hour with no handling and with HANDLING_S seconds of
# operator handling per run (loading and unloading the fixture: an assumption, not measured).
#   scripts/bench_units_per_hour.sh [BUILD_DIR] [HANDLING_S] [OUT_DIR]   (about 10 minutes)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
bin=$(cd "${1:-$root/build}" && pwd)
handling_s=${2:-60}
out=${3:-$root/out/units-per-hour}
mkdir -p "$out"
sim_dir=/tmp/sweepbench-sim  # the sim bench configs read benchsim's endpoints here

# The plan's proposal for the paper's test with the paper IMU (docs/plan.md).
"$bin/daemon/sweepbench" plan "$root/config/tests/sim-paper.json" \
  --bench "$root/config/benches/sim-serial-strobe.json" \
  --unit-model "$root/sim/scenarios/paper-live.json" --json "$out/plan.json" >"$out/plan.txt"
plan_s=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["proposal"]["duration_s"])' \
  "$out/plan.json")

# The test configs and the four-unit scenario with the paper's table, sweep and reference.
python3 - "$root" "$out" "$plan_s" <<'EOF'
import json, sys
root, out, plan_s = sys.argv[1], sys.argv[2], float(sys.argv[3])
paper = json.load(open(f"{root}/config/tests/sim-paper.json"))
units = json.load(open(f"{root}/config/tests/sim-four-units.json"))["units"]
def write(name, test):
    json.dump(test, open(f"{out}/test-{name}.json", "w"), indent=1)
write("before", paper)
four = dict(paper); four.pop("unit"); four["units"] = units
write("four", four)
short = json.loads(json.dumps(paper)); short["sweep"]["duration_s"] = plan_s
write("plan", short)
four_short = json.loads(json.dumps(four)); four_short["sweep"]["duration_s"] = plan_s
write("four-plan", four_short)
live = json.load(open(f"{root}/sim/scenarios/paper-live.json"))
sc = json.load(open(f"{root}/sim/scenarios/four-units.json"))
for key in ("sweep", "table", "reference"):
    sc[key] = live[key]
sc["name"] = "four-units-paper"
json.dump(sc, open(f"{out}/four-units-paper.json", "w"), indent=1)
EOF

pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; pids=(); }
trap cleanup EXIT

# One bench up (benchsim + sweepbenchd with its data dir under OUT_DIR), runs, bench down.
bench_up() {  # scenario bench_config
  rm -rf "$sim_dir" "$out/d.sock" && mkdir -p "$sim_dir"
  "$bin/sim/benchsim" --scenario "$1" --endpoints "$sim_dir/endpoints.json" \
    >"$out/benchsim.log" 2>&1 &
  pids+=($!)
  for _ in $(seq 100); do [[ -s $sim_dir/endpoints.json ]] && break; sleep 0.1; done
  python3 - "$2" "$out/bench.json" "$out/data" <<'EOF'
import json, sys
b = json.load(open(sys.argv[1])); b["data_dir"] = sys.argv[3]
json.dump(b, open(sys.argv[2], "w"))
EOF
  "$bin/daemon/sweepbenchd" --bench "$out/bench.json" --socket "$out/d.sock" \
    >>"$out/sweepbenchd.log" 2>&1 &
  pids+=($!)
  for _ in $(seq 150); do [[ -S $out/d.sock ]] && break; sleep 0.1; done
}

results=()
run() {  # label test_json
  set +e
  "$bin/daemon/sweepbench" run "$2" --wait --json --socket "$out/d.sock" >"$out/$1.run.json"
  set -e
  results+=("$(python3 - "$1" "$out/$1.run.json" "$handling_s" <<'EOF'
import json, sys
label, run_file, handling_s = sys.argv[1], sys.argv[2], float(sys.argv[3])
run = json.load(open(run_file))
report = json.load(open(run["run_dir"] + "/report.json"))
units = report.get("units") or [{"serial_number": report["unit"]["serial_number"],
                                 "verdict": report["verdict"]}]
wall_s = report["wall_s"]
verdicts = " ".join(f'{u["serial_number"]}={u["verdict"]}' for u in units)
n = len(units)
print(f'| {label} | {report["test"]["sweep"]["duration_s"]:.2f} | {wall_s:.1f} | {n} | '
      f'{3600 * n / wall_s:.1f} | {3600 * n / (wall_s + handling_s):.1f} | {verdicts} |')
EOF
)")
}

bench_up "$root/sim/scenarios/paper-live.json" "$root/config/benches/sim-serial-strobe.json"
run "before" "$out/test-before.json"
run "plan" "$out/test-plan.json"
cleanup
bench_up "$out/four-units-paper.json" "$root/config/benches/sim-four-units.json"
run "4 units" "$out/test-four.json"
run "4 units + plan" "$out/test-four-plan.json"
cleanup

echo "plan's proposal for the paper's test: duration_s $plan_s (docs/plan.md)"
echo "| case | sweep s | run wall s | units | units/h (no handling) | units/h (+${handling_s} s handling) | verdicts |"
echo "|---|---|---|---|---|---|---|"
printf '%s\n' "${results[@]}"
