"""The planning defaults' selection table from results/planning/selection/ENV.txt (lines of
`oswm plan`, select-defaults.sh): per environment, objective and horizon the mean real
return over the planning seeds and the mean time of a control step, and the choice
(selection.py's rule): a tie going to the shorter horizon, then the known cost. Writes
results/planning/selection/summary.md.

Usage: python3 tools/experiments/planning/summarise-selection.py
"""

import pathlib
import re

import selection

LINE = re.compile(
    r"(?P<env>\S+) seed (?P<seed>\d+): cem H=(?P<h>\d+) P=\d+ I=\d+ in OSWM, (?P<obj>\w+) "
    r"objective: real return (?P<ret>-?[0-9.]+) .*?, (?P<ms>[0-9.]+) ms per control step"
)


def main():
    folder = pathlib.Path("results/planning/selection")
    out = ["# `oswm plan`'s per-environment defaults: selection on planning seeds\n",
           "Small model, CEM P=100 I=3, one episode per seed "
           "(`bash tools/experiments/planning/select-defaults.sh`).\n",
           "| env | objective | horizon | seeds | returns | mean | ms a control step | chosen |",
           "|---|---|---|---|---|---|---|---|"]
    for path in sorted(folder.glob("*.txt")):
        runs = selection.read_runs([path], LINE, lambda m: (m["obj"], int(m["h"])))
        for env, by in runs.items():
            chosen = selection.choose(by, lambda k: (k[1], k[0] != "Known"))
            for k in sorted(by):
                out.append(selection.row([env, k[0].lower(), str(k[1])], by[k], k == chosen))
    selection.write(folder, out)


if __name__ == "__main__":
    main()
