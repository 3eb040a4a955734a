#!/bin/bash
# PPO inside OSWM fine-tuned on each run's context (the Table 1 protocol, 3 seeds), with
# and without the uncertainty options, the delta default of step 18,550 (results/default-delta-step18550/model.safetensors): CartPole-v0,
# then Reacher-v4 (the continuous environment). Fine-tuning takes 150 AdamW steps (the
# seconds budget set high so that the step count, not the machine's load, ends it). Each
# folder gets table1.md (best and last checkpoint, each tested on 100 episodes), the
# learning curves and log.txt. From the repository root: `bash results/finetune-rl/run.sh`
# (about two hours on two shared cores).
set -euo pipefail
d=results/finetune-rl
ft=(--finetune --finetune-steps 150 --finetune-seconds 600 --seeds 0,1,2)
t1() {
  local out=$1; shift
  mkdir -p "$out"
  ./target/release/oswm experiment table1 --model results/default-delta-step18550/model.safetensors "${ft[@]}" "$@" --out "$out" 2> "$out/log.tmp"
  grep -v "fine-tuning step" "$out/log.tmp" > "$out/log.txt"; rm "$out/log.tmp"
}
t1 "$d/cartpole" --envs CartPole-v0
t1 "$d/cartpole-penalty" --envs CartPole-v0 --penalty 1 --max-spread 0.2
t1 "$d/reacher" --envs Reacher-v4
t1 "$d/reacher-penalty0.1" --envs Reacher-v4 --penalty 0.1 --max-spread 0.5
# Two stronger settings of the options on CartPole-v0 (seed 2's late fall):
t1 "$d/cartpole-penalty2-spread0.2" --envs CartPole-v0 --penalty 2 --max-spread 0.2
t1 "$d/cartpole-penalty1-spread0.1" --envs CartPole-v0 --penalty 1 --max-spread 0.1
# Learning-rate annealing (CleanRL's default; the paper's protocol keeps it constant), on
# the best CartPole-v0 setting above; PPO on the real environment anneals too:
t1 "$d/cartpole-penalty-anneal" --envs CartPole-v0 --penalty 1 --max-spread 0.2 --anneal-lr
