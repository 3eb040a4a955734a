"""The planning defaults' selection table from results/planning/selection/ENV.txt (lines of
`oswm plan`): per environment, objective and horizon the mean real return over the
planning seeds and the mean time of a control step, and the choice: the highest mean
return, a tie (within 1 % of the return's range over the candidates) going to the
shorter horizon, the cheaper plan. Writes results/planning/selection/summary.md.

Usage: python3 tools/experiments/planning/summarise-selection.py
"""

import collections
import pathlib
import re

LINE = re.compile(
    r"(\S+) seed (\d+): cem H=(\d+) P=(\d+) I=(\d+) in OSWM, (\w+) objective: real return "
    r"(-?[0-9.]+) .*?, ([0-9.]+) ms per control step"
)


def main():
    folder = pathlib.Path("results/planning/selection")
    out = ["# `oswm plan`'s per-environment defaults: selection on planning seeds\n",
           "Small model, CEM P=100 I=3, one episode per seed "
           "(`bash tools/experiments/planning/select-defaults.sh`).\n",
           "| env | objective | horizon | seeds | returns | mean | ms a control step | chosen |",
           "|---|---|---|---|---|---|---|---|"]
    for path in sorted(folder.glob("*.txt")):
        runs = collections.defaultdict(list)
        for line in path.read_text().splitlines():
            m = LINE.match(line)
            if m:
                env, seed, h, _, _, obj, ret, ms = m.groups()
                runs[(obj, int(h))].append((int(seed), float(ret), float(ms)))
        if not runs:
            continue
        means = {k: sum(r for _, r, _ in v) / len(v) for k, v in runs.items()}
        spread = max(means.values()) - min(means.values())
        best = max(means.values())
        # Among the candidates within the tie band, the shortest horizon.
        chosen = min((k for k, m in means.items() if m >= best - 0.01 * spread),
                     key=lambda k: (k[1], k[0] != "Known"))
        for k in sorted(runs):
            v = runs[k]
            out.append(
                f"| {env} | {k[0].lower()} | {k[1]} | {', '.join(str(s) for s, _, _ in v)} | "
                f"{' / '.join(f'{r:.1f}' for _, r, _ in v)} | {means[k]:.1f} | "
                f"{sum(ms for _, _, ms in v) / len(v):.0f} | {'**yes**' if k == chosen else ''} |")
    (folder / "summary.md").write_text("\n".join(out) + "\n")
    print("\n".join(out))


if __name__ == "__main__":
    main()
