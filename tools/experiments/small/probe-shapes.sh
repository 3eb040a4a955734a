#!/bin/bash
# The batch-1 step of a small-model shape before any training: each configuration given
# (default the two narrow candidates) trained for one step into a temporary folder, then
# one `oswm bench` run (one thread) of those exports beside the default and the shipped
# small model, into OUT (default results/small/bench-shape-probes.txt). Speed depends on
# the shape, not the weights, so this is the step a candidate will have. From the
# repository root, after `cargo build --release`:
#   bash tools/experiments/small/probe-shapes.sh configs/small-e96-l3.toml configs/small-e64-l4.toml
set -euo pipefail
cd "$(dirname "$0")/../../.."
bin=${OSWM:-./target/release/oswm}
out=${OUT:-results/small/bench-shape-probes.txt}
configs=("$@")
[ ${#configs[@]} -gt 0 ] || configs=(configs/small-e96-l3.toml configs/small-e64-l4.toml)
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
models=(models/small/model.safetensors)
for config in "${configs[@]}"; do
  name=$(basename "$config" .toml)
  sed -e 's/^steps = .*/steps = 1/' -e 's/^warmup_steps = .*/warmup_steps = 0/' \
    -e 's/^decay_steps = .*/decay_steps = 0/' -e '/^init_from = /d' "$config" > "$tmp/$name.toml"
  RAYON_NUM_THREADS=1 "$bin" train --config "$tmp/$name.toml" --out "$tmp/$name" >/dev/null
  models+=("$tmp/$name/model.safetensors")
done
RAYON_NUM_THREADS=1 "$bin" bench --no-paper --encode-sizes --plan-steps 0 \
  --compare "${models[@]}" | sed "s|$tmp/||g" > "$out.partial"
mv "$out.partial" "$out"
grep -E "parameters|against" "$out"
