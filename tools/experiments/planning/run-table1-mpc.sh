#!/bin/bash
# Table 1's MPC columns: `oswm plan ENV` with each environment's defaults (the protocol
# table; no flags) on the reported seeds 0-2, one episode each: OSWM planning for the
# environment's default objective (the known cost, written for all six), OSWM for the
# model's reward, and the 5-MLP ensemble fitted on the same context under the default
# objective. One line a run into results/planning/table1-mpc/ENV.txt. From the
# repository root, after `cargo build --release`:
#   bash tools/experiments/planning/run-table1-mpc.sh [MODEL] [ENVS]
set -euo pipefail
cd "$(dirname "$0")/../../.."
bin=${OSWM:-./target/release/oswm}
model=${1:-models/default/model.safetensors}
envs=${2:-GridWorld SimpleEnv CartPole-v0 MountainCar-v0 Pendulum-v1 Reacher-v4}
out=results/planning/table1-mpc
mkdir -p "$out"
for env in $envs; do
  {
    for s in 0 1 2; do
      "$bin" plan "$env" --model "$model" --episodes 1 --seed "$s" 2>/dev/null
      "$bin" plan "$env" --model "$model" --episodes 1 --seed "$s" --objective model 2>/dev/null
      "$bin" plan "$env" --world-model mlp-ensemble --episodes 1 --seed "$s" 2>/dev/null
    done
  } > "$out/$env.txt.partial"
  mv "$out/$env.txt.partial" "$out/$env.txt"
done
