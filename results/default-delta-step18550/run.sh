#!/bin/bash
# The delta run at step 18,550 (where it was paused this sitting) beside the previous
# default (next-state, 7,500 steps), measured in one run on one machine: one-step error with 1,000
# random-action context transitions on the six environments (with the 5-MLP ensembles
# and least squares fitted on the same context), and `oswm solve CartPole-v0` on seeds
# 0, 1 and 2. From the repository root, after `cargo build --release`:
#   bash results/default-delta-step18550/run.sh
set -euo pipefail
d=results/default-delta-step18550
./target/release/oswm experiment finetune --model "$d/model.safetensors" --sizes 1000 \
  --ensemble 5 --finetune-steps 1 --out "$d"
./target/release/oswm experiment finetune --model models/nextstate-7500/model.safetensors \
  --sizes 1000 --ensemble 0 --finetune-steps 1 --out "$d/previous-default"
for s in 0 1 2; do
  ./target/release/oswm solve CartPole-v0 --model "$d/model.safetensors" --seed "$s"
done > "$d/solve_cartpole.txt.tmp"
mv "$d/solve_cartpole.txt.tmp" "$d/solve_cartpole.txt"
