#!/bin/bash
# Selection of `oswm plan`'s per-environment baseline (the protocol table,
# oswm-lab/src/protocol.rs): the default model with each --baseline (auto, the model's
# own, then none, linear, quadratic) at the environment's other defaults (as the row
# stands: the committed known-cost runs predate Pendulum-v1's MPPI and SimpleEnv's
# correction, the model-reward runs SimpleEnv's correction), on planning
# seeds 100 and 101 (never reported), one episode each, for the known cost (OBJECTIVE=known,
# the default: the row's `baseline`) or the model's reward (OBJECTIVE=model: the row's
# `model_reward_baseline`). One line a run into
# results/planning/selection-baseline[-model]/ENV-BASELINE.txt (a pair already there is
# kept); `python3 tools/experiments/planning/summarise-baseline.py [FOLDER]` tables them
# and picks. From the repository root, after `cargo build --release`:
#   [OBJECTIVE=model] [SEEDS=...] [OUT=DIR] bash tools/experiments/planning/select-baseline.sh \
#     [MODEL] [ENVS] [BASELINES]
set -euo pipefail
cd "$(dirname "$0")/../../.."
bin=${OSWM:-./target/release/oswm}
model=${1:-models/default/model.safetensors}
envs=${2:-GridWorld SimpleEnv CartPole-v0 MountainCar-v0 Pendulum-v1 Reacher-v4}
baselines=${3:-auto none linear quadratic}
objective=${OBJECTIVE:-known}
case $objective in
  known) out=results/planning/selection-baseline ;;
  model) out=results/planning/selection-baseline-model ;;
  *) echo "OBJECTIVE must be known or model, not $objective" >&2; exit 1 ;;
esac
# More planning seeds into another folder: SEEDS="100 ... 105" OUT=results/planning/...
seeds=${SEEDS:-100 101}
out=${OUT:-$out}
mkdir -p "$out"
for env in $envs; do
  for b in $baselines; do
    f=$out/$env-$b.txt
    [ -f "$f" ] && continue
    for s in $seeds; do
      "$bin" plan "$env" --model "$model" --baseline "$b" --objective "$objective" \
        --episodes 1 --seed "$s" 2>/dev/null |
        sed "s/\$/ [baseline $b]/"
    done > "$f.partial"
    mv "$f.partial" "$f"
  done
done
