"""The planning baseline's selection table from FOLDER/ENV-BASELINE.txt (lines of `oswm
plan`, select-baseline.sh; FOLDER results/planning/selection-baseline for the known
cost, results/planning/selection-baseline-model for the model's reward): per environment
and baseline the mean real return over the planning seeds and the mean time of a control
step, and the choice (selection.py's rule): a tie going to `auto`, the model's own
setting, then to the simpler basis. Writes FOLDER/summary.md.

Usage: python3 tools/experiments/planning/summarise-baseline.py [FOLDER]
"""

import pathlib
import re
import sys

import selection

LINE = re.compile(
    r"(?P<env>\S+) seed (?P<seed>\d+): .*?(?P<obj>\w+) objective: real return "
    r"(?P<ret>-?[0-9.]+) .*?, (?P<ms>[0-9.]+) ms per control step \[baseline (?P<b>\w+)\]"
)
ORDER = ["auto", "none", "linear", "quadratic"]


def main():
    folder = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "results/planning/selection-baseline")
    runs = selection.read_runs(sorted(folder.glob("*.txt")), LINE, lambda m: m["b"])
    objective = "the model's reward" if folder.name.endswith("-model") else "the known cost"
    out = ["# `oswm plan`'s per-environment baseline: selection on planning seeds\n",
           f"The default model, each environment's other plan defaults, planning for {objective}, "
           "one episode per seed (`bash tools/experiments/planning/select-baseline.sh`).\n",
           "| env | baseline | seeds | returns | mean | ms a control step | chosen |",
           "|---|---|---|---|---|---|---|"]
    for env in sorted(runs):
        by = runs[env]
        if not all(b in by for b in ORDER):
            continue
        chosen = selection.choose(by, ORDER.index)
        for b in ORDER:
            out.append(selection.row([env, b], by[b], b == chosen))
    selection.write(folder, out)


if __name__ == "__main__":
    main()
