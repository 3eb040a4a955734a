#!/bin/bash
# Reruns every README table measured with the shipped default model, after the default
# changes: Table 1 (five environments; MountainCar-v0's 200k-step runs are left out, about
# 90 minutes a seed here), the fine-tuning table, the proxy-loss table, the context-size
# table and its CartPole
# solve runs with 200 and 500 context transitions, the uncertainty table and the reward
# maps, each into its own results/ folder. Two lanes run side by side on two cores (Table
# 1 and then the fine-tuning table in one, about 30 minutes; the rest in the other, about
# 20; the fine-tuning table's 15 s budget buys fewer steps on a busy machine). The MLP ensembles'
# cells do not depend on the model and are refitted anyway (deterministic on one CPU).
# From the repository root, after `cargo build --release`:
#   bash results/rerun-default.sh
set -euo pipefail
oswm=./target/release/oswm
[ -x "$oswm" ] || { echo "build first: cargo build --release" >&2; exit 1; }
table1() {
  # The progress lines (evaluations every 5,000 steps, each seed's result) are the log.
  "$oswm" experiment table1 --envs GridWorld,CartPole-v0,SimpleEnv,Pendulum-v1,Reacher-v4 \
    --out results/table1 > /dev/null 2> results/table1/log.txt.tmp
  mv results/table1/log.txt.tmp results/table1/log.txt
  "$oswm" experiment finetune --out results/finetune > /dev/null
}
the_rest() {
  "$oswm" experiment proxy-loss --out results/proxy-loss > /dev/null
  "$oswm" experiment context-size --out results/context-size > /dev/null
  local solves=results/context-size/solve_cartpole.txt
  {
    for n in 200 500; do
      for s in 0 1 2; do
        "$oswm" solve CartPole-v0 --context "$n" --seed "$s" | sed "s/^/context $n: /"
      done
    done
    # The ensemble's lines do not depend on the model: kept from the last run.
    grep "MLP ensemble" "$solves" || true
  } > "$solves.tmp"
  mv "$solves.tmp" "$solves"
  "$oswm" experiment uncertainty --out results/uncertainty > /dev/null
  "$oswm" experiment reward-map --out results/reward-map > /dev/null
}
table1 & a=$!
the_rest & b=$!
wait "$a"
wait "$b"
echo "rerun with $(sha256sum models/default/model.safetensors | cut -c1-16): results/table1, finetune, proxy-loss, context-size, uncertainty, reward-map"
