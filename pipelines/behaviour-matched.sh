#!/usr/bin/env bash
# The reproduction on data that meets the paper's premise (issue 12): one behaviour policy in
# both domains. Target = the first 10% (1e5) of a medium dataset of the stock Hopper-v5; source
# A = hopper-mass recorded by the target's own medium policy (`collect --behaviour-from`),
# source B = hopper-mass recorded by a hopper-mass SAC run's checkpoint closest to the target's
# return (`--medium-return-from`); both labelled with their true dynamics gap to Hopper-v5.
# Then: the filter on both sources (judged against the labels), the gap sweep (behaviour-matched
# labelled sources over the big-head and foot-mass families, every scorer judged against the
# labels; pipelines/gap_sweep.py, then its state-matched counterfactual probe,
# pipelines/state_matched_probe.py) and the IQL grid (METHODS on source A and target-only on 100%
# of the target data, per seed one stack; the paper's igdf objective for igdf and its control),
# ending in `dynshift compare` and the grid's report (pipelines/grid_report.py: final and last-3
# scores, bootstrap intervals, orderings, source shares, curves).
#
# Every stage is skipped when its output exists and SAC and IQL resume inside, so the script can
# be killed and rerun (over several sittings on a WORK and MINARI_DATASETS_PATH that persist
# between them: the grid at its default budget is about 13 hours on 2 cores). Budgets are environment variables; docs/results.md was made with the defaults and
#   JOBS=2 RESULTS=docs/results/matched bash pipelines/behaviour-matched.sh
# (the grid's later sittings with JOBS=4: runs beyond the core count share the cores, so the
# seeds' stacks finish together instead of the last one training alone for hours). Where the
# grid stands meanwhile: `dynshift compare $WORK/runs/.stack-s0` names each run's step and last
# evaluation (logs/train-*.log print a line per evaluation and every ten minutes).
set -euo pipefail
SAC_STEPS=${SAC_STEPS:-150000}
# The target's medium: D4RL's rule (about 1/3 of the expert's return) applied to D4RL's Hopper
# expert reference (3234.3 / 3 = 1078), the checkpoint closest to it; a fraction of this short
# run's own final evaluation would move with its noise (2229 +- 943 at 90k steps).
TARGET_MEDIUM=${TARGET_MEDIUM:-"--medium-return 1078"}
SAC_SETTINGS=${SAC_SETTINGS:-"eval_episodes=10"}
SIZE=${SIZE:-1000000}
TARGET_TRANSITIONS=${TARGET_TRANSITIONS:-100000}
SWEEP_SIZE=${SWEEP_SIZE:-100000}
HEAD_LEVELS=${HEAD_LEVELS:-"0.0625 0.075 0.1 0.125 0.15"}  # torso radius, stock 0.05
FOOT_LEVELS=${FOOT_LEVELS:-"0.9 0.75 0.5 0.25"}             # foot mass multiplier
SWEEP_SEEDS=${SWEEP_SEEDS:-3}
SWEEP_SCORERS=${SWEEP_SCORERS:-"model-domain,model-delta,model,igdf,igdf-tau,dara,random,oracle"}
# The sweep's counterfactual probe: the target's own states re-stepped in a shifted env
# (pipelines/state_matched_probe.py), FAMILY:LEVEL:SHIFT each.
PROBE_LEVELS=${PROBE_LEVELS:-"foot-mass:0.5:mass:foot=0.5x head:0.075:geom-size:torso_geom=0.075"}
PROBE_SEEDS=${PROBE_SEEDS:-2}
IQL_STEPS=${IQL_STEPS:-300000}
IQL_EVAL_EVERY=${IQL_EVAL_EVERY:-10000}
SEEDS=${SEEDS:-"0 1 2"}
# igdf-shuffled: igdf's weights with a uniform choice of rows, the control for igdf's filter
METHODS=${METHODS:-"target-only mix balanced dara igdf igdf-shuffled oracle"}
STAGES=${STAGES:-"data filter sweep grid"}
JOBS=${JOBS:-1}
WORK=${WORK:-workdir/behaviour}
RESULTS=${RESULTS:-$WORK/results}
D=${DYNSHIFT:-dynshift}
PY=${PYTHON:-python}
here=$(cd "$(dirname "$0")" && pwd)
FULL=dynshift/hopper/medium-v0
TARGET=dynshift/hopper/medium-10pct-v0
SOURCE=dynshift/hopper-mass/medium-matched-v0
BAND=dynshift/hopper-mass/medium-band-v0
[ "$JOBS" -gt 1 ] && export OMP_NUM_THREADS=1
have() { $D info "$1" >/dev/null 2>&1; }
want() { [[ " $STAGES " == *" $1 "* ]]; }
throttle() { while [ "$(jobs -rp | wc -l)" -ge "$JOBS" ]; do wait -n; done; }
sac_args=(--sac-steps "$SAC_STEPS" --workdir "$WORK/sac")
for kv in $SAC_SETTINGS; do sac_args+=(--sac "$kv"); done
collect() {  # log name, then collect's arguments
  local log=$WORK/logs/$1.log
  $D collect "${sac_args[@]}" "${@:2}" >"$log" 2>&1 || { tail -n 5 "$log" >&2; return 1; }
}
mkdir -p "$WORK/logs" "$WORK/runs" "$RESULTS"

