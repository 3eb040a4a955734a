"""The planner selection table from FOLDER/ENV.txt (lines of `oswm plan`,
select-variants.sh and select-planner-ceiling.sh; FOLDER results/planning/selection-planner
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
    r"I=(?P<i>\d+)(?P<extra>(?: \S+=\S+)*) in (?P<world>fine-tuned OSWM|OSWM|the true dynamics), "
    r"\w+ objective: "
    r"real return (?P<ret>-?[0-9.]+) .*?, (?P<ms>[0-9.]+) ms per control step"
)

FINE_TUNED = ", fine-tuned"


def candidate(m):
    tuned = FINE_TUNED if m["world"] == "fine-tuned OSWM" else ""
    # `oswm plan` names OSWM's baseline on every line since 2026-12-25: not a planner setting.
    extra = re.sub(r" baseline=\S+", "", m["extra"])
    return f"{m['method'].upper()} H={m['h']} P={m['p']} I={m['i']}{extra}{tuned}"


def cost(k):
    """CEM P=100 I=3 with no other setting first, then by population times iterations,
    then fewer settings (fine-tuning counts as one)."""
    p, i = (int(re.search(rf" {x}=(\d+)", k).group(1)) for x in "PI")
    extra = k.count("=") - 3 + k.endswith(FINE_TUNED)
    return (0 if k.startswith("CEM") and p == 100 and i == 3 and not extra else 1, p * i, extra)


def main():
    folder = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "results/planning/selection-planner")
    where, kind = {
        "selection-planner-cost": ("Small model", "select-variants.sh planner-cost"),
        "selection-planner-default": ("The default model",
                                      "select-variants.sh planner-default"),
        "selection-planner-speed": ("The default model", "select-variants.sh planner-speed"),
        "selection-options": ("The default model", "select-variants.sh options"),
        "selection-ceiling": ("The true dynamics", "select-planner-ceiling.sh ENV"),
        "selection-finetune-known": ("The default model", "select-variants.sh finetune"),
        "selection-finetune-model": ("The default model, the model's own reward,",
                                     "select-variants.sh finetune` with `OBJECTIVE=model"),
        "selection-finetune-steps-known": ("The default model",
                                           "select-variants.sh finetune-steps"),
        "selection-finetune-steps-model": ("The default model, the model's own reward,",
                                           "select-variants.sh finetune-steps` with "
                                           "`OBJECTIVE=model"),
    }.get(folder.name, ("Small model", "select-variants.sh planner"))
    out = ["# `oswm plan`'s planner, population and iterations: selection on planning seeds\n",
           f"{where}, each environment's horizon, objective and baseline, one episode per "
           f"seed (`bash tools/experiments/planning/{kind}`).\n",
           "| env | planner | seeds | returns | mean | ms a control step | chosen |",
           "|---|---|---|---|---|---|---|"]
    for path in sorted(folder.glob("*.txt")):
        runs = selection.read_runs([path], LINE, candidate)
        for env, by in runs.items():
            chosen = selection.choose(by, cost)
            for k, v in by.items():
                out.append(selection.row([env, k], v, k == chosen))
    selection.write(folder, out)


if __name__ == "__main__":
    main()
