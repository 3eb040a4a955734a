#!/bin/bash
# A fourth small-model candidate: the mean of the shipped small model's weights (piece 2)
# and those of `configs/small-continued-c.toml`'s run, which continued piece 2: c was
# better than piece 2 on SimpleEnv and worse at 50 rows and on GridWorld, and the mean of
# two continuations of one run often keeps what each gained. Writes
# runs/small-soup/model.safetensors, then its one-step tables on the selection seeds.
#
# The rule, written before its tables: it replaces `models/small/` if, on selection seeds
# 100-102 of the one-step table, it has at least as many of the 54 cells within 2x of the
# default's error as piece 2 (49) and a lower geometric mean of the ratios (piece 2: 1.186;
# `tools/experiments/small/select.py`), both under `auto`. Reported seed 0 is run once,
# after that. From the repository root, after `cargo build --release --examples`, with
# runs/small-continued-c/model.safetensors present (its run is `oswm train --config
# configs/small-continued-c.toml --out runs/small-continued-c`):
#   bash tools/experiments/small/soup.sh
set -euo pipefail
cd "$(dirname "$0")/../../.."
mkdir -p runs/small-soup
./target/release/examples/average_models models/small/model.safetensors \
  runs/small-continued-c/model.safetensors runs/small-soup/model.safetensors
MODEL=runs/small-soup/model.safetensors NAME=small-soup OUT=results/small/selection-continued-b \
  bash tools/experiments/small/run.sh "100 101 102"
python3 tools/experiments/small/select.py results/small/selection-continued-b "100 101 102" \
  small small-continued-b small-continued-c small-soup
