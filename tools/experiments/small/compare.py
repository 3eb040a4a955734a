"""The one-step errors of a candidate beside the default's, cell by cell, from two tables
of `oswm experiment context-size` (the OSWM column), as a markdown table with the ratio.

Usage: python3 tools/experiments/small/compare.py CANDIDATE.md DEFAULT.md [TITLE]
"""

import re
import sys


def oswm_column(path):
    cells = {}
    for line in open(path, encoding="utf-8"):
        m = re.match(r"\| (\S+) \| (\d+) \| ([0-9.e+-]+) \|", line)
        if m:
            cells[(m.group(1), int(m.group(2)))] = float(m.group(3))
    return cells


def main():
    candidate, default = oswm_column(sys.argv[1]), oswm_column(sys.argv[2])
    title = sys.argv[3] if len(sys.argv) > 3 else "candidate against the default"
    rows = [k for k in candidate if k in default]
    print(f"# {title}\n")
    print("| env | context | candidate | default | ratio |")
    print("|---|---|---|---|---|")
    ratios = []
    for env, n in sorted(rows):
        c, d = candidate[(env, n)], default[(env, n)]
        ratios.append(c / d)
        print(f"| {env} | {n} | {c:.2e} | {d:.2e} | {c / d:.2f} |")
    within = sum(r <= 2.0 for r in ratios)
    print(f"\nWithin 2x of the default in {within} of {len(ratios)} cells; worst {max(ratios):.2f}x.")


if __name__ == "__main__":
    main()
