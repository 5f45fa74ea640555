#!/usr/bin/env bash
# The main job: the paper's experiment (PAPER.md: 1 -> 180 Hz log sweep in 240 s, 10 deg/s,
# 2 kHz internal, 5-sample average, 400 Hz output, its noise) simulated with exact truth, then
# analysed by the real CLI, both methods, and compared with the truth like the paper's Table 1.
#   scripts/demo.sh [OUT_DIR]        (default out/paper)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
out=${1:-$root/out/paper}
"$root/scripts/deps.sh"
"$root/scripts/build.sh"
bin=$root/build
mkdir -p "$out"
echo "== simulate: sim/scenarios/paper.json -> $out"
"$bin/daemon/sweepbench" simulate --scenario "$root/sim/scenarios/paper.json" --out "$out"
echo "== analyze (default: same-instant reading)"
"$bin/daemon/sweepbench" analyze --reference "$out/reference.csv" --response "$out/response.csv" \
  --reference-quantity rate --f-min 1 --f-max 180 --json "$out/analysis.json" --csv "$out/bode.csv"
echo "== analyze (the paper's method: each channel's own maximum, w0 = 5)"
"$bin/daemon/sweepbench" analyze --reference "$out/reference.csv" --response "$out/response.csv" \
  --reference-quantity rate --f-min 1 --f-max 180 --method paper --json "$out/analysis-paper.json"
echo "== against the exact truth"
"$bin/tests/accuracy_report" --scenario "$root/sim/scenarios/paper.json" \
  --result "$out/analysis.json" --paper-result "$out/analysis-paper.json"
echo
echo "report: $out/analysis.json, $out/bode.csv (truth: $out/truth.json)"
