"""Table 1's MPC columns from results/planning/table1-mpc/ENV.txt (`run-table1-mpc.sh`):
per environment the real return on seeds 0, 1 and 2 and their mean for OSWM-R-MPC with
the known cost (written for all six), with the model's own reward, and the 5-MLP
ensemble under the known cost, beside this model's OSWM-PPO (best and last checkpoint) and
PPO on the real environment from the same seeds' Table 1
(results/default-residual/table1/summary.md, `run-table1.sh`), and the paper's PPO on the
real environment and its OSWM-PPO. Writes results/planning/table1-mpc/summary.md.

Usage: python3 tools/experiments/planning/summarise-table1-mpc.py
"""

import pathlib
import re

ENVS = ["GridWorld", "SimpleEnv", "CartPole-v0", "MountainCar-v0", "Pendulum-v1", "Reacher-v4"]
# The paper's Table 1: (OSWM-PPO, PPO on the real environment).
PAPER = {"GridWorld": (5.2, 5.2), "SimpleEnv": (-4.7, -0.8), "CartPole-v0": (196.5, 200.0),
         "MountainCar-v0": (-200.0, -110.5), "Pendulum-v1": (-1185.4, -268.9),
         "Reacher-v4": (-10.2, -4.6)}
LINE = re.compile(r"(\S+) seed (\d+): (?:cem|mppi) H=(\d+) P=(\d+) I=(\d+)(?: \S+=\S+)* in (OSWM|fine-tuned OSWM|the MLP ensemble), "
                  r"(\w+) objective: real return (-?[0-9.]+) .*?, ([0-9.]+) ms per control step")


def ppo_columns(path):
    """{env: (OSWM-PPO, its last checkpoint, PPO on the real environment)}, the means of
    Table 1's summary as `summarise-table1.py` writes them ("-" where a row is missing)."""
    rows = {}
    if not path.exists():
        return rows
    header = None
    for line in path.read_text().splitlines():
        if not line.startswith("|"):
            if header is not None:
                break  # the first table with the columns ends here
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if header is None:
            if cells[0] == "env" and "OSWM-PPO" in cells:
                header = cells
        elif len(cells) == len(header) and cells[0] in ENVS:
            col = dict(zip(header, cells))
            rows[cells[0]] = tuple(col.get(k, "-").split(" ")[0]
                                   for k in ("OSWM-PPO", "OSWM-PPO, last checkpoint", "PPO (real env)"))
    return rows


def cell(runs):
    if not runs:
        return "-"
    returns = [r for _, r, _ in sorted(runs)]
    mean = sum(returns) / len(returns)
    return f"{' / '.join(f'{r:.1f}' for r in returns)} ({mean:.1f})"


def main():
    folder = pathlib.Path("results/planning/table1-mpc")
    ppo_rows = ppo_columns(pathlib.Path("results/default-residual/table1/summary.md"))
    out = ["# Table 1's MPC columns: `oswm plan ENV` with no flags, seeds 0 / 1 / 2 (mean)\n",
           "One episode a seed; the planner and baseline are each environment's defaults "
           "(CEM P=100 I=3, Pendulum-v1 MPPI; H=10, SimpleEnv 1, Reacher-v4 25 with P=200; for "
           "the known cost SimpleEnv quadratic, Reacher-v4 linear, for the model's reward "
           "CartPole-v0 and SimpleEnv quadratic, else the model's auto; SimpleEnv offset-free, "
           "correction 1; SimpleEnv and Reacher-v4 for both objectives, Pendulum-v1 for the known "
           "cost and GridWorld for the model's reward fine-tuned on the context first, 300 "
           "steps, Reacher-v4's known cost 1,000); "
           "the MLP ensemble "
           "plans for the known cost (`bash tools/experiments/planning/run-table1-mpc.sh`).\n",
           "OSWM-PPO (best / last checkpoint) and PPO on the real environment are this "
           "model's Table 1 on the same seeds (means; `results/default-residual/table1/`).\n",
           "| env | OSWM-R-MPC, known cost | OSWM-R-MPC, model's reward | MLP-ensemble-MPC | "
           "ms a control step (OSWM, known cost) | OSWM-PPO (best / last) | PPO (real env) | "
           "paper PPO (real env) | paper OSWM-PPO |",
           "|---|---|---|---|---|---|---|---|---|"]
    beat = {"known": 0, "model": 0}
    for env in ENVS:
        path = folder / f"{env}.txt"
        if not path.exists():
            continue
        runs = {"known": [], "model": [], "mlp": []}
        ms = []
        for line in path.read_text().splitlines():
            m = LINE.match(line)
            if not m:
                continue
            seed, where, objective = int(m.group(2)), m.group(6), m.group(7).lower()
            ret, t = float(m.group(8)), float(m.group(9))
            oswm = where.endswith("OSWM")
            key = objective if oswm else "mlp"
            runs[key].append((seed, ret, t))
            if oswm and objective == "known":
                ms.append(t)
        oswm_ppo, ppo = PAPER[env]
        best, last, real = ppo_rows.get(env, ("-", "-", "-"))
        ours = f"{best} / {last} | {real}"
        for k in ("known", "model"):
            if runs[k]:
                mean = sum(r for _, r, _ in runs[k]) / len(runs[k])
                # At the one decimal that `oswm plan` prints and the paper gives: a
                # float's last bit must not decide a tie.
                beat[k] += round(mean, 1) >= ppo
        out.append(f"| {env} | {cell(runs['known'])} | {cell(runs['model'])} | {cell(runs['mlp'])} | "
                   f"{min(ms):.0f}-{max(ms):.0f} | {ours} | {ppo} | {oswm_ppo} |" if ms
                   else f"| {env} | - | - | - | - | {ours} | {ppo} | {oswm_ppo} |")
    out.append("")
    out.append(f"At or above the paper's PPO on the real environment (mean over the seeds, "
               f"at one decimal): "
               f"{beat['known']} environments with the known cost, {beat['model']} with the model's reward.")
    text = "\n".join(out) + "\n"
    (folder / "summary.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
