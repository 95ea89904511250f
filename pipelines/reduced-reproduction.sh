#!/usr/bin/env bash
# The reduced reproduction of the paper's Hopper mass-shift, medium-quality task (issue 5):
# target = 10% (first 1e5 transitions) of a medium dataset of the stock Hopper, source = a
# medium dataset of hopper-mass; IQL with target-only, mix, dara and igdf over 3 seeds.
#
# Every stage is resumable or skipped when its output exists, so the script can be killed and
# rerun. Budgets are environment variables; docs/results.md was made with
#   JOBS=2 SAC_STEPS=150000 IQL_STEPS=50000 bash pipelines/reduced-reproduction.sh
# JOBS runs that many single-threaded processes side by side (SAC in both domains, then IQL
# runs); on a 2-core machine JOBS=2 nearly halves the wall time.
set -euo pipefail
SAC_STEPS=${SAC_STEPS:-150000}
SIZE=${SIZE:-1000000}
IQL_STEPS=${IQL_STEPS:-50000}
TARGET_TRANSITIONS=${TARGET_TRANSITIONS:-100000}  # the paper's 10%: the first 1e5
SEEDS=${SEEDS:-"0 1 2"}
METHODS=${METHODS:-"target-only mix dara igdf"}
JOBS=${JOBS:-1}
IQL_EVAL_EVERY=${IQL_EVAL_EVERY:-10000}
WORK=${WORK:-workdir/reproduction}
D=${DYNSHIFT:-dynshift}
TARGET=dynshift/hopper/medium-10pct-v0
SOURCE=dynshift/hopper-mass/medium-v0
CURATED=dynshift/hopper-mass/medium-igdf-v0  # written by the filter stage
[ "$JOBS" -gt 1 ] && export OMP_NUM_THREADS=1
have() { $D info "$1" >/dev/null 2>&1; }
throttle() { while [ "$(jobs -rp | wc -l)" -ge "$JOBS" ]; do wait -n; done; }
sac_args=()
for kv in ${SAC_SETTINGS:-}; do sac_args+=(--sac "$kv"); done  # e.g. "learning_starts=500"
collect_medium() {  # env, dataset id (extra args passed through)
  $D collect --env "$1" --quality medium --size "$SIZE" --sac-steps "$SAC_STEPS" \
      --workdir "$WORK/sac" --dataset-id "$2" "${sac_args[@]}" "${@:3}" \
      >"$WORK/collect-$1.log" 2>&1
}
mkdir -p "$WORK/runs"

# SAC in both domains. The source dataset's ref_max_score is the target's measured expert, so
# when the two run side by side and the source finishes first, it is recorded again (its SAC
# run is done by then; only the rollouts are repeated).
have dynshift/hopper/medium-v0 || { throttle; collect_medium hopper dynshift/hopper/medium-v0 & }
have "$SOURCE" || { throttle; collect_medium hopper-mass "$SOURCE" & }
wait
if $D info "$SOURCE" --json | grep -q '"ref_max_source": "D4RL constant'; then
  collect_medium hopper-mass "$SOURCE" --force
fi
have "$TARGET" || $D subset dynshift/hopper/medium-v0 \
    --transitions "$TARGET_TRANSITIONS" --dataset-id "$TARGET"

# The filter's report and curated dataset; igdf runs train their own scorer per seed, as in
# the paper's Algorithm 2, so the seed spread includes the scorer's.
# The paper's own objective (`--scorer igdf`), here and for the igdf runs: this is a reproduction.
[ -d "$WORK/scorer-igdf" ] || $D filter --source "$SOURCE" --target "$TARGET" --xi 0.25 --scorer igdf \
    --output "$CURATED" --save-model "$WORK/scorer-igdf" \
    --report "$WORK/filter-report" --force
# IQL: per seed, the methods still missing train as one stack (one process, batched networks;
# igdf-static reads another source, so it is a stack of its own). A killed stack resumes from
# its runs' last evaluation when the script is run again.
train_stack() {  # seed, source, methods...
  local seed=$1 source=$2 args=() out
  for method in "${@:3}"; do args+=(--method "$method"); done
  [[ " ${*:3} " == *" igdf "* ]] && args+=(--scorer igdf)
  out="$WORK/runs/stack-s$seed-$(basename "$source")"
  [ $# -eq 3 ] && out="$WORK/runs/$3-s$seed"  # one run: --out is its folder
  # target-only ignores --source but records it, so all methods share one task row
  $D train --target "$TARGET" --source "$source" "${args[@]}" --seeds "$seed" \
      --steps "$IQL_STEPS" --eval-every "$IQL_EVAL_EVERY" --eval-episodes 10 \
      --out "$out" >"$out.log" 2>&1
  if [ $# -gt 3 ]; then
    for method in "${@:3}"; do mv "$out/$method-s$seed" "$WORK/runs/"; done
    rmdir "$out"
  fi
}
for seed in $SEEDS; do
  plain=() static=()
  for method in $METHODS; do
    [ -f "$WORK/runs/$method-s$seed/run.json" ] && continue
    if [ "$method" = igdf-static ]; then static+=("$method"); else plain+=("$method"); fi
  done
  [ ${#plain[@]} -gt 0 ] && { throttle; train_stack "$seed" "$SOURCE" "${plain[@]}" & }
  [ ${#static[@]} -gt 0 ] && { throttle; train_stack "$seed" "$CURATED" "${static[@]}" & }
done
wait
for seed in $SEEDS; do
  for method in $METHODS; do
    [ -f "$WORK/runs/$method-s$seed/run.json" ] || {
      echo "run $method-s$seed did not finish: see the logs in $WORK/runs" >&2; exit 1; }
  done
done
$D compare "$WORK"/runs/*/ --baseline mix | tee "$WORK/results.md"
