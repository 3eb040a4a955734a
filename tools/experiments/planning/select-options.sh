#!/bin/bash
# Planner options beyond the protocol table's (offset-free correction, a growing
# context) for one environment, with the default model at its other plan defaults, on
# planning seeds 100 and 101 (never reported), one episode each; the defaults alone
# first. One line a run into results/planning/selection-options/ENV.txt. From the
# repository root, after `cargo build --release`:
#   bash tools/experiments/planning/select-options.sh ENV [MODEL]
set -euo pipefail
cd "$(dirname "$0")/../../.."
bin=${OSWM:-./target/release/oswm}
env=$1
model=${2:-models/default/model.safetensors}
out=results/planning/selection-options
mkdir -p "$out"
for opts in "" "--correction 0.5" "--correction 1" "--grow-context 10"; do
  for s in 100 101; do
    # shellcheck disable=SC2086
    "$bin" plan "$env" --model "$model" --episodes 1 --seed "$s" $opts 2>/dev/null
  done
done > "$out/$env.txt.partial"
mv "$out/$env.txt.partial" "$out/$env.txt"
