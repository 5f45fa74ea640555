#!/usr/bin/env bash
# The whole test suite: installs what is missing, builds, runs every test (unit, accuracy, e2e
# against benchsim), then the sanitizer jobs: the parsers and codecs under AddressSanitizer +
# UBSan, the rings and drivers under ThreadSanitizer, and a short fuzzing smoke run.
#   scripts/test.sh            everything
#   SKIP_SANITIZERS=1 scripts/test.sh   the main build's tests only
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
"$root/scripts/deps.sh"
"$root/scripts/build.sh"
echo "== tests (build/)"
(cd "$root/build" && ctest --output-on-failure -j"$(nproc)" --timeout 600)

[[ ${SKIP_SANITIZERS:-0} == 1 ]] && exit 0

echo "== AddressSanitizer + UBSan: parsers, codecs, dsp (build-asan/)"
BUILD_DIR=$root/build-asan "$root/scripts/build.sh" -DSWEEPBENCH_SANITIZE=address,undefined \
  -DSWEEPBENCH_BENCHMARKS=OFF
(cd "$root/build-asan" && ctest --output-on-failure -j"$(nproc)" --timeout 900 -L unit)

echo "== ThreadSanitizer: rings and drivers with real threads (build-tsan/)"
BUILD_DIR=$root/build-tsan "$root/scripts/build.sh" -DSWEEPBENCH_SANITIZE=thread \
  -DSWEEPBENCH_BENCHMARKS=OFF
(cd "$root/build-tsan" && TSAN_OPTIONS="halt_on_error=1 second_deadlock_stack=1" \
  ctest --output-on-failure -j"$(nproc)" --timeout 900 -R 'SpscRing|Driver|Imu|Iio|Table|Gpio')

echo "== fuzzing smoke run (10 s per decoder)"
"$root/scripts/fuzz.sh" "${FUZZ_SECONDS:-10}"
