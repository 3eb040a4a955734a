#!/bin/bash
# The default model's known-cost rows of the README's planning table with the model
# corrected by its error on the last real transition (`oswm plan --correction 1`), CEM
# P=100 I=3: fine-tuned (as tools/experiments/mpc/run-finetune-default.sh, 150 AdamW steps)
# Pendulum-v1 at horizon 8 on seeds 0-2 (one 200-step episode each), MountainCar-v0 (one
# episode) and CartPole-v0 (three), seed 0; then plain, no gradient step (as
# tools/experiments/mpc/run-default.sh), the same and Reacher-v4 (three episodes). From the
# repository root, after `cargo build --release`:
#   bash tools/experiments/mpc/run-correction.sh   (writes results/mpc/mpc-correction.txt; about 15
#   minutes on one core of the 2-core AMD EPYC)
set -euo pipefail
out=results/mpc/mpc-correction.txt
oswm=${OSWM:-./target/release/oswm}
ft=(--finetune --finetune-steps 150 --finetune-seconds 600)
plan() { "$oswm" plan "$@" --correction 1 --objective known 2>/dev/null | tee -a "$out.tmp"; }
{
  echo "# \`bash tools/experiments/mpc/run-correction.sh\` with models/default ($(sha256sum models/default/model.safetensors | cut -c1-16)); CEM P=100 I=3, correction 1, fine-tuned 150 steps then plain;"
  echo "# $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) threads (ms per control step include the machine's load)."
} >"$out.tmp"
for tuned in yes no; do
  extra=()
  [ "$tuned" = yes ] && extra=("${ft[@]}")
  for seed in 0 1 2; do plan Pendulum-v1 --episodes 1 --seed "$seed" --horizon 8 "${extra[@]}"; done
  plan MountainCar-v0 --episodes 1 --seed 0 "${extra[@]}"
  plan CartPole-v0 --episodes 3 --seed 0 "${extra[@]}"
  [ "$tuned" = yes ] || plan Reacher-v4 --episodes 3 --seed 0
done
mv "$out.tmp" "$out"
