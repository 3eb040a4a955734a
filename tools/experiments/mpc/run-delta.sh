#!/bin/bash
# MPC with the delta default (step 18,550, kept as results/default-delta-step18550/model.safetensors): CartPole-v0 with the model's
# reward and the known cost, MountainCar-v0 with the known (energy) cost in OSWM and in
# the MLP ensemble; seed 0, CEM H=15 P=100 I=3, 3 episodes each. From the repository
# root: `bash tools/experiments/mpc/run-delta.sh` (writes results/mpc/mpc-delta.txt).
set -euo pipefail
out=results/mpc/mpc-delta.txt
{
  echo "# MPC with the delta default (step 18,550): \`bash tools/experiments/mpc/run-delta.sh\`; CEM H=15 P=100 I=3, seed 0,"
  echo "# 2-core Intel Xeon shared with a training run (the ms per control step are contended)."
  for obj in known model; do
    ./target/release/oswm plan --model results/default-delta-step18550/model.safetensors CartPole-v0 --objective "$obj" --episodes 3 --seed 0 2>/dev/null
  done
  for wm in oswm mlp-ensemble; do
    ./target/release/oswm plan --model results/default-delta-step18550/model.safetensors MountainCar-v0 --world-model "$wm" --objective known --episodes 3 --seed 0 2>/dev/null
  done
  echo
  echo "# The same planner in MountainCar-v0's true dynamics (oswm-lab/tests/plan.rs, \`cargo test --release -p oswm-lab --test plan the_energy -- --nocapture\`):"
  cargo test --release --test plan the_energy -- --nocapture 2>/dev/null | grep "MountainCar-v0 in its true"
} > "$out.tmp"
mv "$out.tmp" "$out"
