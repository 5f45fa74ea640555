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
# A test that fails is run once more (timers jitter by milliseconds on these VMs; a failure
# that repeats is real). Both runs are in the log.
(cd "$root/build" && ctest --output-on-failure -j"$(nproc)" --timeout 600 --repeat until-pass:2)

[[ ${SKIP_SANITIZERS:-0} == 1 ]] && exit 0

# The drivers' codecs (frames, CAN, register maps, IIO scans, stream CSV) run under ASan + UBSan
# in the fuzzing stage below, and the drivers themselves under TSan: test_drivers is not built a
# third time here (its build and its live tests were about a third of this stage on the
# 2-core machine).
# -O1, as the sanitizers' own documentation advises: it compiles a third faster than -O2 (the
# sanitizer builds are the largest share of this script's time) and keeps the reports exact.
sanitizer_flags="-O1 -g1 -DNDEBUG"

echo "== AddressSanitizer + UBSan: config and request parsers, reports, dsp (build-asan/)"
TARGETS="test_dsp test_daemon benchsim" BUILD_DIR=$root/build-asan \
  "$root/scripts/build.sh" -DSWEEPBENCH_SANITIZE=address,undefined -DSWEEPBENCH_BENCHMARKS=OFF \
  -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="$sanitizer_flags"
for t in test_dsp test_daemon; do
  "$root/build-asan/tests/$t" --gtest_brief=1
done

echo "== ThreadSanitizer: rings, drivers, the run state machine with real threads (build-tsan/)"
TARGETS="test_drivers test_run benchsim" BUILD_DIR=$root/build-tsan \
  "$root/scripts/build.sh" -DSWEEPBENCH_SANITIZE=thread -DSWEEPBENCH_BENCHMARKS=OFF \
  -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="$sanitizer_flags"
TSAN_OPTIONS="halt_on_error=1 second_deadlock_stack=1" "$root/build-tsan/tests/test_drivers" \
  --gtest_brief=1 --gtest_filter='SpscRing*:Imu*:Iio*:TableDriver*:TableRtu*:SimGpio*:EstopGuard*'
# The run thread, the live worker's rings, the devices' threads and the control API together
# (over in-process twins, tests/run/).
TSAN_OPTIONS="halt_on_error=1 second_deadlock_stack=1" "$root/build-tsan/tests/test_run" --gtest_brief=1

echo "== real SocketCAN: the CAN driver on vcan0 in a VM (Debian's kernel under qemu, scripts/vm-test.sh)"
vm_rc=0
"$root/scripts/vm-test.sh" || vm_rc=$?
if [[ $vm_rc == 77 ]]; then
  echo "vm-test: skipped (qemu or the kernel package is not available here)"
elif [[ $vm_rc != 0 ]]; then
  exit "$vm_rc"
fi

echo "== fuzzing smoke run (10 s per decoder)"
"$root/scripts/fuzz.sh" "${FUZZ_SECONDS:-10}"
