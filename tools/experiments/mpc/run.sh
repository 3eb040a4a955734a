#!/bin/bash
# MPC on the real environments, OSWM (shipped model) vs the MLP ensemble fitted on the
# same 1,000 random transitions, with the model's reward and with the known cost.
# `bash tools/experiments/mpc/run.sh` from the repository root; writes results/mpc/mpc.txt.
set -euo pipefail
out=results/mpc/mpc.txt
: > "$out.tmp"
# Episodes per run: a control step plans 4,500 imagined steps, so the 200-step tasks get
# one episode and the short ones three.
episodes() { case $1 in Reacher-v4|CartPole-v0) echo 3 ;; *) echo 1 ;; esac; }
for env in CartPole-v0 Reacher-v4 Pendulum-v1 MountainCar-v0; do
  for wm in oswm mlp-ensemble; do
    for obj in model known; do
      if [ "$obj" = known ] && [ "$env" = MountainCar-v0 ]; then continue; fi
      ./target/release/oswm plan "$env" --world-model "$wm" --objective "$obj" --episodes "$(episodes "$env")" --seed 0 2>/dev/null | tee -a "$out.tmp"
    done
  done
done
mv "$out.tmp" "$out"
