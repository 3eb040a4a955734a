#!/bin/bash
# The next-state control run (configs/default-nextstate.toml) at step 4,400, measured as
# the delta run was at the same step (results/default-delta-step4400/): one-step error
# with 1,000 random context transitions on CartPole-v0, MountainCar-v0 and Pendulum-v1,
# and `oswm solve CartPole-v0` on seeds 0, 1 and 2. From the repository root:
#   bash results/default-nextstate-step4400/run.sh
set -euo pipefail
d=results/default-nextstate-step4400
./target/release/oswm experiment finetune --model "$d/model.safetensors" \
  --envs CartPole-v0,MountainCar-v0,Pendulum-v1 --sizes 1000 --ensemble 0 \
  --finetune-steps 1 --out "$d"
# The three seeds run side by side (one thread each).
for s in 0 1 2; do
  ./target/release/oswm solve CartPole-v0 --model "$d/model.safetensors" --seed "$s" > "$d/.seed$s" &
done
wait
cat "$d/.seed0" "$d/.seed1" "$d/.seed2" > "$d/solve_cartpole.txt"
rm "$d/.seed0" "$d/.seed1" "$d/.seed2"
