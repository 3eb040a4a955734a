#!/usr/bin/env bash
# The one-step table (`oswm experiment context-size`, all six environments, 50 to 1,000
# random-action transitions) with the shipped default model under each closed-form
# baseline. The MLP ensembles' and least squares' columns do not depend on the baseline:
# they come from the same command without --ensemble 0 (results/context-size/ for seed 0).
# Usage: bash tools/experiments/baseline/run-context-size.sh SEED [MODES]
#   SEED 0 is the reported table (results/baseline/context-size-MODE/); seeds 100 and up
#   are selection seeds (results/baseline/selection/seed-SEED/context-size-MODE/).
set -euo pipefail
cd "$(dirname "$0")/../../.."
seed=${1:?seed}
if [ "$seed" -ge 100 ]; then dir="results/baseline/selection/seed-$seed"; else dir="results/baseline"; fi
cargo build --release -q
for mode in ${2:-none linear quadratic auto}; do
  /usr/bin/time -f "$mode: %e s" ./target/release/oswm experiment context-size --baseline "$mode" \
    --ensemble 0 --seed "$seed" --out "$dir/context-size-$mode" > /dev/null
  echo "wrote $dir/context-size-$mode/context_size.md"
done
