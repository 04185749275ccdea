#!/usr/bin/env bash
# Results on CPU (issue 4 / issue 5): evaluate and analyse the runs of train_cpu.sh into one
# folder ($RUNS/$SET_results-seed<S>): success / encounter / wrap maps of the IIP on the training
# cylinder, the other objects, sizes and masses; coverage of IIP vs the recurrent (RNN) and MLP
# ablations vs the raster scan, also over training; the interaction analyses of the IIP.
# Each record set is saved under the folder's records/ and reused by the next command.
# Usage: [SET=cpu_long] experiments/scripts/eval_cpu.sh [SEED]  (SET as in train_cpu.sh)
#   GRID="6 6" SEEDS=2 OTHER_SEEDS=1: placements (the docs/results.md numbers used these);
#   COMPARE_CKPTS=all: the ablations' checkpoints over training.
set -euo pipefail
cd "$(dirname "$0")/../.."
RUNS=${RUNS:-/work/runs}
JAXIIL=${JAXIIL:-jaxiil}
CORE=${CORE:-1}
SET=${SET:-cpu}
seed=${1:-0}
GRID=${GRID:-"6 6"}
SEEDS=${SEEDS:-2}
OTHER_SEEDS=${OTHER_SEEDS:-1}
COMPARE_CKPTS=${COMPARE_CKPTS:-all}
out="$RUNS/${SET}_results-seed${seed}"
run() { nice -n 10 taskset -c "$CORE" "$JAXIIL" "$@"; }
# shellcheck disable=SC2086
run eval --run "$RUNS/${SET}_iil-seed${seed}" \
  --compare "RNN=$RUNS/${SET}_rsac-seed${seed}" --compare "MLP=$RUNS/${SET}_mlp_sac-seed${seed}" \
  --grid $GRID --seeds "$SEEDS" --other-seeds "$OTHER_SEEDS" --checkpoints all \
  --compare-checkpoints "$COMPARE_CKPTS" --out "$out" ${EVAL_ARGS:-}
# shellcheck disable=SC2086
run analyze --run "$RUNS/${SET}_iil-seed${seed}" --grid $GRID --seeds "$SEEDS" \
  --checkpoints all --out "$out" ${ANALYZE_ARGS:-}
echo "wrote $out/report.md"
