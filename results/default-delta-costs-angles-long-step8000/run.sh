#!/bin/bash
# The costs-angles-long run at its end, step 8,000 (runs/default-delta-costs-angles-long:
# the costs-angles run's end, the candidate default, trained 8,000 more steps on the same
# prior with another prior seed, its decay over 5,500-8,000), measured as the other step
# directories: one-step error with 1,000 random context transitions on the six
# environments, each term apart (finetune.md), `oswm solve CartPole-v0` on seeds 0, 1, 2,
# MPC on Reacher-v4 with the model's own reward (CEM at `oswm plan`'s defaults, 3
# episodes, seed 0; mpc_reacher.txt), and the proxy loss without ensembles (proxy-loss/).
# From the repository root, after `cargo build --release`:
#   bash results/default-delta-costs-angles-long-step8000/run.sh
set -euo pipefail
d=results/default-delta-costs-angles-long-step8000
bash results/measure-checkpoint.sh "$d"
./target/release/oswm plan Reacher-v4 --model "$d/model.safetensors" --objective model \
  --episodes 3 --seed 0 2>/dev/null > "$d/mpc_reacher.txt.tmp"
mv "$d/mpc_reacher.txt.tmp" "$d/mpc_reacher.txt"
./target/release/oswm experiment proxy-loss --model "$d/model.safetensors" --ensemble 0 \
  --out "$d/proxy-loss" > /dev/null
