#!/bin/bash
# Training for a fixed basis against training for auto: configs/small-look.toml run once
# for each BASELINE (default "auto linear quadratic") into runs/small-look-BASELINE/, then
# each export's one-step table on the selection seeds (default "100 101 102") under the
# basis it was trained for, through run.sh (results/small/look-baselines/
# seed-SEED-look-BASELINE/ and compare-seed-SEED-look-BASELINE.md against the default
# under auto). From the repository
# root, after `cargo build --release`:
#   bash tools/experiments/small/look-baselines.sh ["auto linear quadratic"] ["100 101 102"]
set -euo pipefail
cd "$(dirname "$0")/../../.."
bin=${OSWM:-./target/release/oswm}
bases=${1:-auto linear quadratic}
seeds=${2:-100 101 102}
for b in $bases; do
  run=runs/small-look-$b
  cfg=$(mktemp --suffix=.toml)
  sed "s/^baseline = .*/baseline = \"$b\"/" configs/small-look.toml > "$cfg"
  # A run cut short goes on from its checkpoint (a finished one only exports again).
  if [ -f "$run/checkpoint.safetensors" ]; then resume=--resume; else resume=; fi
  "$bin" train --config "$cfg" --out "$run" $resume > /dev/null
  rm -f "$cfg"
done
for b in $bases; do
  # The table under the basis the model was trained for: its exported `oswm.baseline`.
  OUT=results/small/look-baselines MODEL=runs/small-look-$b/model.safetensors NAME=look-$b bash tools/experiments/small/run.sh "$seeds"
done
