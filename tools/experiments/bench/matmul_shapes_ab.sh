#!/bin/bash
# Alternates `examples/matmul_shapes.rs` (the engine's product alone on a step's shapes,
# each rate beside gemm) for the engine (oswm-infer) of commit BASE against NEW's, ROUNDS
# times each, both built from NEW's example in temporary git worktrees, as step_ab.sh
# does for `oswm bench`. From the repository root:
#   bash tools/experiments/bench/matmul_shapes_ab.sh BASE NEW [ROUNDS]
# e.g. the AVX-512 near-equal tiles of 2026-12-21: bash tools/experiments/bench/matmul_shapes_ab.sh e007049 22316c1 3
set -euo pipefail
base=${1:?usage: matmul_shapes_ab.sh BASE NEW [ROUNDS]}
new=${2:?usage: matmul_shapes_ab.sh BASE NEW [ROUNDS]}
rounds=${3:-3}
# shellcheck source=tools/experiments/bench/ab_worktrees.sh
source "$(dirname "$0")/ab_worktrees.sh"
engine_pair "$base" "$new" examples/matmul_shapes --example matmul_shapes
pause_others
ab_header "$base" "$new" "$rounds"
for round in $(seq "$rounds"); do
  for name in base new; do
    echo "== round $round, $name"
    "$tmp/bin-$name"
  done
done
