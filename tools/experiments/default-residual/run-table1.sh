#!/bin/bash
# Table 1 (PPO inside the model, PPO on the real environment, random) with the default
# model on the reported seeds 0-2, one environment at a time so that a run cut short
# keeps the environments it finished: results/default-residual/table1/ENV/ holds that
# environment's table1.md, plot and log. `python3
# tools/experiments/default-residual/summarise-table1.py` joins them. BASELINE (none,
# linear, quadratic or auto) runs it under that baseline in place of the model's, into
# results/default-residual/table1-BASELINE/ (`summarise-table1.py` with that folder).
# SEED runs that one seed alone into ENV/seed-SEED/, so that the seeds of a long
# environment (MountainCar-v0, about 25 minutes a seed on one core) can share the cores;
# the summariser joins an environment's seed folders where it has no table of its own.
# From the repository root, after `cargo build --release`:
#   bash tools/experiments/default-residual/run-table1.sh [ENVS]
#   BASELINE=linear bash tools/experiments/default-residual/run-table1.sh "GridWorld CartPole-v0"
#   SEED=1 BASELINE=none bash tools/experiments/default-residual/run-table1.sh MountainCar-v0
set -euo pipefail
cd "$(dirname "$0")/../../.."
bin=${OSWM:-./target/release/oswm}
model=${MODEL:-models/default/model.safetensors}
envs=${1:-CartPole-v0 Pendulum-v1 GridWorld SimpleEnv Reacher-v4 MountainCar-v0}
root=results/default-residual/table1${BASELINE:+-$BASELINE}
for env in $envs; do
  out=$root/$env${SEED:+/seed-$SEED}
  [ -f "$out/table1.md" ] && continue
  mkdir -p "$out.partial"
  "$bin" ${BASELINE:+--baseline "$BASELINE"} experiment table1 --model "$model" --envs "$env" \
    ${SEED:+--seeds "$SEED"} --out "$out.partial" 2> "$out.partial/log.txt"
  rm -rf "$out"
  mv "$out.partial" "$out"
done
