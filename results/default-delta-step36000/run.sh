#!/bin/bash
# The delta run at its end, step 36,000 (after the cosine decay over steps 33,000-36,000),
# measured as the default (step 18,550) and step 24,750 were: one-step error with 1,000
# random context transitions on the six environments and `oswm solve CartPole-v0` on
# seeds 0, 1 and 2. The default's errors, the 5-MLP ensembles' and least squares' are
# those of results/default-delta-step18550 (the same contexts and seeds; OSWM's cells are
# deterministic on a CPU, and results/default-delta-step24750 reran the default and
# reproduced them digit for digit). From the repository root, after
# `cargo build --release`:
#   bash results/default-delta-step36000/run.sh
set -euo pipefail
bash results/measure-checkpoint.sh results/default-delta-step36000
