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
# With PROCS=2 each part's runs train in two processes of one thread, one per core (`--run`),
# and one more call lands the part when both are done: on a 2-core machine the stack's eight
# runs then take about 2 hours instead of 3.6 (docs/offline.md, "Training in pieces").
#
#   bash pipelines/grid-units.sh                 # seeds 0 1 2 at 150000 steps
#   SEEDS=1 bash pipelines/grid-units.sh         # one unit
#   SEEDS=1 PART=stack bash pipelines/grid-units.sh   # one unit's stack part
#   SEEDS=1 PROCS=2 bash pipelines/grid-units.sh      # one unit, each part on both cores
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
PROCS=${PROCS:-1}  # processes a part's runs are split among, one thread each
# the policy that records every unit's data, pinned by its bytes (a unit recorded by another
# policy is refused): grid v2's was docs/results/policies/hopper-medium-b2ec29bb.safetensors
POLICY=${POLICY:-docs/results/policies/hopper-medium-59d04d83.safetensors}
UNIT_ARGS=${UNIT_ARGS:-}  # e.g. "--size 2000 --horizon 400 --eval-every 100" for a smoke run
D=${DYNSHIFT:-dynshift}
PY=${PYTHON:-python}
here=$(cd "$(dirname "$0")" && pwd)
commit=()
[ "$COMMIT" = 1 ] && commit=(--commit)
unit() {  # SEED PART ARGS...: one call of `dynshift unit` with this recipe's settings
  local seed=$1 part=$2
  shift 2
  # shellcheck disable=SC2086
  $D unit --seed "$seed" --budget "$BUDGET" --part "$part" --work "$WORK" --results "$RESULTS" \
      --policy-file "$POLICY" $UNIT_ARGS "$@"
}
apart() {  # SEED PART: the part's runs dealt out to PROCS processes, trained side by side
  local seed=$1 part=$2 runs pids=() p i
  mapfile -t runs < <($PY -c "from dynshift.offline.units import UnitConfig
print('\n'.join(UnitConfig(seed=$seed).run_names('$part')))")
  for ((p = 0; p < PROCS && p < ${#runs[@]}; p++)); do
    local picked=()
    for ((i = p; i < ${#runs[@]}; i += PROCS)); do picked+=(--run "${runs[i]}"); done
    OMP_NUM_THREADS=1 D="$D --threads 1" unit "$seed" "$part" "${picked[@]}" &
    pids+=($!)
  done
  for p in "${pids[@]}"; do wait "$p"; done
}
parts=("$PART")
[ "$PROCS" -gt 1 ] && [ "$PART" = all ] && parts=(stack full)  # `all` is these, in turn
for seed in $SEEDS; do
  for part in "${parts[@]}"; do
    [ "$PROCS" -gt 1 ] && apart "$seed" "$part"
    unit "$seed" "$part" "${commit[@]}"  # lands the part (trains whatever is not there yet)
  done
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
