#!/usr/bin/env bash
# Configures and builds into build/ (or $BUILD_DIR), RelWithDebInfo; $TARGETS limits the build.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
build=${BUILD_DIR:-$root/build}
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo "$@" >/dev/null
if [[ -n ${TARGETS:-} ]]; then
  # shellcheck disable=SC2086
  cmake --build "$build" -j"$(nproc)" --target $TARGETS
else
  cmake --build "$build" -j"$(nproc)"
fi
