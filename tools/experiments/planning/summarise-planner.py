"""The planner selection table from FOLDER/ENV.txt (lines of `oswm plan`,
select-variants.sh planner or planner-cost; FOLDER results/planning/selection-planner
unless given): per environment and planner setting the mean real return over the
planning seeds and the mean time of a control step, and the choice (selection.py's
rule): a tie going to CEM P=100 I=3, then to the cheaper plan. Writes FOLDER/summary.md.

Usage: python3 tools/experiments/planning/summarise-planner.py [FOLDER]
"""

import pathlib
import re
import sys

import selection

LINE = re.compile(
    r"(?P<env>\S+) seed (?P<seed>\d+): (?P<method>cem|mppi) H=(?P<h>\d+) P=(?P<p>\d+) "
    r"I=(?P<i>\d+) in OSWM, \w+ objective: real return (?P<ret>-?[0-9.]+) .*?, "
    r"(?P<ms>[0-9.]+) ms per control step"
)


def cost(k):
    """CEM P=100 I=3 first, then by population times iterations."""
    p, i = (int(re.search(rf"{x}=(\d+)", k).group(1)) for x in "PI")
    return (0 if k.startswith("CEM") and p == 100 and i == 3 else 1, p * i)


def main():
    folder = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "results/planning/selection-planner")
    kind = "planner-cost" if folder.name.endswith("-cost") else "planner"
    out = ["# `oswm plan`'s planner, population and iterations: selection on planning seeds\n",
           "Small model, each environment's horizon, objective and baseline, one episode per "
           f"seed (`bash tools/experiments/planning/select-variants.sh {kind}`).\n",
           "| env | planner | seeds | returns | mean | ms a control step | chosen |",
           "|---|---|---|---|---|---|---|"]
    for path in sorted(folder.glob("*.txt")):
        runs = selection.read_runs(
            [path], LINE, lambda m: f"{m['method'].upper()} H={m['h']} P={m['p']} I={m['i']}")
        for env, by in runs.items():
            chosen = selection.choose(by, cost)
            for k, v in by.items():
                out.append(selection.row([env, k], v, k == chosen))
    selection.write(folder, out)


if __name__ == "__main__":
    main()
