"""Summarises the closed-form baseline's one-step tables into results/baseline/summary.md.

Reads the tables of `bash tools/experiments/baseline/run-context-size.sh SEED` (the OSWM column
under each of --baseline none / linear / quadratic / auto) and, for seed 0, the least
squares and MLP ensemble columns of results/context-size/context_size.md (the same
contexts and test sets: `oswm experiment context-size`, seed 0). Standard library only.
Usage: python3 tools/experiments/baseline/summarise.py [ROOT]
  ROOT: where the tables are and summary.md goes (default results/baseline, the previous
  default's; the current default's: results/default-residual/baseline).
"""

import pathlib
import re
import statistics
import sys

RESULTS = pathlib.Path(__file__).resolve().parents[3] / "results"
HERE = pathlib.Path(sys.argv[1]).resolve() if len(sys.argv) > 1 else RESULTS / "baseline"
MODES = ["none", "linear", "quadratic", "auto"]


def number(text):
    try:
        return float(text)
    except ValueError:
        return None


def table(path):
    """{(env, n): cells} of one context_size.md."""
    rows = {}
    for line in path.read_text().splitlines():
        c = [x.strip() for x in line.split("|")]
        if len(c) > 4 and c[2].isdigit() and number(c[3]) is not None:
            rows[(c[1], int(c[2]))] = c
    return rows


def oswm(root):
    """{(env, n): {mode: error}} and {(env, n): auto's bases} under `root`."""
    errors, bases = {}, {}
    for mode in MODES:
        path = root / f"context-size-{mode}" / "context_size.md"
        if not path.exists():
            continue
        for key, c in table(path).items():
            errors.setdefault(key, {})[mode] = float(c[3])
            if mode == "auto" and len(c) > 11:
                bases[key] = c[11].split(" (")[0]
    return errors, bases


def loops():
    """The solve and plan sections, from results/baseline/solve-*.txt and plan-*.txt."""
    out = ["", "## oswm solve CartPole-v0 (`bash tools/experiments/baseline/run-solve.sh`)", "",
           "| baseline | seeds | best checkpoint | mean ± sd | last checkpoint | mean ± sd |",
           "|---|---|---|---|---|---|"]
    for path in sorted(HERE.glob("solve-cartpole-*.txt")):
        rows = [re.search(r"seed (\d+):.*episodes: ([-\d.]+) \(the last checkpoint: ([-\d.]+)\)", l)
                for l in path.read_text().splitlines()]
        rows = [r.groups() for r in rows if r]
        best, last = [float(r[1]) for r in rows], [float(r[2]) for r in rows]
        sd = lambda v: statistics.stdev(v) if len(v) > 1 else 0.0
        out.append(f"| {path.stem[len('solve-cartpole-'):]} | {rows[0][0]}-{rows[-1][0]} | "
                   + " / ".join(f"{v:.1f}" for v in best) + f" | {statistics.mean(best):.1f} ± {sd(best):.1f} | "
                   + " / ".join(f"{v:.1f}" for v in last) + f" | {statistics.mean(last):.1f} ± {sd(last):.1f} |")
    out += ["", "## oswm plan ENV, one episode on each seed (`bash tools/experiments/baseline/run-plan.sh ENV BASELINE`)", "",
            "| env | baseline | objective | seeds | real return | mean | ms a control step (shared host) |",
            "|---|---|---|---|---|---|---|"]
    for path in sorted(HERE.glob("plan-*.txt")):
        env, baseline = path.stem[len("plan-"):].rsplit("-", 1)
        by = {}
        for line in path.read_text().splitlines():
            m = re.search(r"objective (\w+): \S+ seed (\d+):.*real return ([-\d.]+) .* ([\d.]+) ms per", line)
            if m:
                by.setdefault(m.group(1), []).append((m.group(2), float(m.group(3)), float(m.group(4))))
        for objective, runs in by.items():
            returns = [r[1] for r in runs]
            ms = statistics.mean(r[2] for r in runs)
            out.append(f"| {env} | {baseline} | {objective} | {runs[0][0]}-{runs[-1][0]} | "
                       + " / ".join(f"{v:.1f}" for v in returns)
                       + f" | {statistics.mean(returns):.1f} | {ms:.0f} |")
    return out


