"""The planner selection table from results/planning/selection-planner/ENV.txt (lines of
`oswm plan`, select-planner.sh): per environment and planner setting the mean real
return over the planning seeds and the mean time of a control step, and the choice: the
highest mean return, a tie (within 1 % of the return's range over the candidates) going
to the protocol's CEM P=100 I=3, then to the cheaper plan. Writes
results/planning/selection-planner/summary.md.

Usage: python3 tools/experiments/planning/summarise-planner.py
"""

import collections
import pathlib
import re

LINE = re.compile(r"(\S+) seed (\d+): (cem|mppi) H=(\d+) P=(\d+) I=(\d+) in OSWM, \w+ objective: "
                  r"real return (-?[0-9.]+) .*?, ([0-9.]+) ms per control step")


def main():
    folder = pathlib.Path("results/planning/selection-planner")
    out = ["# `oswm plan`'s planner, population and iterations: selection on planning seeds\n",
           "Small model, each environment's horizon, objective and baseline, one episode per "
           "seed (`bash tools/experiments/planning/select-planner.sh`).\n",
           "| env | planner | seeds | returns | mean | ms a control step | chosen |",
           "|---|---|---|---|---|---|---|"]
    for path in sorted(folder.glob("*.txt")):
        runs = collections.OrderedDict()
        for line in path.read_text().splitlines():
            m = LINE.match(line)
            if m:
                env, seed, method, h, p, i, ret, ms = m.groups()
                key = f"{method.upper()} H={h} P={p} I={i}"
                runs.setdefault(key, []).append((int(seed), float(ret), float(ms)))
        if not runs:
            continue
        means = {k: sum(r for _, r, _ in v) / len(v) for k, v in runs.items()}
        spread = max(means.values()) - min(means.values())
        best = max(means.values())
        cost = lambda k: (0 if k.startswith("CEM") and "P=100 I=3" in k else 1,
                          int(re.search(r"P=(\d+)", k).group(1)) * int(re.search(r"I=(\d+)", k).group(1)))
        chosen = min((k for k, m in means.items() if m >= best - 0.01 * spread), key=cost)
        for k, v in runs.items():
            out.append(f"| {env} | {k} | {', '.join(str(s) for s, _, _ in v)} | "
                       f"{' / '.join(f'{r:.1f}' for _, r, _ in v)} | {means[k]:.1f} | "
                       f"{sum(ms for _, _, ms in v) / len(v):.0f} | {'**yes**' if k == chosen else ''} |")
    (folder / "summary.md").write_text("\n".join(out) + "\n")
    print("\n".join(out))


if __name__ == "__main__":
    main()
