#!/bin/bash
# The fine-tuned default's rows of the README's planning table (as
# results/mpc/run-finetune-default.sh: 150 AdamW steps, CEM P=100 I=3, the known cost) with
# the model corrected by its error on the last real transition (`oswm plan --correction
# 1`): Pendulum-v1 at horizon 8 on seeds 0-2 (one 200-step episode each), MountainCar-v0
# (one episode) and CartPole-v0 (three), seed 0. From the repository root, after
# `cargo build --release`:
#   bash results/mpc/run-correction.sh   (writes results/mpc/mpc-correction.txt; about 10
#   minutes on one core of the 2-core AMD EPYC)
set -euo pipefail
out=results/mpc/mpc-correction.txt
oswm=${OSWM:-./target/release/oswm}
ft=(--finetune --finetune-steps 150 --finetune-seconds 600 --correction 1 --objective known)
plan() { "$oswm" plan "$@" "${ft[@]}" 2>/dev/null | tee -a "$out.tmp"; }
{
  echo "# \`bash results/mpc/run-correction.sh\` with models/default ($(sha256sum models/default/model.safetensors | cut -c1-16)); CEM P=100 I=3, fine-tuning 150 steps, correction 1;"
  echo "# $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) threads (ms per control step include the machine's load)."
} >"$out.tmp"
for seed in 0 1 2; do plan Pendulum-v1 --episodes 1 --seed "$seed" --horizon 8; done
plan MountainCar-v0 --episodes 1 --seed 0
plan CartPole-v0 --episodes 3 --seed 0
mv "$out.tmp" "$out"
