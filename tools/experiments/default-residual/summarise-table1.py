"""Joins the per-environment Table 1 runs of run-table1.sh
(FOLDER/ENV/table1.md, FOLDER results/default-residual/table1 unless given) into one
table, FOLDER/summary.md, in the paper's order, with each seed's OSWM-PPO line from the
runs' logs. Standard library only.
Usage: python3 tools/experiments/default-residual/summarise-table1.py [FOLDER]
"""

import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parents[3] / "results" / "default-residual" / "table1"
if len(sys.argv) > 1:
    ROOT = pathlib.Path(sys.argv[1]).resolve()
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
    baseline = ROOT.name.removeprefix("table1-") if ROOT.name.startswith("table1-") else None
    title = "# Table 1 with the default model" + (
        f" under `--baseline {baseline}`" if baseline else "")
    command = (f"BASELINE={baseline} " if baseline else "") + "bash " \
        "tools/experiments/default-residual/run-table1.sh"
    out = [title, "",
           f"`{command}`, seeds 0-2, mean ± std over "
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
