#!/usr/bin/env bash
# Results on CPU (issue 4): train IIL and its two ablations one after another, each pinned to one
# core at low priority, into $RUNS/$SET_<name>-seed<S> (default /work/runs). With the env's fused
# kernel the three cpu_*.yaml runs of a seed take about 4 min together on one core of the shared
# 2-core box; SET=cpu_long picks the cpu_long_*.yaml configs (20x the budget, ~25 min a run).
# SET=cpu_grasp: the same on the graspable design (arm_graspable.yaml). NAMES picks the configs.
# Usage: [SET=cpu_long] [CORE=0] [NAMES="iil rsac"] experiments/scripts/train_cpu.sh [SEED ...]
# Run it in the background: nohup experiments/scripts/train_cpu.sh 0 > train_cpu.log 2>&1 &
set -euo pipefail
cd "$(dirname "$0")/../.."
RUNS=${RUNS:-/work/runs}
PY=${PY:-python}
CORE=${CORE:-1}
SET=${SET:-cpu}
mkdir -p "$RUNS"
for seed in "${@:-0}"; do
  for name in ${NAMES:-iil rsac mlp_sac}; do
    out="$RUNS/${SET}_${name}-seed${seed}"
    resume=()
    [ -d "$out" ] && resume=(--resume)
    # a finished exploration stage is not re-entered (that would only re-run its evaluation)
    [ -f "$out/exploration/complete.json" ] && resume+=(--stage iil)
    echo "$(date -u +%FT%TZ) start $name seed $seed -> $out"
    nice -n 10 taskset -c "$CORE" "$PY" -m jaxiil.cli train \
      --config "experiments/configs/${SET}_${name}.yaml" --seed "$seed" --out "$out" \
      --no-progress "${resume[@]}"
    echo "$(date -u +%FT%TZ) done $name seed $seed"
  done
done
