"""Joins the per-environment Table 1 runs of run-table1.sh
(results/default-residual/table1/ENV/table1.md) into one table,
results/default-residual/table1/summary.md, in the paper's order, with each seed's
OSWM-PPO line from the runs' logs. Standard library only.
Usage: python3 tools/experiments/default-residual/summarise-table1.py
"""

import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[3] / "results" / "default-residual" / "table1"
ORDER = ["GridWorld", "SimpleEnv", "CartPole-v0", "MountainCar-v0", "Pendulum-v1", "Reacher-v4"]
SEED = re.compile(r"^(\S+) seed (\d+): OSWM-PPO ([-\d.]+) \(best at step \d+; the last checkpoint "
                  r"([-\d.]+)\), PPO ([-\d.]+) .*the last checkpoint ([-\d.]+)\), random ([-\d.]+)")


def main():
    header, rows, seeds = None, [], []
    for env in ORDER:
        path = ROOT / env / "table1.md"
        if not path.exists():
            continue
        lines = [l for l in path.read_text().splitlines() if l.startswith("|")]
        header = header or lines[:2]
        rows += [l for l in lines[2:] if l.split("|")[1].strip() == env]
        for line in (ROOT / env / "log.txt").read_text().splitlines():
            m = SEED.match(line)
            if m:
                seeds.append(m.groups())
    out = ["# Table 1 with the default model", "",
           "`bash tools/experiments/default-residual/run-table1.sh`, seeds 0-2, mean ± std over "
           "the seeds; each environment's folder has its table, plot and log. Missing rows "
           "were not run.", ""]
    out += (header or []) + rows
    out += ["", "Per seed (OSWM-PPO best / last checkpoint, PPO on the real environment best / "
            "last, random):", "", "| env | seed | OSWM-PPO | last | PPO (real env) | last | random |",
            "|---|---|---|---|---|---|---|"]
    out += [f"| {' | '.join(s)} |" for s in seeds]
    (ROOT / "summary.md").write_text("\n".join(out) + "\n")
    print("\n".join(out))


if __name__ == "__main__":
    main()
