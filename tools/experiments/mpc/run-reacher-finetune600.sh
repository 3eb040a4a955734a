#!/bin/bash
# Reacher-v4 MPC with the known cost in the current default (models/default) fine-tuned on
# its context for 600 AdamW steps instead of 150 (the seconds budget set high so that the
# step count ends it): the planner's defaults (CEM H=15 P=100 I=3) on seed 0, then a
# population of 256 (the batch the engine steps at 90 % of its matmul peak) and 5
# iterations on seeds 0-2, 3 episodes each. From the repository root, after
# `cargo build --release`:
#   bash tools/experiments/mpc/run-reacher-finetune600.sh   (writes results/mpc/mpc-reacher-finetune600.txt;
#   about 40 minutes on one core of the 2-core AMD EPYC; runs may go two at a time)
set -euo pipefail
out=results/mpc/mpc-reacher-finetune600.txt
ft=(--objective known --episodes 3 --finetune --finetune-steps 600 --finetune-seconds 1800)
plan() { ./target/release/oswm plan Reacher-v4 "${ft[@]}" "$@" 2>/dev/null | tee -a "$out.tmp"; }
{
  echo "# \`bash tools/experiments/mpc/run-reacher-finetune600.sh\` with models/default ($(sha256sum models/default/model.safetensors | cut -c1-16)); fine-tuning 600 steps;"
  echo "# $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) threads (ms per control step include the machine's load)."
} > "$out.tmp"
plan --seed 0
for seed in 0 1 2; do plan --seed "$seed" --population 256 --iterations 5; done
mv "$out.tmp" "$out"
