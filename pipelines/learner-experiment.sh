#!/usr/bin/env bash
# The collapse experiment (docs/offline.md, "Why IQL fell"): dynshift's IQL under its default
# learner settings (the original's) and two others, behaviour cloning, and d3rlpy 2.8.1's IQL
# with and without its reward scaler, all on the same rows (the grid's 100% target of seed 0: 1e6 rows of the shipped Hopper medium
# policy), to BUDGET steps of a HORIZON-step schedule, then the report. Every part lands in
# RESULTS and is skipped when it has landed, so the same command again does what is left;
# PARTS picks parts, so two can run side by side (one core each, OMP_NUM_THREADS=1).
#
#   D3PY=/path/to/d3rlpy-venv/bin/python bash pipelines/learner-experiment.sh
#   PARTS="original bc" D3PY=... bash pipelines/learner-experiment.sh   # some parts only
#
# `decayed` (not in the default PARTS) is the default learner with its schedule as long as its
# budget, so the actor's learning rate has decayed to 0 by the last evaluation, as the
# original's 1e6-step runs end. DATA_SEED picks whose rows: the grid's 100% target of that
# seed (seed 2's default run fell to the behaviour's level there by 1.5e5), e.g.
#   DATA_SEED=2 SEEDS=0,1,2 PARTS="decayed default" D3PY=... bash pipelines/learner-experiment.sh
# (landed in docs/results/learner-s2, trained in workdir/learner-s2). POLICY picks which
# policy's rows; the experts issue's Hopper medium:
#   POLICY=docs/results/policies/hopper-medium-59d04d83.safetensors SEEDS=0,1,2 \
#     RESULTS=docs/results/learner-v3 WORK=workdir/learner-v3 D3PY=... bash pipelines/learner-experiment.sh
set -euo pipefail
PYTHON=${PYTHON:-python}
D3PY=${D3PY:?set D3PY to the python of a venv with d3rlpy==2.8.1 and dynshift (see the script)}
SIZE=${SIZE:-1000000}
DATA_SEED=${DATA_SEED:-0}  # whose 100% target: the grid unit of this seed
SEEDS=${SEEDS:-0,1}
BUDGET=${BUDGET:-150000}
HORIZON=${HORIZON:-300000}
EVAL_EVERY=${EVAL_EVERY:-10000}
EVAL_EPISODES=${EVAL_EPISODES:-10}
rows=""; [ "$DATA_SEED" = 0 ] || rows="-s$DATA_SEED"  # another seed's rows: folders of their own
WORK=${WORK:-workdir/learner$rows}
RESULTS=${RESULTS:-docs/results/learner$rows}
PARTS=${PARTS:-default bc standardised as-before d3rlpy-returns d3rlpy-none}
POLICY=${POLICY:-docs/results/policies/hopper-medium-b2ec29bb.safetensors}  # the grid's
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}

DATASET=$("$PYTHON" - "$SIZE" "$POLICY" "$DATA_SEED" <<'EOF'
import sys
from dynshift.offline.units import UnitConfig, draw_data
cfg = UnitConfig(seed=int(sys.argv[3]), size=int(sys.argv[1]), policy_file=sys.argv[2])
drawn = draw_data(cfg, ("target_full",), lambda m: None)
print(drawn["target_full"]["id"])
EOF
)
schedule=(--budget "$BUDGET" --horizon "$HORIZON" --eval-every "$EVAL_EVERY"
  --eval-episodes "$EVAL_EPISODES")

landed() {  # every seed of a part's runs has landed
  for seed in ${SEEDS//,/ }; do [ -f "$RESULTS/$1/$2-s$seed/run.json" ] || return 1; done
}

dynshift_part() {  # VARIANT METHOD [--iql key=value ...]
  local variant=$1 method=$2
  shift 2
  landed "$variant" "$method" && return
  "$PYTHON" pipelines/learner_experiment.py --dataset "$DATASET" --variant "$variant" \
    --methods "$method" --seeds "$SEEDS" "${schedule[@]}" --work "$WORK" --results "$RESULTS" "$@"
}

d3rlpy_part() {  # SCALER
  local variant=d3rlpy-$1
  for seed in ${SEEDS//,/ }; do
    [ -f "$RESULTS/$variant/iql-s$seed/run.json" ] && continue
    rm -rf "$RESULTS/$variant/.iql-s$seed.partial"
    "$D3PY" pipelines/learner_d3rlpy.py --dataset "$DATASET" --seed "$seed" \
      --steps "$BUDGET" --horizon "$HORIZON" --eval-every "$EVAL_EVERY" \
      --eval-episodes "$EVAL_EPISODES" --reward-scaler "$1" --out "$RESULTS/$variant/iql-s$seed"
  done
}

for part in $PARTS; do
  echo "== $part"
  case $part in
    default) dynshift_part default target-only ;;  # the original's settings
    bc) dynshift_part default bc ;;
    decayed) dynshift_part decayed target-only --horizon "$BUDGET" ;;  # lr at 0 at the end
    standardised) dynshift_part standardised target-only --iql normalise_states=true ;;
    as-before) dynshift_part as-before target-only --iql reward_scaling=none \
      --iql log_std_min=-20 --iql normalise_states=true ;;
    d3rlpy-returns) d3rlpy_part returns ;;
    d3rlpy-none) d3rlpy_part none ;;
    *) echo "unknown part $part; valid: default bc decayed standardised as-before" \
      "d3rlpy-returns d3rlpy-none" >&2; exit 2 ;;
  esac
done
# beside the rows' own runs: on seed 0's rows of grid v2's policy the old grid's runs, on
# another seed's rows that seed's grid unit (its own draw) of the grid that policy records
case "$DATA_SEED:$(basename "$POLICY")" in
  0:hopper-medium-b2ec29bb.safetensors) also=() ;;  # the report's default: the old grid
  *:hopper-medium-b2ec29bb.safetensors)
    also=(--also "default (grid v2 unit)=docs/results/grid-v2/s$DATA_SEED/b150000/target-only-100pct") ;;
  *) also=(--also "default (grid v3 unit)=docs/results/grid-v3/s$DATA_SEED/b150000/target-only-100pct") ;;
esac
"$PYTHON" pipelines/learner_report.py --results "$RESULTS" --policy "$POLICY" "${also[@]}"
