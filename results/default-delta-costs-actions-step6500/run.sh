#!/bin/bash
# The costs runs at their end: runs/default-delta-costs (the default at 18,550 trained
# 5,250 steps under costs as rewards) continued 6,500 steps as runs/default-delta-costs-
# actions (squared-action weights up to 30, its decay over 4,500-6,500), measured as the
# long run's steps were (results/default-delta-step18550 and the others): one-step error
# with 1,000 random context transitions on the six environments, with each term apart
# (finetune.md; the shipped default's in default/finetune.md), and `oswm solve CartPole-v0` on seeds 0, 1 and 2; then MPC on Reacher-v4
# with the model's own reward (CEM at `oswm plan`'s defaults, 3 episodes, seed 0), for
# this model and for the shipped default in the same run (mpc_reacher.txt; the ms per
# control step are contended by whatever else runs). OSWM's one-step cells are
# deterministic on a CPU, so they compare with the other step directories'. From the
# repository root, after `cargo build --release`:
#   bash results/default-delta-costs-actions-step6500/run.sh
set -euo pipefail
d=results/default-delta-costs-actions-step6500
bash results/measure-checkpoint.sh "$d"
# The shipped default's per-term errors beside them (its directory's table predates them).
./target/release/oswm experiment finetune --model results/default-delta-step18550/model.safetensors \
  --sizes 1000 --ensemble 0 --finetune-steps 1 --out "$d/default"
for m in "$d/model.safetensors" results/default-delta-step18550/model.safetensors; do
  echo "# $m"
  ./target/release/oswm plan Reacher-v4 --model "$m" --objective model --episodes 3 --seed 0 2>/dev/null
done > "$d/mpc_reacher.txt.tmp"
mv "$d/mpc_reacher.txt.tmp" "$d/mpc_reacher.txt"
