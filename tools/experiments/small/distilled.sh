#!/bin/bash
# The shipped small model distilled from the default (`configs/small-e96-l3-distilled.toml`,
# weight 1, and `-half`, weight 0.5) on the selection seeds' one-step tables beside the
# earlier candidates (`results/small/selection-continued-b/summary.md`). The rule is in
# the two configurations' headers, written before these tables; the shape is the
# shipped model's, so no bench. From the repository root, after `cargo build --release`,
# with both runs' exports present (`oswm train --config configs/small-e96-l3-distilled.toml
# --out runs/small-e96-l3-distilled`, the same for -half):
#   bash tools/experiments/small/distilled.sh
set -euo pipefail
cd "$(dirname "$0")/../../.."
out=results/small/selection-continued-b
names="small-e96-l3-distilled small-e96-l3-distilled-half"
for name in $names; do
  MODEL=runs/$name/model.safetensors NAME=$name OUT=$out \
    bash tools/experiments/small/run.sh "100 101 102"
done
python3 tools/experiments/small/select.py "$out" "100 101 102" \
  small small-continued-b small-continued-c small-soup small-deep small-deep-b \
  small-e96-l3 small-e64-l4 small-e96-l3-continued $names
