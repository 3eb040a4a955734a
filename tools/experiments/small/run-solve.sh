#!/bin/bash
# `oswm solve CartPole-v0` with the small model on seeds 0-9 (best and last checkpoint),
# into results/small/solve-cartpole.txt. From the repository root, after
# `cargo build --release`:  bash tools/experiments/small/run-solve.sh
set -euo pipefail
cd "$(dirname "$0")/../../.."
out=results/small/solve-cartpole.txt
for s in 0 1 2 3 4 5 6 7 8 9; do
  ./target/release/oswm solve CartPole-v0 --model models/small/model.safetensors --seed "$s" 2>/dev/null
done > "$out.partial"
mv "$out.partial" "$out"
