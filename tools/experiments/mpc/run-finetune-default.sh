#!/bin/bash
# MPC in OSWM fine-tuned on its context (`oswm plan --finetune`, 150 AdamW steps; the
# seconds budget set high so that the step count, not the machine's load, ends it) with
# the current default model (models/default), for the README's planning table: Reacher-v4
# with the known cost and with the model's reward (3 episodes, seed 0), Pendulum-v1 with
# the known cost at horizon 8 (seeds 0-2, one 200-step episode each), MountainCar-v0 and
# CartPole-v0 with the known cost (seed 0); CEM P=100 I=3, horizon 15 unless said. One
# run at a time. From the repository root, after `cargo build --release`:
#   bash tools/experiments/mpc/run-finetune-default.sh   (writes results/mpc/mpc-finetune-default.txt;
#   about an hour on one core of the 2-core AMD EPYC)
set -euo pipefail
out=results/mpc/mpc-finetune-default.txt
ft=(--finetune --finetune-steps 150 --finetune-seconds 600)
plan() { ./target/release/oswm plan "$@" "${ft[@]}" 2>/dev/null | tee -a "$out.tmp"; }
{
  echo "# \`bash tools/experiments/mpc/run-finetune-default.sh\` with models/default ($(sha256sum models/default/model.safetensors | cut -c1-16)); CEM P=100 I=3, fine-tuning 150 steps;"
  echo "# $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) threads (ms per control step include the machine's load)."
} > "$out.tmp"
for obj in known model; do plan Reacher-v4 --objective "$obj" --episodes 3 --seed 0; done
for seed in 0 1 2; do plan Pendulum-v1 --objective known --episodes 1 --seed "$seed" --horizon 8; done
plan MountainCar-v0 --objective known --episodes 1 --seed 0
plan CartPole-v0 --objective known --episodes 3 --seed 0
mv "$out.tmp" "$out"
