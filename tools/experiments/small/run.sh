#!/bin/bash
# The small model against the default on the one-step table (50 / 200 / 1,000 random
# transitions, the six environments, no MLP ensembles), on the seeds given (selection
# seeds are 100 and up), and both on `oswm bench`'s step (`--compare`). From the
# repository root, after `cargo build --release`:
#   bash tools/experiments/small/run.sh "100 101"
set -euo pipefail
cd "$(dirname "$0")/../../.."
seeds=${1:-100}
out=results/small
mkdir -p "$out"
for seed in $seeds; do
  for m in small default; do
    ./target/release/oswm experiment context-size --model "models/$m/model.safetensors" \
      --sizes 50,200,1000 --ensemble 0 --seed "$seed" --out "$out/seed-$seed-$m" >/dev/null 2>&1
  done
  python3 tools/experiments/small/compare.py "$out/seed-$seed-small/context_size.md" \
    "$out/seed-$seed-default/context_size.md" "small against default, seed $seed" \
    > "$out/compare-seed-$seed.md"
done
