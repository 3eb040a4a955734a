"""Auto's rule against the best fixed basis of each cell, on the selection seeds: for the
auto tables under ROOT/selection/seed-*/context-size-auto/ (the rule of the code that
wrote them) and under each RULE folder given (RULE/seed-*/context-size-auto/, written by
`oswm experiment context-size --baseline auto --ensemble 0 --seed SEED` with a candidate
rule), the cells more than 10 % worse than the best of none / linear / quadratic (from
ROOT's fixed-basis tables), the geometric mean ratio and the worst. Standard library only.
Usage: python3 tools/experiments/baseline/compare_rules.py ROOT [RULE ...] [--cells]
"""

import pathlib
import statistics
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import summarise  # noqa: E402


def ratios(root, rule, show):
    out = []
    for seed in sorted((root / "selection").glob("seed-*")):
        fixed, _ = summarise.oswm(seed)
        auto, bases = summarise.oswm(rule / seed.name if rule != root else seed)
        for key, v in sorted(fixed.items()):
            if "auto" not in auto.get(key, {}) or not all(m in v for m in summarise.MODES[:3]):
                continue
            r = auto[key]["auto"] / min(v[m] for m in summarise.MODES[:3])
            out.append(r)
            if show and r > 1.1:
                print(f"  {seed.name} {key[0]} {key[1]}: {r:.2f}x ({bases.get(key)})")
    return out


def main():
    args = [a for a in sys.argv[1:] if a != "--cells"]
    show = "--cells" in sys.argv
    root = pathlib.Path(args[0])
    print("rule | cells | over 1.1x | geometric mean | worst")
    for rule in [root] + [pathlib.Path(a) for a in args[1:]]:
        r = ratios(root, rule, show)
        name = "as written in ROOT/selection" if rule == root else str(rule)
        print(f"{name} | {len(r)} | {sum(x > 1.1 for x in r)} | "
              f"{statistics.geometric_mean(r):.3f} | {max(r):.2f}")


if __name__ == "__main__":
    main()
