#!/usr/bin/env bash
# Runs docs/daemon.md's "Try it on the simulated bench" block exactly as the page writes it (the
# block is extracted from the page, so the page cannot drift from what runs), then the operator
# commands the docs show against the same bench: status, list, report, reset (nothing to reset),
# and, with the daemon stopped, table-check. Exit 0 when every command did what the docs say.
#   scripts/docs_try_it.sh [BUILD_DIR]        (default: build)
# ctest runs it as `docs_try_it` (tests/CMakeLists.txt).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
build=$(cd "${1:-$root/build}" && pwd)
export PATH="$build/sim:$build/daemon:$PATH"
cd "$root"

block=$(mktemp)
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
  rm -f "$block"
}
trap cleanup EXIT

# The indented lines right after the heading, up to the first line that is not indented.
awk '/^## Try it on the simulated bench/ {on = 1; next}
     on && /^    / {print substr($0, 5); seen = 1; next}
     on && seen && !/^    / {exit}' docs/daemon.md >"$block"
[[ -s $block ]] || { echo "docs_try_it: no Try it block in docs/daemon.md" >&2; exit 1; }
echo "docs_try_it: running docs/daemon.md's block:"; sed 's/^/  | /' "$block"

# The block backgrounds benchsim and sweepbenchd; run it in this shell to know their pids.
set +e
# shellcheck disable=SC1090
source "$block" >/tmp/docs_try_it.run.out 2>/tmp/docs_try_it.run.err
verdict=$?
set -e
mapfile -t pids < <(jobs -p)
cat /tmp/docs_try_it.run.out
[[ $verdict -eq 0 ]] || { echo "docs_try_it: run --wait exited $verdict" >&2; cat /tmp/docs_try_it.run.err >&2; exit 1; }

sock=/tmp/sb.sock
sweepbench status --socket "$sock"
run_id=$(sweepbench list --json --socket "$sock" | python3 -c 'import json,sys; print(json.load(sys.stdin)["runs"][-1]["run_id"])')
sweepbench report "$run_id" --socket "$sock" >/dev/null
sweepbench reset --socket "$sock" | tee /tmp/docs_try_it.reset.out
grep -q "nothing to reset" /tmp/docs_try_it.reset.out

# table-check refuses while the daemon owns the bench, then runs with it stopped.
if sweepbench table-check --bench config/benches/sim-serial.json >/dev/null 2>&1; then
  echo "docs_try_it: table-check ran while the daemon owned the bench" >&2; exit 1
fi
daemon_pid=${pids[1]}
kill -TERM "$daemon_pid"; wait "$daemon_pid" || true
sweepbench table-check --bench config/benches/sim-serial.json
echo "docs_try_it: every command ran as documented"
