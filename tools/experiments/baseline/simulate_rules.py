"""Auto's rule judged again from what it chose by, without encoding anything: for each
selection seed, the held-out blocks' errors that `oswm experiment context-size --baseline
auto` wrote (RULE/seed-*/context-size-auto/auto_scores.csv), a candidate rule's choice
per cell, and that choice's error on the test transitions, read from the fixed bases'
tables (ROOT/selection/seed-*/context-size-{none,linear,quadratic}/) or, for the
candidate mixture, from RULE's auto table where the engine's rule took it too (else the
cell is counted unknown). A rule is its thresholds (the engine's: linear under 1.0 of
none's median block error, quadratic under 0.5 of the kept one's on 4 blocks or more)
and the margin by which the mixture's median must beat the single basis's (the engine's:
1.0, any better). First checks that the engine's thresholds give, in every cell, the
bases RULE's auto table names (the simulation is the engine's rule, or it says where
not). Standard library only.

Usage: python3 tools/experiments/baseline/simulate_rules.py ROOT RULE [--cells LIN QUAD BLOCKS MIX]
"""

import collections
import csv
import itertools
import math
import pathlib
import statistics
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import summarise  # noqa: E402

BASES = ["none", "linear", "quadratic"]
FLOOR = 1e-12  # the engine's AUTO_ERROR_FLOOR
# Two medians this close count as equal: the engine's logarithms (libm) and Python's
# differ in the last bits, and a mixture that changes only an output fitted to zero
# error predicts exactly what the single basis does.
TIE = 1e-12
ENGINE = dict(linear=1.0, quadratic=0.5, folds=4, mixture=1.0)


def geometric_mean(v):
    if any(not math.isfinite(x) for x in v):
        return math.inf
    return math.exp(sum(math.log(max(x, FLOOR)) for x in v) / len(v))


def scores(path):
    """{(env, n): (blocks, mixture)}: blocks a list of [output][basis] errors, mixture the
    per-block mixture errors or None."""
    cells = collections.OrderedDict()
    with open(path) as f:
        for r in csv.DictReader(f):
            key = (r["env"], int(r["context"]))
            blocks, mixture = cells.setdefault(key, ([], []))
            k = int(r["block"])
            if k == len(blocks):
                blocks.append([])
                if r["mixture"]:
                    mixture.append(float(r["mixture"]))
            blocks[k].append([float(r[b]) for b in BASES])
    return {k: (b, m or None) for k, (b, m) in cells.items()}


def pick(blocks, error, rule, n=0):
    """The engine's `BasisScores::pick` on `error(block, basis index)`; a rule with
    `large` and `quadratic_large` takes the latter as quadratic's ratio in contexts of
    `large` rows or more (`n`)."""
    if not blocks:
        return "none"
    med = lambda k: statistics.median(error(b, k) for b in blocks)
    basis, err = "none", med(0)
    if med(1) < rule["linear"] * err:
        basis, err = "linear", med(1)
    quadratic = rule["quadratic"]
    if n >= rule.get("large", math.inf):
        quadratic = rule["quadratic_large"]
    if len(blocks) >= rule["folds"] and med(2) < quadratic * err:
        basis = "quadratic"
    return basis


def choice(blocks, mixture, rule, n=0):
    """(bases per output, whether the mixture was taken) as `BasisScores::choice`, for a
    context of `n` rows."""
    outputs = len(blocks[0]) if blocks else 0
    uniform = pick(blocks, lambda b, k: geometric_mean([e[k] for e in b]), rule, n)
    per_output = [pick(blocks, lambda b, k, j=j: b[j][k], rule, n) for j in range(outputs)]
    if mixture is None or len(set(per_output)) == 1:
        return [uniform] * max(outputs, 1), False
    k = BASES.index(uniform)
    single = statistics.median(geometric_mean([e[k] for e in b]) for b in blocks)
    if statistics.median(mixture) < rule["mixture"] * single * (1 - TIE):
        return per_output, True
    return [uniform] * outputs, False


def name(bases):
    return bases[0] if len(set(bases)) == 1 else ",".join(bases)


