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


def pick(blocks, error, rule):
    """The engine's `BasisScores::pick` on `error(block, basis index)`."""
    if not blocks:
        return "none"
    med = lambda k: statistics.median(error(b, k) for b in blocks)
    basis, err = "none", med(0)
    if med(1) < rule["linear"] * err:
        basis, err = "linear", med(1)
    if len(blocks) >= rule["folds"] and med(2) < rule["quadratic"] * err:
        basis = "quadratic"
    return basis


def choice(blocks, mixture, rule):
    """(bases per output, whether the mixture was taken) as `BasisScores::choice`."""
    outputs = len(blocks[0]) if blocks else 0
    uniform = pick(blocks, lambda b, k: geometric_mean([e[k] for e in b]), rule)
    per_output = [pick(blocks, lambda b, k, j=j: b[j][k], rule) for j in range(outputs)]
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
            bases, mixed = choice(blocks, mixture, rule)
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


if __name__ == "__main__":
    main()
