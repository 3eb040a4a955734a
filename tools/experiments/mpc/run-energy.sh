#!/bin/bash
# Pendulum-v1 with the known cost once it has its energy term: OSWM (the delta default,
# not fine-tuned) and the MLP ensemble, seed 0, one episode, CEM H=15 P=100 I=3. From the
# repository root: `bash tools/experiments/mpc/run-energy.sh` (writes results/mpc/mpc-energy.txt).
set -euo pipefail
out=results/mpc/mpc-energy.txt
{
  echo "# \`bash tools/experiments/mpc/run-energy.sh\`: Pendulum-v1, known cost with the energy term, seed 0;"
  echo "# $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) threads (ms per control step include the machine's load)."
  for wm in oswm mlp-ensemble; do
    ./target/release/oswm plan --model results/default-delta-step18550/model.safetensors Pendulum-v1 --world-model "$wm" --objective known --episodes 1 --seed 0 2>/dev/null
  done
} > "$out.tmp"
mv "$out.tmp" "$out"
