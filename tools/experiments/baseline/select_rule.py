"""How auto's rule was chosen: replays candidate rules (one basis for every output) on the
selection seeds' tables, from the cross-validated block errors that the auto tables
record (`bash tools/experiments/baseline/run-context-size.sh SEED`, seeds 100-103) and each fixed
basis's test error. Prints, per rule, the cells more than 10 % worse than the best fixed
basis, the worst cell's ratio and the geometric mean ratio. Standard library only.
Usage: python3 tools/experiments/baseline/select_rule.py [ROOT]
  ROOT: the folder whose selection/seed-*/ the tables are in (default results/baseline,
  the previous default's; the current default's: results/default-residual/baseline).
"""

import math
import pathlib
import re
import statistics
import sys

HERE = (pathlib.Path(sys.argv[1]) if len(sys.argv) > 1
        else pathlib.Path(__file__).resolve().parents[3] / "results" / "baseline")
MODES = ["none", "linear", "quadratic"]


def cells():
    out = []
    for root in sorted((HERE / "selection").glob("seed-*")):
        test, folds = {}, {}
        for mode in MODES + ["auto"]:
            for line in (root / f"context-size-{mode}" / "context_size.md").read_text().splitlines():
                c = [x.strip() for x in line.split("|")]
                if not (len(c) > 4 and c[2].isdigit()):
                    continue
                try:
                    err = float(c[3])
                except ValueError:
                    continue
                key = (c[1], int(c[2]))
                if mode != "auto":
                    test.setdefault(key, {})[mode] = err
                    continue
                m = re.search(r"\(terms \d+ / \d+; (.*)\)", c[11]) if len(c) > 11 else None
                if m:
                    folds[key] = [
                        [float(v) if v.strip() != "-" else math.inf for v in f.split(":")[1].split("/")]
                        for f in m.group(1).split(";")
                    ]
        out += [(root.name, k, test[k], folds[k]) for k in test if k in folds]
    return out


def aggregate(folds, kind):
    per_basis = [[f[b] for f in folds] for b in range(3)]
    if kind == "mean":
        return [sum(v) / len(v) for v in per_basis]
    return [statistics.median(v) for v in per_basis]


def choose(folds, kind, quadratic_ratio, linear_ratio, min_folds):
    n, l, q = aggregate(folds, kind)
    best, err = "none", n
    if l < linear_ratio * err:
        best, err = "linear", l
    if len(folds) >= min_folds and q < quadratic_ratio * err:
        best = "quadratic"
    return best


def main():
    data = cells()
    print(f"{len(data)} cells")
    print("aggregate | quadratic ratio | linear ratio | min blocks for quadratic | cells > 1.1x | worst | geometric mean")
    for kind in ["mean", "median"]:
        for qr in [1.0, 0.8, 0.5]:
            for lr in [1.0, 0.8]:
                for mf in [0, 3, 4, 5]:
                    r = [t[choose(f, kind, qr, lr, mf)] / min(t.values()) for _, _, t, f in data]
                    print(f"{kind} | {qr} | {lr} | {mf} | {sum(x > 1.1 for x in r)} | {max(r):.2f} | "
                          f"{statistics.geometric_mean(r):.3f}")


if __name__ == "__main__":
    main()
