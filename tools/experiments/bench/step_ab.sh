#!/bin/bash
# Alternates `oswm bench` of two engine versions, ROUNDS times each, on this machine: the
# engine (oswm-infer) of commit BASE against NEW's, both measured by NEW's bench code (so
# the figures are the same kind), each built in a temporary git worktree (one target
# directory for both). Prints each round's batch-64 and batch-256 lines. From the
# repository root:
#   bash tools/experiments/bench/step_ab.sh BASE NEW [ROUNDS]
# e.g. the AVX2 tile of 2026-12-20 (6439b3e; b88875a adds the bench's batch 256 and
# alternating peak): bash tools/experiments/bench/step_ab.sh ab0698b b88875a 2
# PAUSE="PID ..." stops those processes (a negative PID: its process group) while the
# benches run, and continues them after.
set -euo pipefail
base=${1:?usage: step_ab.sh BASE NEW [ROUNDS]}
new=${2:?usage: step_ab.sh BASE NEW [ROUNDS]}
rounds=${3:-2}
# shellcheck source=tools/experiments/bench/ab_worktrees.sh
source "$(dirname "$0")/ab_worktrees.sh"
engine_pair "$base" "$new" oswm --bin oswm
pause_others
ab_header "$base" "$new" "$rounds"
for round in $(seq "$rounds"); do
  for name in base new; do
    echo "== round $round, $name"
    (cd "$tmp/$name" && "$tmp/bin-$name" bench --encode-sizes) | grep -E '^[a-z]|batch-(64|256) rate'
  done
done
