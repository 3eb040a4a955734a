#!/usr/bin/env bash
# `oswm plan ENV` (each environment's plan defaults but the baseline) with a model under
# each given baseline, on seeds 0-2, one episode each, with the known cost and with the
# model's own reward, into ROOT/plan-ENV-BASELINE.txt; `python3
# tools/experiments/baseline/summarise.py ROOT` tables them.
# Usage: [MODEL=FILE] [ROOT=DIR] [OSWM=BIN] bash tools/experiments/baseline/run-plan.sh ENV \
#   [BASELINES] [SEEDS] [OBJECTIVES]
# MODEL defaults to the shipped default, ROOT to results/baseline (the previous default's
# runs; the current default's are under results/default-residual/baseline), BASELINES to
# auto, SEEDS to 0 1 2, OBJECTIVES to "known model" (a known cost is written for all six).
set -euo pipefail
cd "$(dirname "$0")/../../.."
env=${1:?env}
model=${MODEL:-models/default/model.safetensors}
root=${ROOT:-results/baseline}
bin=${OSWM:-./target/release/oswm}
[ -n "${OSWM:-}" ] || cargo build --release -q
for b in ${2:-auto}; do
  out="$root/plan-$env-$b.txt"
  : > "$out.partial"
  for objective in ${4:-known model}; do
    for seed in ${3:-0 1 2}; do
      "$bin" plan "$env" --model "$model" --baseline "$b" --objective "$objective" \
        --episodes 1 --seed "$seed" 2>/dev/null | sed "s/^/objective $objective: /" >> "$out.partial"
    done
  done
  mv "$out.partial" "$out"
  echo "wrote $out"
done
