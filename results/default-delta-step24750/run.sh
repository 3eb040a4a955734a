#!/bin/bash
# The delta run at step 24,750 (validation 0.0517 at 24,700; lowest 0.0493 at 23,300),
# measured as the default (step 18,550) was: one-step error with 1,000 random context
# transitions on the six environments, the default beside it in the same run, and
# `oswm solve CartPole-v0` on seeds 0, 1 and 2. The 5-MLP ensembles' and least squares'
# errors are those of results/default-delta-step18550 (the same contexts and seeds;
# they do not depend on the model). From the repository root, after
# `cargo build --release`:
#   bash results/default-delta-step24750/run.sh
set -euo pipefail
d=results/default-delta-step24750
./target/release/oswm experiment finetune --model "$d/model.safetensors" --sizes 1000 \
  --ensemble 0 --finetune-steps 1 --out "$d"
./target/release/oswm experiment finetune --model results/default-delta-step18550/model.safetensors \
  --sizes 1000 --ensemble 0 --finetune-steps 1 --out "$d/default-step18550"
for s in 0 1 2; do
  ./target/release/oswm solve CartPole-v0 --model "$d/model.safetensors" --seed "$s"
done > "$d/solve_cartpole.txt.tmp"
mv "$d/solve_cartpole.txt.tmp" "$d/solve_cartpole.txt"
