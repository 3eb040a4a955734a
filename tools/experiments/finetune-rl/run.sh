#!/bin/bash
# PPO inside OSWM fine-tuned on each run's context (the Table 1 protocol, 3 seeds), with
# and without the uncertainty options: CartPole-v0, then Reacher-v4 (the continuous
# environment). Fine-tuning takes 150 AdamW steps (the seconds budget set high so that
# the step count, not the machine's load, ends it; 600 s until 2026-12-20, which 150
# steps never reached). Each folder gets table1.md (best and last checkpoint, each
# tested on 100 episodes), the learning curves and log.txt.
# MODEL (default: step 18,550's kept copy, results/default-delta-step18550/model.safetensors,
# which made the folders here) and OUT (default: this folder) choose the model and where
# the folders go; SEEDS (default 0,1,2) which seeds; FINETUNE_STEPS (default 150) how
# many fine-tuning steps; NAMEs pick runs (default: the seven in `order`, about two hours
# on two shared cores).
# From the repository root:
#   bash tools/experiments/finetune-rl/run.sh
#   MODEL=models/default/model.safetensors OUT=results/finetune-rl/default \
#     bash tools/experiments/finetune-rl/run.sh reacher cartpole-penalty
#   SEEDS=2 MODEL=models/default/model.safetensors OUT=results/finetune-rl/default/seed2 \
#     bash tools/experiments/finetune-rl/run.sh cartpole-penalty-halt0 cartpole-members8-penalty1
set -euo pipefail
model=${MODEL:-results/default-delta-step18550/model.safetensors}
d=${OUT:-results/finetune-rl}
ft=(--finetune --finetune-steps "${FINETUNE_STEPS:-150}" --finetune-seconds 1800 --seeds "${SEEDS:-0,1,2}")
declare -A runs=(
  [cartpole]="--envs CartPole-v0"
  [cartpole-penalty]="--envs CartPole-v0 --penalty 1 --max-spread 0.2"
  [reacher]="--envs Reacher-v4"
  [reacher-penalty0.1]="--envs Reacher-v4 --penalty 0.1 --max-spread 0.5"
  # Two stronger settings of the options on CartPole-v0 (seed 2's late fall):
  [cartpole-penalty2-spread0.2]="--envs CartPole-v0 --penalty 2 --max-spread 0.2"
  [cartpole-penalty1-spread0.1]="--envs CartPole-v0 --penalty 1 --max-spread 0.1"
  # Learning-rate annealing (CleanRL's default; the paper's protocol keeps it constant),
  # on the best CartPole-v0 setting above; PPO on the real environment anneals too:
  [cartpole-penalty-anneal]="--envs CartPole-v0 --penalty 1 --max-spread 0.2 --anneal-lr"
  # Against the current default's late falls on CartPole-v0 (seed 2): more members, both
  # strengthenings with annealing, and MOReL's halt (a termination at the threshold, which
  # costs the future reward, in place of a truncation PPO bootstraps through):
  [cartpole-members8-penalty1]="--envs CartPole-v0 --members 8 --penalty 1 --max-spread 0.2"
  [cartpole-members8-penalty2-anneal]="--envs CartPole-v0 --members 8 --penalty 2 --max-spread 0.2 --anneal-lr"
  [cartpole-penalty2-spread0.1-anneal]="--envs CartPole-v0 --penalty 2 --max-spread 0.1 --anneal-lr"
  [cartpole-penalty-halt0]="--envs CartPole-v0 --penalty 1 --max-spread 0.2 --halt-penalty 0"
  [cartpole-penalty1-spread0.1-halt0]="--envs CartPole-v0 --penalty 1 --max-spread 0.1 --halt-penalty 0"
  [cartpole-spread0.1-halt0]="--envs CartPole-v0 --max-spread 0.1 --halt-penalty 0"
  # The context's range (the default model pulls the cart back to the centre outside it):
  [cartpole-range1-halt0]="--envs CartPole-v0 --range-margin 1 --halt-penalty 0"
  [cartpole-penalty-range2-halt0]="--envs CartPole-v0 --penalty 1 --max-spread 0.2 --range-margin 2 --halt-penalty 0"
)
order=(cartpole cartpole-penalty reacher reacher-penalty0.1 cartpole-penalty2-spread0.2
  cartpole-penalty1-spread0.1 cartpole-penalty-anneal)
[ $# -gt 0 ] && order=("$@")
for name in "${order[@]}"; do
  [ -n "${runs[$name]:-}" ] || { echo "run.sh: no run named $name (${!runs[*]})" >&2; exit 1; }
  out=$d/$name
  mkdir -p "$out"
  # shellcheck disable=SC2086 # the flags of a run split on spaces
  ./target/release/oswm experiment table1 --model "$model" "${ft[@]}" ${runs[$name]} --out "$out" 2> "$out/log.tmp"
  grep -v "fine-tuning step" "$out/log.tmp" > "$out/log.txt"
  rm "$out/log.tmp"
done
