#!/usr/bin/env bash
# The reduced reproduction of the paper's Hopper mass-shift, medium-quality task (issue 5):
# target = 10% (first 1e5 transitions) of a medium dataset of the stock Hopper, source = a
# medium dataset of hopper-mass; IQL with target-only, mix, dara and igdf over 3 seeds.
#
# Every stage is resumable or skipped when its output exists, so the script can be killed and
# rerun. Budgets are environment variables; the defaults fit a few hours on 2 CPU cores:
#   SAC_STEPS=150000 SIZE=1000000 IQL_STEPS=100000 SEEDS="0 1 2" bash pipelines/reduced-reproduction.sh
set -euo pipefail
SAC_STEPS=${SAC_STEPS:-150000}
SIZE=${SIZE:-1000000}
IQL_STEPS=${IQL_STEPS:-100000}
TARGET_TRANSITIONS=${TARGET_TRANSITIONS:-100000}  # the paper's 10%: the first 1e5
SEEDS=${SEEDS:-"0 1 2"}
WORK=${WORK:-workdir/reproduction}
D=${DYNSHIFT:-dynshift}
have() { $D info "$1" >/dev/null 2>&1; }

# SAC in the target env first, so the source dataset's ref_max_score is a measured target expert.
have dynshift/hopper/medium-v0 || $D collect --env hopper --quality medium --size "$SIZE" \
    --sac-steps "$SAC_STEPS" --workdir "$WORK/sac" --dataset-id dynshift/hopper/medium-v0
have dynshift/hopper/medium-10pct-v0 || $D subset dynshift/hopper/medium-v0 \
    --transitions "$TARGET_TRANSITIONS" --dataset-id dynshift/hopper/medium-10pct-v0
have dynshift/hopper-mass/medium-v0 || $D collect --env hopper-mass --quality medium \
    --size "$SIZE" --sac-steps "$SAC_STEPS" --workdir "$WORK/sac" \
    --dataset-id dynshift/hopper-mass/medium-v0

TARGET=dynshift/hopper/medium-10pct-v0
SOURCE=dynshift/hopper-mass/medium-v0
[ -d "$WORK/scorer-igdf" ] || $D filter --source "$SOURCE" --target "$TARGET" --xi 0.25 \
    --output dynshift/hopper-mass/medium-igdf-v0 --save-model "$WORK/scorer-igdf" \
    --report "$WORK/filter-report" --force
for seed in $SEEDS; do
  for method in target-only mix dara igdf; do
    out="$WORK/runs/$method-s$seed"
    [ -f "$out/run.json" ] && continue
    extra=()
    [ "$method" = igdf ] && extra+=(--scorer-model "$WORK/scorer-igdf")
    # target-only ignores --source but records it, so all methods share one task row
    $D train --target "$TARGET" --source "$SOURCE" --method "$method" "${extra[@]}" \
        --steps "$IQL_STEPS" \
        --seed "$seed" --eval-every 10000 --eval-episodes 10 --out "$out"
  done
done
$D compare "$WORK"/runs/* --baseline mix | tee "$WORK/results.md"
