#!/bin/bash
# MPC with the current default model (models/default), no fine-tuning, for the README's
# planning table: CartPole-v0 with the known cost and with the model's reward,
# MountainCar-v0 and Reacher-v4 with the known cost (3 episodes, seed 0), Pendulum-v1 with
# the known cost at horizon 8 (seeds 0-2, one 200-step episode each); CEM P=100 I=3,
# horizon 15 unless said. Two lanes side by side on two cores (about 20 minutes). From
# the repository root, after `cargo build --release`:
#   bash tools/experiments/mpc/run-default.sh    (writes results/mpc/mpc-default.txt)
set -euo pipefail
out=results/mpc/mpc-default.txt
plan() { ./target/release/oswm plan "$@" 2>/dev/null; }
lane1() {
  for obj in known model; do
    plan CartPole-v0 --objective "$obj" --episodes 3 --seed 0
  done
  plan MountainCar-v0 --objective known --episodes 3 --seed 0
}
lane2() {
  for seed in 0 1 2; do
    plan Pendulum-v1 --objective known --episodes 1 --seed "$seed" --horizon 8
  done
  plan Reacher-v4 --objective known --episodes 3 --seed 0
}
lane1 > "$out.1.tmp" & a=$!
lane2 > "$out.2.tmp" & b=$!
wait "$a"
wait "$b"
{
  echo "# \`bash tools/experiments/mpc/run-default.sh\` with models/default ($(sha256sum models/default/model.safetensors | cut -c1-16)); CEM P=100 I=3;"
  echo "# $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), two lanes on $(nproc) threads (ms per control step include that load)."
  cat "$out.1.tmp" "$out.2.tmp"
} > "$out.tmp"
rm "$out.1.tmp" "$out.2.tmp"
mv "$out.tmp" "$out"
