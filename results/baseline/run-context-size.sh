#!/usr/bin/env bash
# The one-step table (`oswm experiment context-size`, seed 0, all six environments, 50 to
# 1,000 random-action transitions) with the shipped default model under each closed-form
# baseline. The MLP ensembles' and least squares' columns do not depend on the baseline:
# they come from the same command without --ensemble 0 (results/context-size/).
# Usage: bash results/baseline/run-context-size.sh [MODES]   (default: none linear quadratic auto)
set -euo pipefail
cd "$(dirname "$0")/../.."
cargo build --release -q
for mode in ${1:-none linear quadratic auto}; do
  ./target/release/oswm experiment context-size --baseline "$mode" --ensemble 0 \
    --out "results/baseline/context-size-$mode" > /dev/null
  echo "wrote results/baseline/context-size-$mode/context_size.md"
done
