#!/bin/bash
# The warm-started angles run at its end, step 8,000 (runs/default-delta-angles: the long
# run's model at 36,000 trained on 8,000 steps under the prior with angles observed as
# cosine and sine and integration steps up to 0.05, its decay over 6,000-8,000), measured
# as the long run's steps were (results/default-delta-step18550, -step24750, -step36000):
# one-step error with 1,000 random context transitions on the six environments and
# `oswm solve CartPole-v0` on seeds 0, 1 and 2. OSWM's cells are deterministic on a CPU,
# so they compare with those directories' cells. From the repository root, after
# `cargo build --release`:
#   bash results/default-delta-angles-step8000/run.sh
set -euo pipefail
bash results/measure-checkpoint.sh results/default-delta-angles-step8000
