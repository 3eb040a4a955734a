#!/bin/bash
# `oswm solve CartPole-v0` with the default model under a given --baseline on the
# reported seeds 0-9 (best and last checkpoint), one line a run, into
# results/default-residual/solve-cartpole-BASELINE.txt (`auto`, the model's own setting,
# is report.sh's solve-cartpole.txt). From the repository root, after
# `cargo build --release`:
#   bash tools/experiments/default-residual/run-solve-baselines.sh BASELINE [SEEDS]
set -euo pipefail
cd "$(dirname "$0")/../../.."
bin=${OSWM:-./target/release/oswm}
model=${MODEL:-models/default/model.safetensors}
b=$1
seeds=${2:-0 1 2 3 4 5 6 7 8 9}
out=results/default-residual/solve-cartpole-$b.txt
for s in $seeds; do
  "$bin" solve CartPole-v0 --model "$model" --baseline "$b" --seed "$s" 2>/dev/null
done >> "$out.partial"
