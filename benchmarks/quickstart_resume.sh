#!/usr/bin/env bash
# The quickstart recipe three ways, then its outputs compared (benchmarks/quickstart_same.py):
# a = uninterrupted (timed), b = the runner and its steps SIGKILLed after KILL_AFTER seconds and
# run again, c = the same on a local Ray instance (--executor ray). Each run lives in its own
# folder under WORK (the recipe's workdir is relative to where it runs).
#   bash benchmarks/quickstart_resume.sh   # about 12 minutes on 2 cores
set -u
repo=$(cd "$(dirname "$0")/.." && pwd)
Q=$repo/pipelines/quickstart.yaml
D=${DYNSHIFT:-dynshift}
W=$(mkdir -p "${WORK:-bench-work/quick}" && cd "${WORK:-bench-work/quick}" && pwd)
KILL_AFTER=${KILL_AFTER:-100}
rm -rf "$W/a" "$W/b" "$W/c" && mkdir -p "$W/a" "$W/b" "$W/c"
(cd "$W/a" && { time $D pipeline run "$Q" --max-parallel 2 >"$W/a.log" 2>&1; } 2>"$W/a.time")
killed_then_rerun() {  # folder, extra arguments
  (cd "$1" && exec setsid $D pipeline run "$Q" --max-parallel 2 "${@:2}" >"$1.log1" 2>&1) &
  local runner=$!
  sleep "$KILL_AFTER"
  kill -9 -- "-$runner" 2>/dev/null  # the runner's process group: it and its steps
  pkill -9 -f "dynshift.cli.*$1/" 2>/dev/null  # steps that Ray started outside the group
  [ "$#" -gt 1 ] && ray stop --force >/dev/null 2>&1
  sleep 2
  (cd "$1" && $D pipeline status "$Q" >"$1.status-after-kill" 2>&1)
  (cd "$1" && { time $D pipeline run "$Q" --max-parallel 2 "${@:2}" >"$1.log2" 2>&1; } 2>"$1.time")
}
killed_then_rerun "$W/b"
killed_then_rerun "$W/c" --executor ray
python "$repo/benchmarks/quickstart_same.py" "$W" a b c
