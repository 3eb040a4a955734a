#!/bin/bash
# MPC in OSWM fine-tuned on its context (`oswm plan --finetune`), the delta default
# (models/default): CartPole-v0 with the known cost on seeds 0-2 and with the model's
# reward on seed 0, Reacher-v4 and Pendulum-v1 and MountainCar-v0 with both, seed 0.
# CEM H=15 P=100 I=3 (the planner's defaults). Fine-tuning takes 150 AdamW steps
# (the seconds budget set high so that the step count, not the machine's load, ends it).
# From the repository root: `bash tools/experiments/mpc/run-finetune.sh` (writes
# results/mpc/mpc-finetune.txt; about an hour on two shared cores).
set -euo pipefail
out=results/mpc/mpc-finetune.txt
ft=(--finetune --finetune-steps 150 --finetune-seconds 600)
run() { ./target/release/oswm plan --model results/default-delta-step18550/model.safetensors "$@" "${ft[@]}" 2>/dev/null | tee -a "$out.tmp"; }
{
  echo "# MPC in fine-tuned OSWM (delta default, step 18,550): \`bash tools/experiments/mpc/run-finetune.sh\`;"
  echo "# CEM H=15 P=100 I=3, fine-tuning 150 steps; $(./target/release/oswm --version 2>/dev/null || echo oswm),"
  echo "# $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) threads (ms per control step include the machine's load)."
} > "$out.tmp"
for seed in 0 1 2; do run CartPole-v0 --objective known --episodes 3 --seed "$seed"; done
run CartPole-v0 --objective model --episodes 3 --seed 0
for obj in known model; do run Reacher-v4 --objective "$obj" --episodes 3 --seed 0; done
for obj in known model; do run Pendulum-v1 --objective "$obj" --episodes 1 --seed 0; done
for obj in known model; do run MountainCar-v0 --objective "$obj" --episodes 1 --seed 0; done
mv "$out.tmp" "$out"
