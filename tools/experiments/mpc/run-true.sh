#!/bin/bash
# The planner's ceiling for every row of the README's MPC table: `oswm plan --world-model
# true` (the environment itself as the world model) with the planner's defaults, on the
# very episodes the world models are planned on (the same seeds and episode counts:
# three episodes of CartPole-v0 and Reacher-v4, one of Pendulum-v1 and MountainCar-v0,
# Pendulum-v1 at horizon 8 on seeds 0-2). "model" is the environment's own reward here.
# From the repository root, after `cargo build --release`:
#   bash tools/experiments/mpc/run-true.sh   (writes results/mpc/mpc-true.txt; about 10 seconds)
set -euo pipefail
out=results/mpc/mpc-true.txt
plan() { ./target/release/oswm plan "$@" --world-model true 2>/dev/null; }
{
  echo "# \`bash tools/experiments/mpc/run-true.sh\`: the planner in the true dynamics, seed 0 unless said;"
  echo "# $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs) (the returns do not depend on the CPU)."
  for objective in model known; do
    plan CartPole-v0 --episodes 3 --objective "$objective"
    plan Reacher-v4 --episodes 3 --objective "$objective"
    plan Pendulum-v1 --episodes 1 --objective "$objective"
    plan MountainCar-v0 --episodes 1 --objective "$objective"
  done
  for seed in 0 1 2; do plan Pendulum-v1 --episodes 1 --objective known --horizon 8 --seed "$seed"; done
} >"$out.tmp"
mv "$out.tmp" "$out"
