#!/bin/bash
# The default model's other experiments, at the commands their result pages name, with
# the default's own baseline (`auto`): the reward maps, the uncertainty table, fine-tuning
# on the context and the proxy loss (Table 3), each into results/EXPERIMENT/ (other files
# there, runs of their own commands, are kept). One experiment at a time, in that order
# (the cheapest first). From the repository root, after `cargo build --release`:
#   bash tools/experiments/default-residual/run-others.sh [EXPERIMENTS]
set -euo pipefail
cd "$(dirname "$0")/../../.."
bin=${OSWM:-./target/release/oswm}
model=${MODEL:-models/default/model.safetensors}
all="GridWorld,SimpleEnv,CartPole-v0,MountainCar-v0,Pendulum-v1,Reacher-v4"
for e in ${1:-reward-map uncertainty finetune proxy-loss}; do
  case $e in
    reward-map) args=(--envs GridWorld,CartPole-v0,Pendulum-v1 --seed 0) ;;
    uncertainty) args=(--envs "$all" --members 5 --seed 0) ;;
    finetune) args=(--envs "$all" --sizes 50,200,1000 --seed 0) ;;
    proxy-loss) args=(--envs "$all" --ensemble 5 --seed 0) ;;
    *) echo "unknown experiment $e" >&2; exit 1 ;;
  esac
  out=results/$e
  "$bin" experiment "$e" --model "$model" "${args[@]}" --out "$out.partial" > /dev/null
  # The page names the folder it ends in.
  sed -i "s#$out.partial#$out#g" "$out.partial"/*.md
  rm -rf "$out.new" && mkdir -p "$out.new"
  [ -d "$out" ] && cp -r "$out"/. "$out.new"/
  cp -r "$out.partial"/. "$out.new"/ && rm -rf "$out" "$out.partial" && mv "$out.new" "$out"
done
