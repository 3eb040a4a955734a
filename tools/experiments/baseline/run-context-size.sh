#!/usr/bin/env bash
# The one-step table (`oswm experiment context-size`, all six environments, 50 to 1,000
# random-action transitions) with the shipped default model under each closed-form
# baseline. The MLP ensembles' and least squares' columns do not depend on the baseline:
# they come from the same command without --ensemble 0 (results/context-size/ for seed 0).
# Usage: [MODEL=FILE] [ROOT=DIR] bash tools/experiments/baseline/run-context-size.sh SEED [MODES]
#   SEED 0 is the reported table (ROOT/context-size-MODE/); seeds 100 and up are
#   selection seeds (ROOT/selection/seed-SEED/context-size-MODE/). MODEL defaults to the
#   shipped default, ROOT to results/baseline (the previous default's tables; the current
#   default's are under results/default-residual/baseline).
set -euo pipefail
cd "$(dirname "$0")/../../.."
seed=${1:?seed}
model=${MODEL:-models/default/model.safetensors}
root=${ROOT:-results/baseline}
bin=${OSWM:-./target/release/oswm}
if [ "$seed" -ge 100 ]; then dir="$root/selection/seed-$seed"; else dir="$root"; fi
[ -n "${OSWM:-}" ] || cargo build --release -q
for mode in ${2:-none linear quadratic auto}; do
  /usr/bin/time -f "$mode: %e s" "$bin" experiment context-size --model "$model" --baseline "$mode" \
    --ensemble 0 --seed "$seed" --out "$dir/context-size-$mode" > /dev/null
  echo "wrote $dir/context-size-$mode/context_size.md"
done
