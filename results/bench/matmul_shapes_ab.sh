#!/bin/bash
# Alternates `examples/matmul_shapes.rs` (the engine's product alone on a step's shapes,
# each rate beside gemm) for the engine (oswm-infer) of commit BASE against NEW's, ROUNDS
# times each, both built from NEW's example in temporary git worktrees, as step_ab.sh
# does for `oswm bench`. From the repository root:
#   bash results/bench/matmul_shapes_ab.sh BASE NEW [ROUNDS]
# e.g. the AVX-512 near-equal tiles of 2026-12-21: bash results/bench/matmul_shapes_ab.sh e007049 22316c1 3
set -euo pipefail
base=${1:?usage: matmul_shapes_ab.sh BASE NEW [ROUNDS]}
new=${2:?usage: matmul_shapes_ab.sh BASE NEW [ROUNDS]}
rounds=${3:-3}
# shellcheck source=results/bench/ab_worktrees.sh
source "$(dirname "$0")/ab_worktrees.sh"
for name in base new; do
  git worktree add --quiet --detach "$tmp/$name" "$new"
  [ "$name" = base ] && git -C "$tmp/$name" checkout --quiet "$base" -- oswm-infer
  (cd "$tmp/$name" && CARGO_TARGET_DIR="$tmp/target" cargo build -q --release --example matmul_shapes 2>/dev/null)
  cp "$tmp/target/release/examples/matmul_shapes" "$tmp/bin-$name"
done
pause_others
echo "# oswm-infer of $(git rev-parse --short "$base") (base) against $(git rev-parse --short "$new") (new), $rounds rounds;"
echo "# $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), one thread"
for round in $(seq "$rounds"); do
  for name in base new; do
    echo "== round $round, $name"
    "$tmp/bin-$name"
  done
done