if want data; then
  # SAC in both domains side by side: the target's medium, and the hopper-mass run source B
  # picks its checkpoint from (a tiny expert dataset stands for "this run is done").
  have $FULL || { throttle; collect target --env hopper --quality medium --size "$SIZE" \
      $TARGET_MEDIUM --dataset-id $FULL & }
  have dynshift/hopper-mass/expert-v0 || { throttle; collect source-sac --env hopper-mass \
      --quality expert --size 10000 --dataset-id dynshift/hopper-mass/expert-v0 & }
  wait
  have $TARGET || $D subset $FULL --transitions "$TARGET_TRANSITIONS" --dataset-id $TARGET
  have $SOURCE || { throttle; collect source-matched --env hopper-mass --quality medium \
      --size "$SIZE" --behaviour-from $FULL --label-target hopper --dataset-id $SOURCE & }
  have $BAND || { throttle; collect source-band --env hopper-mass --quality medium \
      --size "$SIZE" --medium-return-from $FULL --label-target hopper --dataset-id $BAND & }
  wait
fi

if want filter; then
  # The paper's objective and the default on both sources, judged against the labels.
  for src in $SOURCE $BAND; do
    for scorer in igdf igdf-tau; do
      name=$(basename "$(dirname $src)")-$(basename $src | sed 's/-v0$//')-$scorer
      [ -d "$RESULTS/filter/$name" ] && continue
      $D filter --source $src --target $TARGET --xi 0.25 --scorer $scorer \
          --output "dynshift/curated/$name-v0" --report "$RESULTS/filter/$name" --force \
          >"$WORK/logs/filter-$name.log" 2>&1
    done
  done
fi

