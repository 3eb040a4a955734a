#!/usr/bin/env bash
# `oswm plan ENV` (CEM, the defaults) with the shipped default model under a baseline, on
# seeds 0-2, one episode each, with the known cost and with the model's own reward, into
# results/baseline/plan-ENV-BASELINE.txt.
# Usage: bash tools/experiments/baseline/run-plan.sh ENV [BASELINES] [SEEDS] [OBJECTIVES]
# (OBJECTIVES: default "known model"; GridWorld and SimpleEnv have no known cost, so
# "model" alone there).
set -euo pipefail
cd "$(dirname "$0")/../../.."
env=${1:?env}
cargo build --release -q
for b in ${2:-auto}; do
  out="results/baseline/plan-$env-$b.txt"
  : > "$out.partial"
  for objective in ${4:-known model}; do
    for seed in ${3:-0 1 2}; do
      ./target/release/oswm plan "$env" --baseline "$b" --objective "$objective" \
        --episodes 1 --seed "$seed" 2>/dev/null | sed "s/^/objective $objective: /" >> "$out.partial"
    done
  done
  mv "$out.partial" "$out"
  echo "wrote $out"
done
