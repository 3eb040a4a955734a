#!/bin/bash
# Reacher-v4's planner settings in its true dynamics (`oswm plan --world-model true`, the
# known cost), 10 episodes on each of seeds 0-2 (the episodes OSWM is planned on): the
# horizon, the population and iCEM's pieces (kept elites, correlated noise, momentum).
# From the repository root, after `cargo build --release`:
#   bash tools/experiments/mpc/run-reacher-planner.sh   (writes results/mpc/mpc-reacher-planner.txt;
#   about 2 minutes on one core)
set -euo pipefail
out=results/mpc/mpc-reacher-planner.txt
settings=(
  ""
  "--keep-elites 0.1 --noise-correlation 0.5"
  "--horizon 25"
  "--horizon 25 --keep-elites 0.1"
  "--horizon 25 --noise-correlation 0.5"
  "--horizon 25 --keep-elites 0.1 --noise-correlation 0.5"
  "--horizon 25 --keep-elites 0.1 --noise-correlation 0.5 --momentum 0.1"
  "--horizon 25 --iterations 5 --keep-elites 0.3 --noise-correlation 0.5"
  "--horizon 30"
  "--horizon 50"
  "--horizon 8 --population 256 --iterations 5"
  "--population 256 --iterations 5"
  "--horizon 20 --population 256 --iterations 3"
  "--horizon 20 --population 256 --iterations 3 --keep-elites 0.1 --noise-correlation 0.5"
  "--horizon 25 --population 256 --iterations 3"
  "--planner mppi --population 256 --iterations 5"
)
{
  echo "# \`bash tools/experiments/mpc/run-reacher-planner.sh\`: CEM (MPPI where said) in Reacher-v4's true dynamics, known cost;"
  echo "# each line: the mean return over 10 episodes on seeds 0 / 1 / 2, their mean, then the settings (the planner's defaults: H=15 P=100 I=3)."
  for s in "${settings[@]}"; do
    line=""
    for seed in 0 1 2; do
      # shellcheck disable=SC2086
      r=$(./target/release/oswm plan Reacher-v4 --world-model true --objective known --episodes 10 --seed "$seed" $s 2>/dev/null |
        sed 's/.*real return \([-0-9.]*\) .*/\1/')
      line+="$r "
    done
    echo "$line" | awk -v s="${s:-defaults}" '{printf "%s / %s / %s, mean %.2f: %s\n", $1, $2, $3, ($1 + $2 + $3) / 3, s}'
  done
} >"$out.tmp"
mv "$out.tmp" "$out"
