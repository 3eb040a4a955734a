#!/bin/bash
# `oswm plan` variants against each environment's defaults (the protocol table,
# oswm-lab/src/protocol.rs), on planning seeds 100 and 101 (never reported; 100-109 for
# planner-cost), one episode each. KIND names the candidates:
# - planner: CEM P=100 I=3 against MPPI P=100 I=3, CEM P=200 I=3 and CEM P=100 I=5 at the
#   chosen horizon, objective and baseline, with the small model by default (its plans
#   cost about a tenth of the default's); into results/planning/selection-planner/,
#   tabled by summarise-planner.py;
# - planner-cost: CEM and MPPI, each at P=100 I=3 and at the control loop's P=64 I=2, and
#   MPPI with noise correlated between plan steps (0.9, the best MPPI of the true dynamics'
#   grid, select-planner-ceiling.sh), with the small model on planning seeds 100-109 (two
#   seeds could not separate CEM and MPPI on Pendulum-v1); into
#   results/planning/selection-planner-cost/, tabled by
#   `summarise-planner.py results/planning/selection-planner-cost`;
# - planner-default: CEM against MPPI, both P=100 I=3, with the default model on planning
#   seeds 100-109 (the small model's ten seeds and the true dynamics' forty disagreed on
#   Pendulum-v1); into results/planning/selection-planner-default/;
# - planner-speed: MPPI at P=100 I=2 and P=64 I=3 (about two thirds of the row's 3,000
#   queries a control step, the small model's 50 ms) against the row's MPPI P=100 I=3,
#   with the default model on planning seeds 100-109; into
#   results/planning/selection-planner-speed/, tabled by
#   `summarise-planner.py results/planning/selection-planner-speed`;
# - options: offset-free correction (0, 0.5, 1) and a growing context (K=10), with the
#   default model; into results/planning/selection-options/, tabled by
#   `summarise-planner.py results/planning/selection-options`;
# - finetune: the row against the row with the model fine-tuned on the context first (300
#   AdamW steps, no wall-clock limit, so that the tuning does not depend on the machine's
#   load), with the default model on planning seeds 100-105, for OBJECTIVE (known unless
#   set; `model` plans for the model's own reward); into
#   results/planning/selection-finetune-OBJECTIVE/, tabled by `summarise-planner.py
#   results/planning/selection-finetune-OBJECTIVE`;
# - finetune-steps: a fine-tuning row (300 steps) against the same with 1,000 steps, with
#   the default model on planning seeds 100-105, for OBJECTIVE (known unless set): on
#   Reacher-v4's 1,000 transitions the held-out loss was still falling at the end of its
#   fine-tuning (docs/finetuning.md). The rule, written before the run: the higher mean
#   return takes the row, a tie (within 1 % of the two means' gap, summarise-planner's)
#   keeping 300 steps; into results/planning/selection-finetune-steps-OBJECTIVE/.
# One line a run into OUT/ENV.txt. From the repository root, after `cargo build --release`:
#   bash tools/experiments/planning/select-variants.sh KIND [MODEL] [ENVS]
set -euo pipefail
cd "$(dirname "$0")/../../.."
bin=${OSWM:-./target/release/oswm}
kind=${1:?KIND: planner, planner-cost, planner-default, planner-speed, options, finetune or finetune-steps}
seeds="100 101"
envs=${3:-GridWorld SimpleEnv CartPole-v0 MountainCar-v0 Pendulum-v1 Reacher-v4}
case $kind in
  planner)
    model=${2:-models/small/model.safetensors}
    out=results/planning/selection-planner
    # No correction, as when it was chosen (SimpleEnv's row corrects now).
    variants=("--planner cem --correction 0" "--planner mppi --correction 0"
              "--planner cem --population 200 --correction 0"
              "--planner cem --iterations 5 --correction 0") ;;
  planner-cost)
    model=${2:-models/small/model.safetensors}
    out=results/planning/selection-planner-cost
    seeds="100 101 102 103 104 105 106 107 108 109"
    variants=("--planner cem" "--planner mppi" "--planner cem --population 64 --iterations 2"
              "--planner mppi --population 64 --iterations 2"
              "--planner mppi --noise-correlation 0.9") ;;
  planner-default)
    model=${2:-models/default/model.safetensors}
    out=results/planning/selection-planner-default
    seeds="100 101 102 103 104 105 106 107 108 109"
    variants=("--planner cem" "--planner mppi") ;;
  planner-speed)
    model=${2:-models/default/model.safetensors}
    out=results/planning/selection-planner-speed
    seeds="100 101 102 103 104 105 106 107 108 109"
    variants=("--planner mppi" "--planner mppi --iterations 2"
              "--planner mppi --population 64") ;;
  options)
    model=${2:-models/default/model.safetensors}
    out=results/planning/selection-options
    # Each names its correction: SimpleEnv's row corrects by default.
    variants=("--correction 0" "--correction 0.5" "--correction 1"
              "--correction 0 --grow-context 10") ;;
  finetune)
    model=${2:-models/default/model.safetensors}
    objective=${OBJECTIVE:-known}
    out=results/planning/selection-finetune-$objective
    seeds="100 101 102 103 104 105"
    variants=("--objective $objective"
              "--objective $objective --finetune --finetune-seconds 1000000") ;;
  finetune-steps)
    model=${2:-models/default/model.safetensors}
    objective=${OBJECTIVE:-known}
    out=results/planning/selection-finetune-steps-$objective
    seeds="100 101 102 103 104 105"
    variants=("--objective $objective" "--objective $objective --finetune-steps 1000") ;;
  *) echo "KIND must be planner, planner-cost, planner-default, planner-speed, options, finetune or finetune-steps, not $kind" >&2; exit 1 ;;
esac
mkdir -p "$out"
for env in $envs; do
  for opts in "${variants[@]}"; do
    for s in $seeds; do
      # shellcheck disable=SC2086
      "$bin" plan "$env" --model "$model" --episodes 1 --seed "$s" $opts 2>/dev/null
    done
  done > "$out/$env.txt.partial"
  mv "$out/$env.txt.partial" "$out/$env.txt"
done
