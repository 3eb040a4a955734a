"""Small-model candidates side by side on the selection seeds: for each NAME, its cells
within 2x of the default's one-step error, the geometric mean and the worst of the
ratios, over FOLDER/compare-seed-SEED[-NAME].md (run.sh's tables; NAME small has no
suffix). Writes FOLDER/summary.md and prints it.

Usage: python3 tools/experiments/small/select.py FOLDER "100 101 102" NAME [NAME...]
"""

import math
import pathlib
import re
import sys

RATIO = re.compile(r"\| (\S+) \| (\d+) \| [0-9.e+-]+ \| [0-9.e+-]+ \| ([0-9.]+) \|$")


def ratios(folder, seeds, name):
    suffix = "" if name == "small" else f"-{name}"
    out = []
    for seed in seeds:
        for line in (folder / f"compare-seed-{seed}{suffix}.md").read_text().splitlines():
            m = RATIO.match(line)
            if m:
                out.append(float(m.group(3)))
    return out


def main():
    folder, seeds, names = pathlib.Path(sys.argv[1]), sys.argv[2].split(), sys.argv[3:]
    lines = [f"# Small-model candidates against the default, seeds {', '.join(seeds)}\n",
             "One-step normalised MSE of each candidate over the default's, cell by cell "
             "(six environments, 50 / 200 / 1,000 transitions; `run.sh`'s tables).\n",
             "| candidate | cells | within 2x | geometric mean | worst |", "|---|---|---|---|---|"]
    for name in names:
        r = ratios(folder, seeds, name)
        gm = math.exp(sum(math.log(x) for x in r) / len(r))
        lines.append(f"| {name} | {len(r)} | {sum(x <= 2 for x in r)} | {gm:.3f} | {max(r):.2f} |")
    text = "\n".join(lines) + "\n"
    (folder / "summary.md").write_text(text)
    print(text, end="")


if __name__ == "__main__":
    main()
