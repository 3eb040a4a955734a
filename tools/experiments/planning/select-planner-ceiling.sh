#!/bin/bash
# The planner's own ceiling on one environment: CEM and MPPI at the row's horizon,
# population and iterations, each with iCEM's pieces (kept elites 0 / 0.1 / 0.3, momentum
# 0 / 0.3, noise correlated between plan steps 0 / 0.5 / 0.9), planned in the true
# dynamics (no model: a fraction of a second an episode) on planning seeds 100-139, one
# episode each. What a setting loses here it loses in any model. One line a run into
# results/planning/selection-ceiling/ENV.txt, tabled by `python3
# tools/experiments/planning/summarise-planner.py results/planning/selection-ceiling`.
# From the repository root, after `cargo build --release`:
#   bash tools/experiments/planning/select-planner-ceiling.sh ENV
set -euo pipefail
cd "$(dirname "$0")/../../.."
bin=${OSWM:-./target/release/oswm}
env=${1:?ENV}
out=results/planning/selection-ceiling
mkdir -p "$out"
for planner in cem mppi; do
  for keep in 0 0.1 0.3; do
    for momentum in 0 0.3; do
      for rho in 0 0.5 0.9; do
        for s in $(seq 100 139); do
          "$bin" plan "$env" --world-model true --planner "$planner" --keep-elites "$keep" \
            --momentum "$momentum" --noise-correlation "$rho" --episodes 1 --seed "$s" 2>/dev/null
        done
      done
    done
  done
done > "$out/$env.txt.partial"
mv "$out/$env.txt.partial" "$out/$env.txt"
