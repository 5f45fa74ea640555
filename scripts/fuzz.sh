#!/usr/bin/env bash
# Builds the libFuzzer targets (tests/fuzz/*.cpp) with clang and runs each for N seconds.
#
#   scripts/fuzz.sh [SECONDS] [TARGET...]      default: 60 s, every target
#
# The drivers library is built with -fsanitize=fuzzer-no-link,address,undefined too, so the
# fuzzers are guided by coverage of the codecs themselves, not only of the harness. Seeds come
# from tests/fuzz/corpus/<target>/ (read-only); new inputs go to <build>/fuzz-corpus/<target>/
# and crash/timeout inputs to <build>/fuzz-artifacts/<target>/. Exits 1 if any target found a
# crash, leak or timeout. FUZZ_BUILD_DIR overrides the build directory (default build-fuzz).
set -euo pipefail

root=$(cd "$(dirname "$0")/.." && pwd)
seconds=${1:-60}
[[ $# -gt 0 ]] && shift
build=${FUZZ_BUILD_DIR:-$root/build-fuzz}

targets=("$@")
if [[ ${#targets[@]} -eq 0 ]]; then
  for src in "$root"/tests/fuzz/*.cpp; do targets+=("$(basename "$src" .cpp)"); done
fi

CC=clang CXX=clang++ cmake -S "$root" -B "$build" -DSWEEPBENCH_FUZZ=ON -DBUILD_TESTING=ON \
  -DSWEEPBENCH_BENCHMARKS=OFF -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O2 -g1 -DNDEBUG" \
  "-DCMAKE_CXX_FLAGS=-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined" \
  >/dev/null
cmake --build "$build" -j"$(nproc)" --target "${targets[@]}"

failed=()
for t in "${targets[@]}"; do
  work="$build/fuzz-corpus/$t"
  artifacts="$build/fuzz-artifacts/$t"
  seeds="$root/tests/fuzz/corpus/$t"
  mkdir -p "$work" "$artifacts"
  corpora=("$work")
  [[ -d $seeds ]] && corpora+=("$seeds")
  log="$build/fuzz-$t.log"
  echo "== $t: ${seconds}s (log $log)"
  if "$build/tests/$t" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 \
      -print_final_stats=1 -artifact_prefix="$artifacts/" "${corpora[@]}" >"$log" 2>&1; then
    grep -E '^stat::number_of_executed_units|^#[0-9]+.*DONE' "$log" | tail -2 || true
  else
    echo "!! $t FAILED; inputs in $artifacts/, see $log"
    grep -E 'ERROR|SUMMARY|deadly signal' "$log" | head -5 || true
    failed+=("$t")
  fi
done

if [[ ${#failed[@]} -gt 0 ]]; then
  echo "fuzz: failures in: ${failed[*]}"
  exit 1
fi
echo "fuzz: ${#targets[@]} target(s) clean for ${seconds}s each"
