"""What the planning summarisers share: `oswm plan`'s lines read into runs per
environment and candidate, and the written choice among candidates (the highest mean
real return over the planning seeds, a tie within 1 % of the return's range over the
candidates going to the preferred one), and the selection table's rows. Standard library
only; imported by summarise-selection.py, summarise-baseline.py and summarise-planner.py.
"""

import collections
import pathlib

# The share of the candidates' range of mean returns within which two count as tied.
TIE_BAND = 0.01


def read_runs(paths, line, candidate):
    """{env: {candidate: [(seed, return, ms), ...]}} from the lines of `paths` that the
    regex `line` matches (named groups env, seed, ret, ms); `candidate(match)` names the
    candidate a line measured. Candidates keep the order they first appear in."""
    runs = collections.defaultdict(collections.OrderedDict)
    for path in paths:
        for text in pathlib.Path(path).read_text().splitlines():
            m = line.match(text)
            if m:
                runs[m["env"]].setdefault(candidate(m), []).append(
                    (int(m["seed"]), float(m["ret"]), float(m["ms"])))
    return runs


def mean_return(v):
    return sum(r for _, r, _ in v) / len(v)


def choose(candidates, prefer):
    """The candidate with the highest mean return, or among those within the tie band of
    it the one with the lowest `prefer(candidate)`."""
    means = {k: mean_return(v) for k, v in candidates.items()}
    spread = max(means.values()) - min(means.values())
    best = max(means.values())
    return min((k for k, m in means.items() if m >= best - TIE_BAND * spread), key=prefer)


def row(cells, v, chosen):
    """One table row: the leading `cells`, then the seeds, the returns, their mean, the
    mean ms a control step and whether it is the choice."""
    return (f"| {' | '.join(cells)} | {', '.join(str(s) for s, _, _ in v)} | "
            f"{' / '.join(f'{r:.1f}' for _, r, _ in v)} | {mean_return(v):.1f} | "
            f"{sum(ms for _, _, ms in v) / len(v):.0f} | {'**yes**' if chosen else ''} |")


def write(folder, lines):
    """Writes `lines` to FOLDER/summary.md and prints them."""
    text = "\n".join(lines) + "\n"
    (pathlib.Path(folder) / "summary.md").write_text(text)
    print(text, end="")
