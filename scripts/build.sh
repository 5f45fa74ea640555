#!/usr/bin/env bash
# Configures and builds into build/ (or $BUILD_DIR), RelWithDebInfo; $TARGETS limits the build.
# Debug info is line tables only (-g1): enough for backtraces, sanitizer reports, perf and
# callgrind's per-line costs, and a third less compile time than full -g (measured on
# tests/sim/test_benchsim_fault.cpp: 15.6 s -> 10.5 s).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
build=${BUILD_DIR:-$root/build}
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O2 -g1 -DNDEBUG" "$@" >/dev/null
if [[ -n ${TARGETS:-} ]]; then
  # shellcheck disable=SC2086
  cmake --build "$build" -j"$(nproc)" --target $TARGETS
else
  cmake --build "$build" -j"$(nproc)"
fi
