#!/bin/bash
# Alternates the training-step bench of two commits, ROUNDS times each, on this machine:
# a shared host's speed drifts between runs, so two versions compare only when their runs
# interleave. Each commit is checked out in a temporary git worktree and its bench built
# there (one target directory for both); WORDS select the bench lines as `cargo bench -p
# oswm-train --bench train_step -- WORDS` does (default: paper bf16). From the repository
# root:
#   bash tools/experiments/bench/train_step_ab.sh BASE NEW [ROUNDS] [WORDS...]
# e.g. the trainer changes of 2026-12-15: bash tools/experiments/bench/train_step_ab.sh b06c102 4a6d8b2
# With PAUSE="PID ..." (a background training run; a negative PID: its process group),
# those are stopped while the benches run and continued after (ab_worktrees.sh).
# CARGO_FLAGS go to both builds' cargo bench (e.g. --no-default-features: the AVX2 code).
set -euo pipefail
base=${1:?usage: train_step_ab.sh BASE NEW [ROUNDS] [WORDS...]}
new=${2:?usage: train_step_ab.sh BASE NEW [ROUNDS] [WORDS...]}
rounds=${3:-3}
shift $(($# < 3 ? $# : 3))
words=("$@")
[ ${#words[@]} -gt 0 ] || words=(paper bf16)
# shellcheck source=tools/experiments/bench/ab_worktrees.sh
source "$(dirname "$0")/ab_worktrees.sh"
for name in base new; do
  rev=$([ "$name" = base ] && echo "$base" || echo "$new")
  git worktree add --quiet --detach "$tmp/$name" "$rev"
  (cd "$tmp/$name" && CARGO_TARGET_DIR="$tmp/target" cargo bench -q -p oswm-train \
    --bench train_step --no-run ${CARGO_FLAGS:-} 2>/dev/null)
  cp "$(ls -t "$tmp"/target/release/deps/train_step-* | grep -v '\.d$' | head -1)" "$tmp/bin-$name"
done
pause_others
echo "# $(git rev-parse --short "$base") (base) against $(git rev-parse --short "$new") (new), ${words[*]}, $rounds rounds"
for _ in $(seq "$rounds"); do
  for name in base new; do
    line=$(cd "$tmp/$name/oswm-train" && "$tmp/bin-$name" "${words[@]}" | grep "^train step")
    echo "$name: $line"
  done
done
