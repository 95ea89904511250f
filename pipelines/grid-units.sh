#!/usr/bin/env bash
# The reproduction grid in units (`dynshift unit`): per seed, its own data drawn from the
# Hopper medium policy (POLICY, pinned below), every method of the grid as one stack on 10% of
# the target and the behaviour-matched source, then target-only on 100%, all to BUDGET IQL
# steps of a HORIZON-step schedule. Each finished unit lands its small outputs in RESULTS and is
# committed (COMMIT=1), then what each landed stack drew from the labelled source is measured
# (grid_labels.py) and the report and docs/results.md's table are rebuilt from whatever has
# landed. A unit killed midway lands nothing; the same command resumes it, and with the
# work folder kept, BUDGET=300000 continues every seed from its 150000-step checkpoints.
#
# A unit has two parts that land on their own (PART=stack: every method on the 10% target and
# the source; PART=full: target-only on 100%); the tables hold the units with both landed.
#
#   bash pipelines/grid-units.sh                 # seeds 0 1 2 at 150000 steps
#   SEEDS=1 bash pipelines/grid-units.sh         # one unit
#   SEEDS=1 PART=stack bash pipelines/grid-units.sh   # one unit's stack part
set -euo pipefail
SEEDS=${SEEDS:-"0 1 2"}
BUDGET=${BUDGET:-150000}
# docs/results/grid: the units of IQL before v2; grid-v2: the learner before its update-order fix
# (docs/offline.md), on the Hopper medium shipped before the experts issue; grid-v3: the fixed
# learner on the medium of the experts issue's 1e6-step SAC run
RESULTS=${RESULTS:-docs/results/grid-v3}
WORK=${WORK:-workdir/grid}
COMMIT=${COMMIT:-1}
PART=${PART:-all}
# the policy that records every unit's data, pinned by its bytes (a unit recorded by another
# policy is refused): grid v2's was docs/results/policies/hopper-medium-b2ec29bb.safetensors
POLICY=${POLICY:-docs/results/policies/hopper-medium-59d04d83.safetensors}
UNIT_ARGS=${UNIT_ARGS:-}  # e.g. "--size 2000 --horizon 400 --eval-every 100" for a smoke run
D=${DYNSHIFT:-dynshift}
PY=${PYTHON:-python}
here=$(cd "$(dirname "$0")" && pwd)
commit=()
[ "$COMMIT" = 1 ] && commit=(--commit)
for seed in $SEEDS; do
  # shellcheck disable=SC2086
  $D unit --seed "$seed" --budget "$BUDGET" --part "$PART" --work "$WORK" --results "$RESULTS" \
      --policy-file "$POLICY" $UNIT_ARGS "${commit[@]}"
done
# what each landed stack drew from the labelled source, with the scorers its runs trained
$PY "$here/grid_labels.py" --units "$RESULTS" --budget "$BUDGET" --work "$WORK"
$PY "$here/grid_report.py" --units "$RESULTS" --budget "$BUDGET" --out "$RESULTS/report-b$BUDGET" \
  || echo "no unit has landed whole at $BUDGET steps: no report yet"
# docs/results.md's table follows the units it has a block for (grid_report.py's BLOCK)
if grep -qF "<!-- grid units: $RESULTS -->" docs/results.md; then
  $PY "$here/grid_report.py" --units "$RESULTS" --update docs/results.md
  if [ "$COMMIT" = 1 ]; then
    report=()
    [ -d "$RESULTS/report-b$BUDGET" ] && report=("$RESULTS/report-b$BUDGET")
    shopt -s nullglob
    labels=("$RESULTS"/s*/"b$BUDGET"/labels.json)
    git add "${report[@]}" "${labels[@]}" docs/results.md
    git commit -m "Grid report at $BUDGET steps from the units landed" -- \
        "${report[@]}" "${labels[@]}" docs/results.md || true  # nothing new: nothing to commit
  fi
fi
