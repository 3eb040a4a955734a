#!/bin/bash
# Reacher-v4 MPC at longer horizons: the planner's ceiling (the true dynamics,
# `--world-model true`) and a world model, on the same 10 episodes of each of seeds 0-2.
# Two settings: a horizon of 25 with the planner's population of 100, 10 % of it kept
# between iterations and noise correlated 0.5 between plan steps (iCEM's pieces), and a
# horizon of 20 with a population of 256 (plain CEM). The world model is the default
# model fine-tuned on its context for 600 AdamW steps, or with WORLD_MODEL=mlp-ensemble
# the MLP ensemble fitted on it; the objective the known cost, or with OBJECTIVE=model
# the model's own reward (the environment's in the true dynamics); CORRECTION=g plans in
# the model corrected by g times its error on the last real transition (`oswm plan
# --correction g`). From the repository root, after `cargo build --release`:
#   bash tools/experiments/mpc/run-reacher-horizon.sh   (writes results/mpc/mpc-reacher-horizon.txt;
#   a WORLD_MODEL, OBJECTIVE or CORRECTION other than the default adds -mlp-ensemble,
#   -model or -correction<g> to the name; LANES runs at a time, default 2; OSWM names the
#   binary; about 25 minutes on the 2-core AMD EPYC)
set -euo pipefail
correction=${CORRECTION:-0}
objective=${OBJECTIVE:-known}
world_model=${WORLD_MODEL:-oswm}
out=results/mpc/mpc-reacher-horizon
[ "$world_model" = oswm ] || out+=-$world_model
[ "$objective" = known ] || out+=-$objective
[ "$correction" = 0 ] || out+=-correction$correction
out+=.txt
lanes=${LANES:-2}
oswm=${OSWM:-./target/release/oswm}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
settings=(
  "--horizon 25 --population 100 --iterations 3 --keep-elites 0.1 --noise-correlation 0.5"
  "--horizon 20 --population 256 --iterations 3"
)
run() {
  local s=$1 seed=$2 model=$3 extra=()
  [ "$model" = oswm ] && extra=(--finetune --finetune-steps 600 --finetune-seconds 1800)
  [ "$model" = true ] || extra+=(--correction "$correction")
  # shellcheck disable=SC2086
  "$oswm" plan Reacher-v4 --objective "$objective" --episodes 10 --seed "$seed" \
    --world-model "$model" ${settings[$s]} "${extra[@]}" \
    >"$tmp/$s-$seed-$model.out" 2>"$tmp/$s-$seed-$model.err"
}
for s in "${!settings[@]}"; do
  for seed in 0 1 2; do
    for model in true "$world_model"; do
      while [ "$(jobs -rp | wc -l)" -ge "$lanes" ]; do wait -n; done
      run "$s" "$seed" "$model" &
    done
  done
done
wait
for f in "$tmp"/*.out; do
  [ -s "$f" ] || { echo "a run failed: $(tail -1 "${f%.out}.err")" >&2; exit 1; }
done
{
  echo "# \`WORLD_MODEL=$world_model OBJECTIVE=$objective CORRECTION=$correction bash tools/experiments/mpc/run-reacher-horizon.sh\` with models/default ($(sha256sum models/default/model.safetensors | cut -c1-16)), 10 episodes a seed;"
  echo "# $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) threads, $lanes runs at a time (ms per control step include the machine's load)."
  for s in "${!settings[@]}"; do
    for seed in 0 1 2; do
      for model in true "$world_model"; do
        cat "$tmp/$s-$seed-$model.out"
        grep -h "episode" "$tmp/$s-$seed-$model.err" | sed 's/^/#   /'
      done
    done
  done
} >"$out.tmp"
mv "$out.tmp" "$out"
