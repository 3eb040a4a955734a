"""Small-model candidates side by side on the selection seeds: for each NAME, its cells
within 2x of the default's one-step error, the geometric mean and the worst of the
ratios, over FOLDER/compare-seed-SEED[-NAME].md (run.sh's tables; NAME small has no
suffix); then each cell's one-step error, the geometric mean over the seeds, per
candidate; then each environment's geometric mean of the ratios. Writes FOLDER/summary.md
and prints it.

Usage: python3 tools/experiments/small/select.py FOLDER "100 101 102" NAME [NAME...]
"""

import math
import pathlib
import re
import sys

RATIO = re.compile(r"\| (\S+) \| (\d+) \| ([0-9.e+-]+) \| ([0-9.e+-]+) \| ([0-9.]+) \|$")


def cells(folder, seeds, name):
    """[((env, rows), candidate's error, ratio to the default's), ...] over the seeds."""
    suffix = "" if name == "small" else f"-{name}"
    out = []
    for seed in seeds:
        for line in (folder / f"compare-seed-{seed}{suffix}.md").read_text().splitlines():
            m = RATIO.match(line)
            if m:
                err, ratio = float(m.group(3)), float(m.group(5))
                # A ratio printed as 0.00 (the default far worse) is taken from the errors.
                if ratio == 0:
                    ratio = err / float(m.group(4))
                out.append(((m.group(1), int(m.group(2))), err, ratio))
    return out


def geometric_mean(v):
    return math.exp(sum(math.log(x) for x in v) / len(v))


def main():
    folder, seeds, names = pathlib.Path(sys.argv[1]), sys.argv[2].split(), sys.argv[3:]
    lines = [f"# Small-model candidates against the default, seeds {', '.join(seeds)}\n",
             "One-step normalised MSE of each candidate over the default's, cell by cell "
             "(six environments, 50 / 200 / 1,000 transitions; `run.sh`'s tables).\n",
             "| candidate | cells | within 2x | geometric mean | worst |", "|---|---|---|---|---|"]
    by_name = {name: cells(folder, seeds, name) for name in names}
    for name, c in by_name.items():
        r = [ratio for _, _, ratio in c]
        lines.append(f"| {name} | {len(r)} | {sum(x <= 2 for x in r)} | "
                     f"{geometric_mean(r):.3f} | {max(r):.2f} |")
    lines += ["", "Each cell's one-step error, geometric mean over the seeds:", "",
              f"| env | transitions | {' | '.join(names)} |",
              f"|---|---|{'---|' * len(names)}"]
    keys = sorted({k for c in by_name.values() for k, _, _ in c})
    for env, rows in keys:
        errs = [geometric_mean([e for k, e, _ in by_name[n] if k == (env, rows)]) for n in names]
        lines.append(f"| {env} | {rows} | {' | '.join(f'{e:.2e}' for e in errs)} |")
    lines += ["", "Each environment's geometric mean of the ratios over its cells (sizes and seeds), "
              "and its cells within 2x:", "",
              f"| env | {' | '.join(names)} |", f"|---|{'---|' * len(names)}"]
    for env in sorted({k[0] for k in keys}):
        row = []
        for n in names:
            r = [ratio for k, _, ratio in by_name[n] if k[0] == env]
            row.append(f"{geometric_mean(r):.2f} ({sum(x <= 2 for x in r)} of {len(r)})")
        lines.append(f"| {env} | {' | '.join(row)} |")
    text = "\n".join(lines) + "\n"
    (folder / "summary.md").write_text(text)
    print(text, end="")


if __name__ == "__main__":
    main()
