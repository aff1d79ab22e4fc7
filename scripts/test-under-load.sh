#!/usr/bin/env bash
# Runs the README's test command with a CPU hog beside it: one busy process per core, at normal
# priority, for the whole run. Tests must not depend on a quiet machine; timing that truly depends
# on load belongs in the benchmarks (npm run bench), not here.
#   bash scripts/test-under-load.sh [runs]     (default 1; 2 = the test command twice in a row)
set -euo pipefail
cd "$(dirname "$0")/.."
runs="${1:-1}"
hogs=()
stop_hogs() { [ ${#hogs[@]} -eq 0 ] || kill "${hogs[@]}" 2>/dev/null || true; }
trap stop_hogs EXIT
for _ in $(seq "$(nproc)"); do
  node -e 'for (;;) {}' &
  hogs+=("$!")
done
echo "test-under-load: ${#hogs[@]} busy processes beside the test command, ${runs} run(s)"
for i in $(seq "$runs"); do
  echo "test-under-load: run $i of $runs"
  npm test
done
