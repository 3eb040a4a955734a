#!/bin/bash
# The small model's batch-1 step against the default's, in RUNS (default 5) runs of
# `oswm bench --no-paper --encode-sizes --plan-steps 0` on one thread, one after the
# other: each run's steps (default, small, small int8) and its two ratios, the models
# timed one after the other and in alternation, so that the host's drift between runs
# is on record. From the repository root, after `cargo build --release`:
#   bash tools/experiments/small/bench-repeat.sh > results/small/bench-repeat.txt
set -euo pipefail
cd "$(dirname "$0")/../../.."
bin=${OSWM:-./target/release/oswm}
grep -m1 "model name" /proc/cpuinfo | sed 's/.*: /CPU: /'
for i in $(seq "${RUNS:-5}"); do
  echo "run $i ($(date -u +%H:%M:%S) UTC):"
  RAYON_NUM_THREADS=1 "$bin" bench --no-paper --encode-sizes --plan-steps 0 \
    | grep -E "^models/|cached step, batch 1|against" | sed 's/  */ /g; s/, batch-64[^)]*time$//'
done
