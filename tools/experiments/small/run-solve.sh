#!/bin/bash
# `oswm solve CartPole-v0` with a small model (MODEL, default models/small/model.safetensors)
# on SEEDS (default the reported 0-9; selection seeds are 100 and up), best and last
# checkpoint, one line a seed into OUT (default results/small/solve-cartpole.txt). From the
# repository root, after `cargo build --release`:  bash tools/experiments/small/run-solve.sh
set -euo pipefail
cd "$(dirname "$0")/../../.."
bin=${OSWM:-./target/release/oswm}
model=${MODEL:-models/small/model.safetensors}
out=${OUT:-results/small/solve-cartpole.txt}
mkdir -p "$(dirname "$out")"
for s in ${SEEDS:-0 1 2 3 4 5 6 7 8 9}; do
  "$bin" solve CartPole-v0 --model "$model" --seed "$s" 2>/dev/null
done > "$out.partial"
mv "$out.partial" "$out"
