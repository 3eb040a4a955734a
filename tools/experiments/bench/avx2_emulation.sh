#!/bin/bash
# The training step on an AVX2-only CPU, timed on one with AVX-512: oswm's trainer built
# without its AVX-512 code (`--no-default-features`: gemm's AVX2 + FMA microkernels, the
# element-wise loops' AVX2 copies, no bf16 path) beside the usual build, and PyTorch with
# its kernel libraries capped at AVX2 (ATEN_CPU_CAPABILITY=avx2, MKL_ENABLE_INSTRUCTIONS=AVX2,
# ONEDNN_MAX_CPU_ISA=AVX2) beside PyTorch as it comes, all in one run, f32, for the paper
# and the default configuration, each timed as `cargo bench -p oswm-train --bench
# train_step` times it (median and minimum of 5 paper-size and 9 default-size steps after
# a warm-up). What it cannot show: an AMD EPYC's own caches, memory and clock.
#
# From the repository root, with a Python that has torch and the oswm package
# (`pip install torch ./python`):
#   PYTHON=/path/to/python bash tools/experiments/bench/avx2_emulation.sh > results/bench/avx2_emulation.txt
# With PAUSE=PID (a background training run), that process is stopped while the timings
# run and continued after.
set -euo pipefail
python=${PYTHON:-python3}
resume_paused() {
  [ -n "${PAUSE:-}" ] && kill -CONT "$PAUSE" 2>/dev/null || true
}
trap resume_paused EXIT
bench_bin() {
  # $1: the target directory; the rest: cargo's feature flags
  local dir=$1
  shift
  CARGO_TARGET_DIR=$dir cargo bench -q -p oswm-train --bench train_step --no-run "$@" 2>/dev/null
  realpath "$(ls -t "$dir"/release/deps/train_step-* | grep -v '\.d$' | head -1)"
}
with_avx512=$(bench_bin target)
avx2_only=$(bench_bin target/avx2-only --no-default-features)
avx2_caps=(ATEN_CPU_CAPABILITY=avx2 MKL_ENABLE_INSTRUCTIONS=AVX2 ONEDNN_MAX_CPU_ISA=AVX2)
[ -n "${PAUSE:-}" ] && kill -STOP "$PAUSE"
echo "# $(date -u +%F), commit $(git rev-parse --short HEAD)"
for size in paper default; do
  reps=$([ "$size" = paper ] && echo 5 || echo 9)
  echo "## $size"
  (cd oswm-train && "$with_avx512" "$size" f32 | sed 's/^/oswm, usual build: /')
  (cd oswm-train && "$avx2_only" "$size" f32 | sed 's/^/oswm, without AVX-512: /')
  "$python" python/examples/torch_step_time.py --config "configs/$size.toml" --reps "$reps" |
    sed 's/^/PyTorch as it comes: /'
  env "${avx2_caps[@]}" "$python" python/examples/torch_step_time.py \
    --config "configs/$size.toml" --reps "$reps" | sed 's/^/PyTorch capped at AVX2: /'
done
