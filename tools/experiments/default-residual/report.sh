#!/bin/bash
# The reported figures of a chosen default, run once after the selection
# (select.sh): the one-step table on seed 0 (50 / 100 / 200 / 500 / 1,000 random
# transitions, six environments; the MLP ensembles' and least squares' columns do not
# depend on the model: results/context-size/) and `oswm solve CartPole-v0` on seeds 0-9
# (best and last checkpoint), into results/default-residual/. From the repository root,
# after `cargo build --release`:
#   bash tools/experiments/default-residual/report.sh MODEL [onestep|solve|both]
set -euo pipefail
cd "$(dirname "$0")/../../.."
bin=${OSWM:-./target/release/oswm}
model=$1
what=${2:-both}
out=results/default-residual
mkdir -p "$out"
if [ "$what" != solve ]; then
  "$bin" experiment context-size --model "$model" --ensemble 0 --seed 0 \
    --out "$out/context-size-seed-0" >/dev/null 2>&1
fi
if [ "$what" != onestep ]; then
  for s in 0 1 2 3 4 5 6 7 8 9; do
    "$bin" solve CartPole-v0 --model "$model" --seed "$s" 2>/dev/null
  done > "$out/solve-cartpole.txt.partial"
  mv "$out/solve-cartpole.txt.partial" "$out/solve-cartpole.txt"
fi
