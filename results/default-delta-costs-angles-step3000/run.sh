#!/bin/bash
# The costs-angles run at its end, step 3,000 (runs/default-delta-costs-angles: the
# costs-actions run's end trained on 3,000 steps with costs that may charge an angular
# pair's wrapped angle, its decay over 1,500-3,000), measured as the other step
# directories: one-step error with 1,000 random context transitions on the six
# environments, each term apart (finetune.md), `oswm solve CartPole-v0` on seeds 0, 1, 2,
# and MPC on Reacher-v4 with the model's own reward (CEM at `oswm plan`'s defaults, 3
# episodes, seed 0; mpc_reacher.txt). The shipped default's per-term table and MPC are in
# results/default-delta-costs-actions-step6500 (default/, mpc_reacher.txt). From the
# repository root, after `cargo build --release`:
#   bash results/default-delta-costs-angles-step3000/run.sh
set -euo pipefail
d=results/default-delta-costs-angles-step3000
bash results/measure-checkpoint.sh "$d"
./target/release/oswm plan Reacher-v4 --model "$d/model.safetensors" --objective model \
  --episodes 3 --seed 0 2>/dev/null > "$d/mpc_reacher.txt.tmp"
mv "$d/mpc_reacher.txt.tmp" "$d/mpc_reacher.txt"
