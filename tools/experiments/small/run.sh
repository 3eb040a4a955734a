#!/bin/bash
# A small model against the default on the one-step table (50 / 200 / 1,000 random
# transitions, the six environments, no MLP ensembles), on the seeds given (selection
# seeds are 100 and up). MODEL (default models/small/model.safetensors) names the
# candidate and NAME (default small) its files in OUT (default results/small):
# seed-SEED-NAME/ and compare-seed-SEED[-NAME].md. The default's table of a seed in OUT
# is reused when it is there (DEFAULT_AGAIN=1 reruns it). From the repository root, after `cargo build --release`:
#   bash tools/experiments/small/run.sh "100 101"
#   MODEL=runs/small-continued/model.safetensors NAME=small-continued \
#     bash tools/experiments/small/run.sh "100 101 102"
set -euo pipefail
cd "$(dirname "$0")/../../.."
bin=${OSWM:-./target/release/oswm}
seeds=${1:-100}
model=${MODEL:-models/small/model.safetensors}
name=${NAME:-small}
out=${OUT:-results/small}
mkdir -p "$out"
table() {
  "$bin" experiment context-size --model "$1" --sizes 50,200,1000 --ensemble 0 \
    --seed "$2" --out "$3" >/dev/null 2>&1
}
for seed in $seeds; do
  table "$model" "$seed" "$out/seed-$seed-$name"
  if [ "${DEFAULT_AGAIN:-0}" = 1 ] || [ ! -f "$out/seed-$seed-default/context_size.md" ]; then
    table models/default/model.safetensors "$seed" "$out/seed-$seed-default"
  fi
  suffix=$([ "$name" = small ] && echo "" || echo "-$name")
  python3 tools/experiments/small/compare.py "$out/seed-$seed-$name/context_size.md" \
    "$out/seed-$seed-default/context_size.md" "$name against default, seed $seed" \
    > "$out/compare-seed-$seed$suffix.md"
done
