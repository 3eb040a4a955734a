#!/bin/bash
# Selection of the planner, population and iterations of `oswm plan`'s per-environment
# defaults (the protocol table): at each environment's chosen horizon, objective and
# baseline, CEM P=100 I=3 (the default) against MPPI P=100 I=3, CEM P=200 I=3 and CEM
# P=100 I=5, with the small model (MODEL; its plans cost about a tenth of the default's)
# on planning seeds 100 and 101 (never reported), one episode each. One line a run into
# results/planning/selection-planner/ENV.txt. From the repository root, after
# `cargo build --release`:
#   bash tools/experiments/planning/select-planner.sh [MODEL] [ENVS]
set -euo pipefail
cd "$(dirname "$0")/../../.."
bin=${OSWM:-./target/release/oswm}
model=${1:-models/small/model.safetensors}
envs=${2:-GridWorld SimpleEnv CartPole-v0 MountainCar-v0 Pendulum-v1 Reacher-v4}
out=results/planning/selection-planner
mkdir -p "$out"
for env in $envs; do
  for opts in "" "--planner mppi" "--population 200" "--iterations 5"; do
    for s in 100 101; do
      # shellcheck disable=SC2086
      "$bin" plan "$env" --model "$model" --episodes 1 --seed "$s" $opts 2>/dev/null
    done
  done > "$out/$env.txt.partial"
  mv "$out/$env.txt.partial" "$out/$env.txt"
done