def main():
    out = ["# The closed-form baseline: one-step error of the shipped default model", ""]
    errors, bases = oswm(HERE)
    reference = table(RESULTS / "context-size" / "context_size.md")
    out += [
        "Normalised one-step MSE on 500 random-action test transitions, contexts of random "
        "actions (episodes cut at 50 steps), seed 0: the reported seed, run once after "
        "auto's rule was chosen on seeds 100-103. OSWM columns from "
        "`bash tools/experiments/baseline/run-context-size.sh 0`; least squares and the 5-MLP "
        "ensembles from `oswm experiment context-size` (results/context-size/). Bold: the "
        "best of the row. `auto` names the bases it chose (one per output where they "
        "differ: the state dimensions, then the reward).",
        "",
        "| env | context | none | linear | quadratic | auto | auto chose | least squares "
        "| MLP ensemble (next state) | MLP ensemble (delta) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    below = {}
    worse = []
    for key in sorted(errors, key=lambda k: (list(dict.fromkeys(e for e, _ in errors)).index(k[0]), k[1])):
        e = errors[key]
        ref = reference.get(key)
        ls, mlp_ns, mlp_d = (number(ref[5]), number(ref[6]), number(ref[7])) if ref else (None,) * 3
        values = [e.get(m) for m in MODES] + [ls, mlp_ns, mlp_d]
        best = min(v for v in values if v is not None)

        def cell(v):
            if v is None:
                return "-"
            s = f"{v:.2e}"
            return f"**{s}**" if v == best else s

        cells = [cell(e.get(m)) for m in MODES]
        out.append(
            f"| {key[0]} | {key[1]} | " + " | ".join(cells) + f" | {bases.get(key, '-')} | "
            + " | ".join(cell(v) for v in (ls, mlp_ns, mlp_d)) + " |"
        )
        if "auto" in e and mlp_d is not None:
            below.setdefault(key[1], [0, 0])
            below[key[1]][0] += e["auto"] < mlp_d
            below[key[1]][1] += 1
        fixed = [e[m] for m in MODES[:3] if m in e]
        if "auto" in e and fixed:
            worse.append((e["auto"] / min(fixed), key))
    out += ["", "Auto below the delta MLP ensemble, per context size: " + ", ".join(
        f"{n}: {b} of {t}" for n, (b, t) in sorted(below.items())) + "."]
    if worse:
        ratios = [r for r, _ in worse]
        over = [f"{k[0]} {k[1]} ({r:.1f}x)" for r, k in sorted(worse, reverse=True) if r > 1.1]
        out += ["", f"Auto against the best fixed basis of each cell: geometric mean "
                f"{statistics.geometric_mean(ratios):.2f}x, worst {max(ratios):.1f}x; more "
                f"than 10 % worse in {len(over)} of {len(ratios)} cells: " + (", ".join(over) or "none") + "."]
    out += ["", "## Selection seeds (where auto's rule was chosen)", "",
            "Each baseline's error over the best fixed basis of the cell: geometric mean over "
            "the cells (worst cell).", "",
            "| seed | cells | none | linear | quadratic | auto | auto's cells over 1.1x |",
            "|---|---|---|---|---|---|---|"]
    pooled = {m: [] for m in MODES}
    for root in sorted((HERE / "selection").glob("seed-*")):
        e, _ = oswm(root)
        full = [v for v in e.values() if len(v) == 4]
        if not full:
            continue
        ratios = {m: [v[m] / min(v[k] for k in MODES[:3]) for v in full] for m in MODES}
        for m in MODES:
            pooled[m] += ratios[m]
        cells = " | ".join(f"{statistics.geometric_mean(r):.2f} ({max(r):.1f})" for r in ratios.values())
        out.append(f"| {root.name[5:]} | {len(full)} | {cells} | {sum(r > 1.1 for r in ratios['auto'])} |")
    if pooled["auto"]:
        cells = " | ".join(f"{statistics.geometric_mean(r):.2f} ({max(r):.1f})" for r in pooled.values())
        out.append(f"| all | {len(pooled['auto'])} | {cells} | {sum(r > 1.1 for r in pooled['auto'])} |")
    out += loops()
    (HERE / "summary.md").write_text("\n".join(out) + "\n")
    print("\n".join(out))


if __name__ == "__main__":
    main()
