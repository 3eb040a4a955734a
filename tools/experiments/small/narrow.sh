#!/bin/bash
# The narrower small-model candidates trained from scratch (`configs/small-e96-l3.toml`,
# `configs/small-e64-l4.toml`) on the selection seeds' one-step tables beside the earlier
# candidates, then, in one `oswm bench` run (one thread), their batch-1 step in f32 and
# quantised (`oswm quantize`, written to the runs' ignored folders) against the
# default's, with piece 2 beside them. The rule is in the two configurations' headers,
# written before these tables. From the repository root, after `cargo build --release`,
# with both runs' exports present (`oswm train --config configs/small-e96-l3.toml --out
# runs/small-e96-l3`, the same for e64-l4):
#   bash tools/experiments/small/narrow.sh
set -euo pipefail
cd "$(dirname "$0")/../../.."
bin=${OSWM:-./target/release/oswm}
out=results/small/selection-continued-b
names="small-e96-l3 small-e64-l4"
for name in $names; do
  MODEL=runs/$name/model.safetensors NAME=$name OUT=$out \
    bash tools/experiments/small/run.sh "100 101 102"
  "$bin" quantize --in "runs/$name/model.safetensors" \
    --out "runs/$name/model-int8.safetensors" >/dev/null
done
python3 tools/experiments/small/select.py "$out" "100 101 102" \
  small small-continued-b small-continued-c small-soup small-deep small-deep-b $names
models=(models/small/model.safetensors models/small/model-int8.safetensors)
for name in $names; do
  models+=("runs/$name/model.safetensors" "runs/$name/model-int8.safetensors")
done
RAYON_NUM_THREADS=1 "$bin" bench --no-paper --encode-sizes --plan-steps 0 \
  --compare "${models[@]}" > "$out/bench-small-narrow.txt"
grep -E "^(models|runs)/|against" "$out/bench-small-narrow.txt"
