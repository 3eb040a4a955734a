#!/bin/bash
# Selection of the default model (the protocol in models/default/README.md): a candidate
# on the one-step table (50 / 200 / 1,000 random transitions, six environments, no MLP
# ensembles) on selection seeds 100-102, beside the shipped default's table of the same
# seeds (results/small/seed-S-default, written by tools/experiments/small/run.sh), and on
# `oswm solve CartPole-v0` with selection seeds 100-109 (best and last checkpoint).
# Nothing here is a reported figure. From the repository root, after
# `cargo build --release`:
#   bash tools/experiments/default-residual/select.sh MODEL NAME [onestep|solve|both]
set -euo pipefail
bin=${OSWM:-./target/release/oswm}
cd "$(dirname "$0")/../../.."
model=$1
name=$2
what=${3:-both}
out=results/default-residual/selection
mkdir -p "$out"
if [ "$what" != solve ]; then
  for seed in 100 101 102; do
    "$bin" experiment context-size --model "$model" \
      --sizes 50,200,1000 --ensemble 0 --seed "$seed" --out "$out/seed-$seed-$name" >/dev/null 2>&1
    python3 tools/experiments/small/compare.py "$out/seed-$seed-$name/context_size.md" \
      "results/small/seed-$seed-default/context_size.md" "$name against the shipped default, seed $seed" \
      > "$out/compare-seed-$seed-$name.md"
  done
fi
if [ "$what" != onestep ]; then
  for s in 100 101 102 103 104 105 106 107 108 109; do
    "$bin" solve CartPole-v0 --model "$model" --seed "$s" 2>/dev/null
  done > "$out/solve-cartpole-$name.txt.partial"
  mv "$out/solve-cartpole-$name.txt.partial" "$out/solve-cartpole-$name.txt"
fi
