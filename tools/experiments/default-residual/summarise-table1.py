"""Joins the per-environment Table 1 runs of run-table1.sh
(FOLDER/ENV/table1.md, FOLDER results/default-residual/table1 unless given) into one
table, FOLDER/summary.md, in the paper's order, with each seed's OSWM-PPO line from the
runs' logs. An environment run a seed at a time (run-table1.sh with SEED, into
ENV/seed-N/) has its row made here from the seeds' logs: mean and sample standard deviation
of the logged values, which carry two decimals. Standard library only.
Usage: python3 tools/experiments/default-residual/summarise-table1.py [FOLDER]
"""

import pathlib
import re
import statistics
import sys

ROOT = pathlib.Path(__file__).resolve().parents[3] / "results" / "default-residual" / "table1"
if len(sys.argv) > 1:
    ROOT = pathlib.Path(sys.argv[1]).resolve()
ORDER = ["GridWorld", "SimpleEnv", "CartPole-v0", "MountainCar-v0", "Pendulum-v1", "Reacher-v4"]
SEED = re.compile(r"^(\S+) seed (\d+): OSWM-PPO ([-\d.]+) \(best at step \d+; the last checkpoint "
                  r"([-\d.]+)\), PPO ([-\d.]+) .*the last checkpoint ([-\d.]+)\), random ([-\d.]+)")
# The columns of a table row that the seed lines give (OSWM-PPO best and last, PPO on the
# real environment best and last, random), as (column, index in a seed line's groups).
FROM_SEEDS = [(1, 2), (2, 3), (7, 4), (8, 5), (9, 6)]


def seed_lines(log):
    return [m.groups() for m in map(SEED.match, log.read_text().splitlines()) if m]


def table(path):
    """The header (two lines) and the rows of a table1.md."""
    lines = [l for l in path.read_text().splitlines() if l.startswith("|")]
    return lines[:2], lines[2:]


def joined_row(env, folders):
    """ENV's row from its single-seed runs: the seeds' values joined, the other columns
    (the paper's, and those these runs leave empty) as the first seed's table has them."""
    _, rows = table(folders[0] / "table1.md")
    cells = rows[0].strip("|").split("|")
    seeds = [s for f in folders for s in seed_lines(f / "log.txt")]
    for column, group in FROM_SEEDS:
        values = [float(s[group]) for s in seeds]
        spread = statistics.stdev(values) if len(values) > 1 else 0.0
        cells[column] = f" {statistics.fmean(values):.1f} ± {spread:.1f} "
    return "|" + "|".join(cells) + "|", seeds


def main():
    header, rows, seeds, partial = None, [], [], []
    for env in ORDER:
        path = ROOT / env / "table1.md"
        if path.exists():
            head, lines = table(path)
            header = header or head
            rows += [l for l in lines if l.split("|")[1].strip() == env]
            seeds += seed_lines(ROOT / env / "log.txt")
            continue
        folders = sorted(p.parent for p in (ROOT / env).glob("seed-*/table1.md"))
        if folders:
            header = header or table(folders[0] / "table1.md")[0]
            row, env_seeds = joined_row(env, folders)
            rows.append(row)
            seeds += env_seeds
            ran = [s[1] for s in env_seeds]
            if ran != ["0", "1", "2"]:
                partial.append(f"{env}: seeds {', '.join(ran)} only (the others not run).")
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
    out += [""] + partial if partial else []
    out += ["", "Per seed (OSWM-PPO best / last checkpoint, PPO on the real environment best / "
            "last, random):", "", "| env | seed | OSWM-PPO | last | PPO (real env) | last | random |",
            "|---|---|---|---|---|---|---|"]
    out += [f"| {' | '.join(s)} |" for s in seeds]
    (ROOT / "summary.md").write_text("\n".join(out) + "\n")
    print("\n".join(out))


if __name__ == "__main__":
    main()