if want sweep; then
  levels=()
  for r in $HEAD_LEVELS; do
    id=dynshift-sweep/hopper-head-${r//./}/medium-v0
    levels+=(--level "head:$r:$id")
    have "$id" || { throttle; collect "sweep-head-$r" --env hopper \
        --shift "geom-size:torso_geom=$r" --quality medium --size "$SWEEP_SIZE" \
        --behaviour-from $FULL --label-target hopper --dataset-id "$id" & }
  done
  for m in $FOOT_LEVELS; do
    id=dynshift-sweep/hopper-foot-${m//./}/medium-v0
    levels+=(--level "foot-mass:$m:$id")
    have "$id" || { throttle; collect "sweep-foot-$m" --env hopper --shift "mass:foot=${m}x" \
        --quality medium --size "$SWEEP_SIZE" --behaviour-from $FULL --label-target hopper \
        --dataset-id "$id" & }
  done
  wait
  mkdir -p "$RESULTS/sweep"
  # in the background: the grid's first stack trains beside it (JOBS counts both)
  throttle
  probe=()
  for level in $PROBE_LEVELS; do probe+=(--level "$level"); done
  mkdir -p "$RESULTS/probe"
  { $PY "$here/gap_sweep.py" --target $TARGET "${levels[@]}" --seeds "$SWEEP_SEEDS" \
      --scorers "$SWEEP_SCORERS" --results "$RESULTS/sweep/sweep.json" \
      --table "$RESULTS/sweep/sweep.md" --plot "$RESULTS/sweep/sweep.png" \
      >"$WORK/logs/sweep.log" 2>&1 &&
    $PY "$here/state_matched_probe.py" --target $TARGET --full $FULL "${probe[@]}" \
      --size "$SWEEP_SIZE" --seeds "$PROBE_SEEDS" --scorers "$SWEEP_SCORERS" \
      --results "$RESULTS/probe/probe.json" --table "$RESULTS/probe/probe.md" \
      >"$WORK/logs/probe.log" 2>&1; } &
fi

if want grid; then
  # Per seed one stack of METHODS on source A (the paper's igdf objective for igdf and
  # igdf-shuffled), and target-only on 100% of the target data for the "X% of the 100%
  # performance" figure.
  train_stack() {  # seed, target, run folder parent, methods...
    local seed=$1 target=$2 parent=$3 args=() out
    for method in "${@:4}"; do args+=(--method "$method"); done
    [[ " ${*:4} " =~ " igdf"(-shuffled)?" " ]] && args+=(--scorer igdf)
    out=$parent/.stack-s$seed
    [ $# -eq 4 ] && out=$parent/$4-s$seed  # one run: --out is its folder
    $D train --target "$target" --source $SOURCE "${args[@]}" --seeds "$seed" \
        --steps "$IQL_STEPS" --eval-every "$IQL_EVAL_EVERY" --eval-episodes 10 \
        --out "$out" >"$WORK/logs/train-$(basename "$parent")-s$seed.log" 2>&1
    if [ $# -gt 4 ]; then
      for method in "${@:4}"; do mv "$out/$method-s$seed" "$parent/"; done
      rmdir "$out"
    fi
  }
  mkdir -p "$WORK/runs-full"
  for seed in $SEEDS; do
    todo=()
    for method in $METHODS; do
      [ -f "$WORK/runs/$method-s$seed/run.json" ] || todo+=("$method")
    done
    [ ${#todo[@]} -gt 0 ] && { throttle; train_stack "$seed" $TARGET "$WORK/runs" "${todo[@]}" & }
    [ -f "$WORK/runs-full/target-only-s$seed/run.json" ] ||
      { throttle; train_stack "$seed" $FULL "$WORK/runs-full" target-only & }
  done
  wait
  if want sweep; then
    [ -f "$RESULTS/sweep/sweep.png" ] || { echo "the sweep failed: $WORK/logs/sweep.log" >&2; exit 1; }
    [ -f "$RESULTS/probe/probe.md" ] || { echo "the probe failed: $WORK/logs/probe.log" >&2; exit 1; }
  fi
  for seed in $SEEDS; do
    for run in $(for m in $METHODS; do echo "runs/$m-s$seed"; done) "runs-full/target-only-s$seed"; do
      [ -f "$WORK/$run/run.json" ] || {
        echo "run $run did not finish: see the logs in $WORK/logs" >&2; exit 1; }
    done
  done
  $D compare "$WORK"/runs/*/ "$WORK"/runs-full/*/ --baseline mix | tee "$RESULTS/compare.md"
  # final and last-3 scores against both references, intervals, orderings, mean curves
  $PY "$here/grid_report.py" --runs "$WORK"/runs/*/ --full "$WORK"/runs-full/*/ \
      --out "$RESULTS/grid" >"$WORK/logs/grid-report.log"
  for run in "$WORK"/runs/*/ "$WORK"/runs-full/*/; do
    dest=$RESULTS/runs/$(basename "$(dirname "$run")")/$(basename "$run")
    mkdir -p "$dest" && cp "$run"/run.json "$run"/metrics.csv "$run"/curve.png "$dest/"
  done
fi
wait  # a background sweep when the grid stage was not asked for
