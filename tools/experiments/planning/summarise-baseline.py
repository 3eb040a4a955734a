"""The planning baseline's selection table from results/planning/selection-baseline/
ENV-BASELINE.txt (lines of `oswm plan`, select-baseline.sh): per environment and
baseline the mean real return over the planning seeds and the mean time of a control
step, and the choice: the highest mean return, a tie (within 1 % of the return's range
over the candidates) going to `auto`, the model's own setting, then to the simpler
basis. Writes results/planning/selection-baseline/summary.md.

Usage: python3 tools/experiments/planning/summarise-baseline.py
"""

import collections
import pathlib
import re

LINE = re.compile(r"(\S+) seed (\d+): .*real return (-?[0-9.]+) .*?, ([0-9.]+) ms per control step "
                  r"\[baseline (\w+)\]")
ORDER = ["auto", "none", "linear", "quadratic"]


def main():
    folder = pathlib.Path("results/planning/selection-baseline")
    runs = collections.defaultdict(lambda: collections.defaultdict(list))
    for path in sorted(folder.glob("*.txt")):
        for line in path.read_text().splitlines():
            m = LINE.match(line)
            if m:
                env, seed, ret, ms, b = m.groups()
                runs[env][b].append((int(seed), float(ret), float(ms)))
    out = ["# `oswm plan`'s per-environment baseline: selection on planning seeds\n",
           "The default model, each environment's other plan defaults, one episode per seed "
           "(`bash tools/experiments/planning/select-baseline.sh`).\n",
           "| env | baseline | seeds | returns | mean | ms a control step | chosen |",
           "|---|---|---|---|---|---|---|"]
    for env in sorted(runs):
        by = runs[env]
        if not all(b in by for b in ORDER):
            continue
        means = {b: sum(r for _, r, _ in v) / len(v) for b, v in by.items()}
        spread = max(means.values()) - min(means.values())
        best = max(means.values())
        chosen = min((b for b, m in means.items() if m >= best - 0.01 * spread), key=ORDER.index)
        for b in ORDER:
            v = by[b]
            out.append(f"| {env} | {b} | {', '.join(str(s) for s, _, _ in v)} | "
                       f"{' / '.join(f'{r:.1f}' for _, r, _ in v)} | {means[b]:.1f} | "
                       f"{sum(ms for _, _, ms in v) / len(v):.0f} | {'**yes**' if b == chosen else ''} |")
    (folder / "summary.md").write_text("\n".join(out) + "\n")
    print("\n".join(out))


if __name__ == "__main__":
    main()
