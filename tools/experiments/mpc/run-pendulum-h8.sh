#!/bin/bash
# Pendulum-v1 MPC with the known cost at horizon 8 (CEM P=100 I=3), seeds 0-2, one
# 200-step episode each: OSWM fine-tuned on its context (150 AdamW steps), plain OSWM
# (the delta default) and the MLP ensemble. From the repository root:
# `bash tools/experiments/mpc/run-pendulum-h8.sh` (writes results/mpc/mpc-pendulum-h8.txt; about
# 40 minutes one run at a time on two shared cores).
set -euo pipefail
out=results/mpc/mpc-pendulum-h8.txt
{
  echo "# \`bash tools/experiments/mpc/run-pendulum-h8.sh\`: Pendulum-v1, known cost, CEM H=8 P=100 I=3;"
  echo "# $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) threads (ms per control step include the machine's load)."
  for seed in 0 1 2; do
    ./target/release/oswm plan --model results/default-delta-step18550/model.safetensors Pendulum-v1 --objective known --episodes 1 --seed "$seed" \
      --horizon 8 --finetune --finetune-steps 150 --finetune-seconds 600 2>/dev/null
  done
  for wm in oswm mlp-ensemble; do
    for seed in 0 1 2; do
      ./target/release/oswm plan --model results/default-delta-step18550/model.safetensors Pendulum-v1 --world-model "$wm" --objective known \
        --episodes 1 --seed "$seed" --horizon 8 2>/dev/null
    done
  done
} > "$out.tmp"
mv "$out.tmp" "$out"
