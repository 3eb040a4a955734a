#!/bin/bash
# The delta run at step 10,050 (where it was paused this sitting), measured as at 4,400
# and 6,450: one-step error with 1,000 random context transitions on the six
# environments, and `oswm solve CartPole-v0` on seeds 0, 1 and 2. From the repository root:
#   bash results/default-delta-step10050/run.sh
set -euo pipefail
bash results/measure-checkpoint.sh results/default-delta-step10050
