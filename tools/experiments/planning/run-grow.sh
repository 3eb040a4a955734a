#!/bin/bash
# MPC with a growing context (`--grow-context 50`) on Pendulum-v1 (its planning defaults:
# the known cost, MPPI H=10 P=100 I=3),
# one episode on each of seeds 0-2, into results/planning/; the one-shot runs of the same
# episodes, rerun with the same binary, into one-shot-pendulum-known.txt. From the repository
# root, after `cargo build --release`:  bash tools/experiments/planning/run-grow.sh
set -euo pipefail
bin=${OSWM:-./target/release/oswm}
model=${MODEL:-models/default/model.safetensors}
cd "$(dirname "$0")/../../.."
out=results/planning/grow-context-pendulum-known.txt
mkdir -p results/planning
for s in 0 1 2; do
  "$bin" plan Pendulum-v1 --model "$model" --objective known --episodes 1 --seed "$s" \
    --grow-context 50 2>/dev/null
done > "$out.partial"
mv "$out.partial" "$out"
# The one-shot context on the same episodes, with the same binary, beside it.
for s in 0 1 2; do
  "$bin" plan Pendulum-v1 --model "$model" --objective known --episodes 1 --seed "$s" 2>/dev/null
done > "results/planning/one-shot-pendulum-known.txt.partial"
mv results/planning/one-shot-pendulum-known.txt.partial results/planning/one-shot-pendulum-known.txt
