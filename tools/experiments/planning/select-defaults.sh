#!/bin/bash
# Selection of `oswm plan`'s per-environment defaults (the protocol table,
# oswm-lab/src/protocol.rs): CEM with P=100 I=3 at horizons 10 / 15 / 25 (SimpleEnv 1 /
# 2 / 3 / 5 / 10: its reward is the next state's alone and one action reaches the
# origin, so a plan needs one step) on planning seeds 100 and 101 (never reported), one
# episode each, the known cost, and at H=15 the model's reward beside it. Run with
# the small model (MODEL, default models/small/model.safetensors), whose plans cost a
# tenth of the default's: the horizon a task needs is the environment's more than the
# model's. CEM and no correction whatever the row now says, as when they were chosen. One
# line a run into results/planning/selection/ENV.txt. From the repository
# root, after `cargo build --release`:
#   bash tools/experiments/planning/select-defaults.sh [MODEL] [ENVS]
set -euo pipefail
cd "$(dirname "$0")/../../.."
bin=${OSWM:-./target/release/oswm}
model=${1:-models/small/model.safetensors}
envs=${2:-GridWorld SimpleEnv CartPole-v0 MountainCar-v0 Pendulum-v1 Reacher-v4}
out=results/planning/selection
mkdir -p "$out"
for env in $envs; do
  case $env in
    SimpleEnv) horizons="1 2 3 5 10" ;;
    *) horizons="10 15 25" ;;
  esac
  {
    for h in $horizons; do
      for s in 100 101; do
        "$bin" plan "$env" --model "$model" --horizon "$h" --objective known \
          --planner cem --correction 0 --episodes 1 --seed "$s" 2>/dev/null
      done
    done
    for s in 100 101; do
      "$bin" plan "$env" --model "$model" --horizon 15 --objective model \
        --planner cem --correction 0 --episodes 1 --seed "$s" 2>/dev/null
    done
  } > "$out/$env.txt.partial"
  mv "$out/$env.txt.partial" "$out/$env.txt"
done
