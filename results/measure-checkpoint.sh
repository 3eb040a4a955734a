#!/bin/bash
# Measures the model file DIR/model.safetensors on real environments as every measured
# step of the delta runs is: one-step error with 1,000 random context transitions on the
# six environments (DIR/finetune.md and plots) and `oswm solve CartPole-v0` on seeds 0, 1
# and 2 (DIR/solve_cartpole.txt). OSWM's cells are deterministic on a CPU, so they
# compare across directories. From the repository root, after `cargo build --release`:
#   bash results/measure-checkpoint.sh results/default-delta-stepN
set -euo pipefail
d=${1:?usage: bash results/measure-checkpoint.sh DIR (holding model.safetensors)}
./target/release/oswm experiment finetune --model "$d/model.safetensors" --sizes 1000 \
  --ensemble 0 --finetune-steps 1 --out "$d"
for s in 0 1 2; do
  ./target/release/oswm solve CartPole-v0 --model "$d/model.safetensors" --seed "$s"
done > "$d/solve_cartpole.txt.tmp"
mv "$d/solve_cartpole.txt.tmp" "$d/solve_cartpole.txt"
