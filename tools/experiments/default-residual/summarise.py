"""The reported one-step table of the default (seed 0, `report.sh`) beside the previous
default's under `auto` with the rule of its time (each output on its own;
results/baseline/context-size-auto/) and the 5-MLP ensemble on delta targets fitted on the same contexts (results/context-size/: its column
does not depend on the model), with the cells where the default is below the ensemble
and the issue's goals. Writes results/default-residual/summary.md.

Usage: python3 tools/experiments/default-residual/summarise.py
"""

import re

ENVS = ["GridWorld", "SimpleEnv", "CartPole-v0", "MountainCar-v0", "Pendulum-v1", "Reacher-v4"]
SIZES = [50, 100, 200, 500, 1000]
# The goals: (env, transitions) -> the largest error allowed.
GOALS = {("CartPole-v0", 1000): 1e-7, ("MountainCar-v0", 1000): 5e-9, ("Pendulum-v1", 1000): 1e-4,
         ("CartPole-v0", 200): 2e-7, ("MountainCar-v0", 200): 1e-7, ("Pendulum-v1", 200): 2e-4}


def column(path, index):
    """{(env, n): value} of the summary rows' column `index` (2 = OSWM, 6 = delta MLP)."""
    out = {}
    for line in open(path, encoding="utf-8"):
        cells = [c.strip() for c in line.split("|")]
        if len(cells) > index and re.fullmatch(r"\d+", cells[2] if len(cells) > 2 else ""):
            try:
                out[(cells[1], int(cells[2]))] = float(cells[index + 1])
            except ValueError:
                pass
    return out


def main():
    new = column("results/default-residual/context-size-seed-0/context_size.md", 2)
    old = column("results/baseline/context-size-auto/context_size.md", 2)
    mlp = column("results/context-size/context_size.md", 6)
    lines = ["# The default (piece 5) on the one-step table, seed 0\n",
             "Normalised one-step MSE, 500 random-action test transitions, contexts of random "
             "actions (`bash tools/experiments/default-residual/report.sh MODEL onestep`); "
             "the previous default under `auto` with the rule of its time (each output on its "
             "own), and the 5-MLP ensemble (delta targets) fitted on the same contexts.\n",
             "| env | context | default | previous default | MLP ensemble (delta) | below the ensemble |",
             "|---|---|---|---|---|---|"]
    below = {n: 0 for n in SIZES}
    for env in ENVS:
        for n in SIZES:
            k = (env, n)
            if k not in new:
                continue
            b = k in mlp and new[k] < mlp[k]
            below[n] += b
            lines.append(f"| {env} | {n} | {new[k]:.2e} | {old.get(k, float('nan')):.2e} | "
                         f"{mlp.get(k, float('nan')):.2e} | {'yes' if b else ''} |")
    lines.append("")
    lines.append("Below the delta MLP ensemble: " + ", ".join(
        f"{below[n]} of 6 at {n}" for n in SIZES) + ".")
    lines.append("")
    lines.append("| goal | allowed | default | met |")
    lines.append("|---|---|---|---|")
    for (env, n), limit in GOALS.items():
        v = new[(env, n)]
        lines.append(f"| {env} at {n} | {limit:.0e} | {v:.2e} | {'yes' if v <= limit else 'no'} |")
    text = "\n".join(lines) + "\n"
    open("results/default-residual/summary.md", "w", encoding="utf-8").write(text)
    print(text)


if __name__ == "__main__":
    main()
