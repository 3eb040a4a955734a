#!/bin/bash
# Pendulum-v1 MPC with the known cost (gymnasium's plus the energy term) in OSWM
# fine-tuned on its context for 300 AdamW steps, seeds 0-2, one 200-step episode each;
# CEM H=15 P=100 I=3. From the repository root: `bash tools/experiments/mpc/run-pendulum.sh`
# (writes results/mpc/mpc-pendulum.txt; about 15 minutes on two shared cores).
set -euo pipefail
out=results/mpc/mpc-pendulum.txt
{
  echo "# \`bash tools/experiments/mpc/run-pendulum.sh\`: Pendulum-v1, fine-tuned OSWM (delta default, step 18,550, 300 steps), known cost;"
  echo "# $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) threads (ms per control step include the machine's load)."
} > "$out.tmp"
for seed in 0 1 2; do
  ./target/release/oswm plan --model results/default-delta-step18550/model.safetensors Pendulum-v1 --objective known --episodes 1 --seed "$seed" \
    --finetune --finetune-steps 300 --finetune-seconds 600 2>/dev/null | tee -a "$out.tmp"
done
mv "$out.tmp" "$out"
