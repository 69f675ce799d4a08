#!/usr/bin/env bash
# The whole suite as `make test` runs it (ruff, then pytest; nothing is installed) while
# two CPU-burning processes run beside it. The exit status is the suite's. The burners are
# killed at the end whatever happens (and stop by themselves if this script is killed).
#
#   tests/under_load.sh [pytest arguments]      VENV=/path/to/venv BURNERS=2 by default
set -u
cd "$(dirname "$0")/.."
VENV="${VENV:-.venv}"
BURNERS="${BURNERS:-2}"
BIN="$VENV/bin"
if [ ! -x "$BIN/python" ] || [ ! -x "$BIN/ruff" ]; then
  echo "under_load: no $BIN/python or $BIN/ruff: run 'make test' once (or set VENV=)" >&2
  exit 2
fi

pids=()
cleanup() {
  for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null; done
  wait "${pids[@]}" 2>/dev/null
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

# Each burner spins until its parent (this script) is gone.
burn='import os
parent = os.getppid()
while os.getppid() == parent:
    for _ in range(1_000_000):
        pass'
for _ in $(seq "$BURNERS"); do
  "$BIN/python" -c "$burn" &
  pids+=("$!")
done
echo "under_load: $BURNERS CPU burners (pids ${pids[*]}) beside the suite" >&2

"$BIN/ruff" check . && "$BIN/python" -m pytest -q "$@"
status=$?
echo "under_load: the suite exited with status $status" >&2
exit "$status"
