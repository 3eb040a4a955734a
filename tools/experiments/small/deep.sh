#!/bin/bash
# The four-layer small-model candidates (`configs/small-deep.toml`, `configs/small-deep-b.toml`,
# each stacked from piece 2's layers by `examples/stack_layers.rs`) on the selection
# seeds' one-step tables beside the earlier candidates, then their batch-1 step against the
# default's and piece 2's (`oswm bench`, one thread, one run). The rule is in the two configurations' headers,
# written before these tables. From the repository root, after `cargo build --release`,
# with both runs' exports present (`oswm train --config configs/small-deep.toml --out
# runs/small-deep`, the same for -b):
#   bash tools/experiments/small/deep.sh
set -euo pipefail
cd "$(dirname "$0")/../../.."
out=results/small/selection-continued-b
for name in small-deep small-deep-b; do
  MODEL=runs/$name/model.safetensors NAME=$name OUT=$out \
    bash tools/experiments/small/run.sh "100 101 102"
done
python3 tools/experiments/small/select.py "$out" "100 101 102" \
  small small-continued-b small-continued-c small-soup small-deep small-deep-b
# One run, so that the ratios share the machine's state: piece 2 beside both candidates.
RAYON_NUM_THREADS=1 ./target/release/oswm bench --no-paper --encode-sizes --plan-steps 0 \
  --compare models/small/model.safetensors runs/small-deep/model.safetensors \
  runs/small-deep-b/model.safetensors > "$out/bench-small-deep.txt"
grep "against" "$out/bench-small-deep.txt"
