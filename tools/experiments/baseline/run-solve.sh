#!/usr/bin/env bash
# `oswm solve CartPole-v0` on the reported seeds 0-9 with the shipped default model under
# the given baselines (default: auto none), one line a run, into
# results/baseline/solve-cartpole-BASELINE.txt. Each line gives the best checkpoint's and
# the last checkpoint's real return over 100 test episodes.
# Usage: bash tools/experiments/baseline/run-solve.sh [BASELINES] [SEEDS]; seeds of 100 and up are
# selection seeds, written to results/baseline/selection/ instead.
set -euo pipefail
cd "$(dirname "$0")/../../.."
cargo build --release -q
for b in ${1:-auto none}; do
  seeds="${2:-0 1 2 3 4 5 6 7 8 9}"
  dir=results/baseline
  if [ "${seeds%% *}" -ge 100 ]; then dir=results/baseline/selection; fi
  out="$dir/solve-cartpole-$b.txt"
  : > "$out.partial"
  for seed in $seeds; do
    ./target/release/oswm solve CartPole-v0 --baseline "$b" --seed "$seed" 2>/dev/null >> "$out.partial"
  done
  mv "$out.partial" "$out"
  echo "wrote $out"
done