def judge(root, rule_dir, rule, check=False, show=False):
    """Ratios to the best fixed basis per cell, cells over 1.1x, unknown cells; with
    `show`, prints each cell over 1.1x."""
    ratios, unknown, mismatches = [], 0, []
    for seed in sorted((root / "selection").glob("seed-*")):
        fixed, _ = summarise.oswm(seed)
        auto, auto_bases = summarise.oswm(rule_dir / seed.name)
        path = rule_dir / seed.name / "context-size-auto" / "auto_scores.csv"
        if not path.exists():
            continue
        for key, (blocks, mixture) in scores(path).items():
            bases, mixed = choice(blocks, mixture, rule, key[1])
            if check and name(bases) != auto_bases.get(key):
                mismatches.append((seed.name, key, name(bases), auto_bases.get(key)))
            best = min(fixed[key][b] for b in BASES)
            if mixed:
                if auto_bases.get(key) != name(bases):
                    unknown += 1
                    continue
                err = auto[key]["auto"]
            else:
                err = fixed[key][bases[0]]
            ratios.append(err / best)
            if show and err / best > 1.1:
                print(f"  {seed.name} {key[0]} {key[1]}: {err / best:.2f}x ({name(bases)})")
    return ratios, unknown, mismatches


def ranking(root, rule_dir):
    """What no threshold can fix: the cells where the basis with the lowest median block
    error (no margins) is over 1.1x the best fixed basis on the test transitions, and the
    cells where two bases are within 1.1x of the best there."""
    cells = wrong = two = 0
    for seed in sorted((root / "selection").glob("seed-*")):
        fixed, _ = summarise.oswm(seed)
        path = rule_dir / seed.name / "context-size-auto" / "auto_scores.csv"
        if not path.exists():
            continue
        for key, (blocks, _) in scores(path).items():
            if not blocks:
                continue
            test = [fixed[key][b] for b in BASES]
            cv = [statistics.median(geometric_mean([e[k] for e in b]) for b in blocks)
                  for k in range(len(BASES))]
            cells += 1
            wrong += test[cv.index(min(cv))] > 1.1 * min(test)
            two += sorted(test)[1] <= 1.1 * min(test)
    return cells, wrong, two


def main():
    root, rule_dir = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
    if "--cells" in sys.argv:
        lin, quad, folds, mix = sys.argv[sys.argv.index("--cells") + 1:][:4]
        rule = dict(linear=float(lin), quadratic=float(quad), folds=int(folds), mixture=float(mix))
        judge(root, rule_dir, rule, show=True)
        return
    _, _, mismatches = judge(root, rule_dir, ENGINE, check=True)
    for m in mismatches:
        print("not the engine's choice:", m)
    print("linear | quadratic | blocks for quadratic | mixture margin | cells | over 1.1x | "
          "unknown | geometric mean | worst")
    for lin, quad, folds, mix in itertools.product(
            [1.0, 0.8], [0.5, 0.8, 0.9], [3, 4], [1.0, 0.8, 0.5, 0.0]):
        rule = dict(linear=lin, quadratic=quad, folds=folds, mixture=mix)
        r, unknown, _ = judge(root, rule_dir, rule)
        mark = " (the engine's)" if rule == ENGINE else ""
        print(f"{lin} | {quad} | {folds} | {mix}{mark} | {len(r)} | {sum(x > 1.1 for x in r)} | "
              f"{unknown} | {statistics.geometric_mean(r):.3f} | {max(r):.2f}")
    cells, wrong, two = ranking(root, rule_dir)
    print(f"\nthe lowest median block error alone (no margins): over 1.1x the best fixed basis in "
          f"{wrong} of {cells} cells; two bases within 1.1x of the best in {two}")
    # Long contexts judge each block on hundreds of rows: does quadratic need its margin there?
    print("\nthe engine's rule with quadratic's ratio changed in contexts of N rows or more\n")
    print("N | quadratic ratio there | cells | over 1.1x | unknown | geometric mean | worst")
    for large, q in itertools.product([200, 500, 1000], [0.7, 0.8, 0.9, 1.0]):
        r, unknown, _ = judge(root, rule_dir, dict(ENGINE, large=large, quadratic_large=q))
        print(f"{large} | {q} | {len(r)} | {sum(x > 1.1 for x in r)} | {unknown} | "
              f"{statistics.geometric_mean(r):.3f} | {max(r):.2f}")


if __name__ == "__main__":
    main()
