#!/bin/bash
# Selection of `oswm plan`'s per-environment defaults (the protocol table,
# oswm-lab/src/protocol.rs): CEM with P=100 I=3 at horizons 10 / 15 / 25 on planning
# seeds 100 and 101 (never reported), one episode each, the known cost where one is
# written (else the model's reward), and at H=15 the model's reward beside it. Run with
# the small model (MODEL, default models/small/model.safetensors), whose plans cost a
# tenth of the default's: the horizon a task needs is the environment's more than the
# model's. One line a run into results/planning/selection/ENV.txt. From the repository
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
    GridWorld|SimpleEnv) objectives=model ;;
    *) objectives=known ;;
  esac
  {
    for h in 10 15 25; do
      for s in 100 101; do
        "$bin" plan "$env" --model "$model" --horizon "$h" --objective "$objectives" \
          --episodes 1 --seed "$s" 2>/dev/null
      done
    done
    if [ "$objectives" = known ]; then
      for s in 100 101; do
        "$bin" plan "$env" --model "$model" --horizon 15 --objective model \
          --episodes 1 --seed "$s" 2>/dev/null
      done
    fi
  } > "$out/$env.txt.partial"
  mv "$out/$env.txt.partial" "$out/$env.txt"
done
