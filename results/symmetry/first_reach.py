"""Env steps until a run's velocity-tracking reward first reaches a level.

Reads a run's terms.csv (per-iteration means over the episodes that ended) and log.csv
(env steps per iteration); the reward is smoothed as the mean over a trailing window of
logged iterations, so one lucky iteration does not count.

    python3 results/symmetry/first_reach.py RUN_DIR [RUN_DIR ...] [--level 0.4] [--window 50]
"""
import csv
import sys


def first_reach(run, level, window):
    terms = list(csv.DictReader(open(f"{run}/terms.csv")))
    steps = {int(r["iteration"]): int(r["env_steps"]) for r in csv.DictReader(open(f"{run}/log.csv"))}
    vals = []
    for r in terms:
        v = r.get("velocity_tracking_reward", "")
        if v in ("", "nan"):
            continue
        vals.append((int(r["iteration"]), float(v)))
        if len(vals) >= window:
            mean = sum(x for _, x in vals[-window:]) / window
            if mean >= level:
                it = vals[-1][0]
                return it, steps.get(it)
    return None, None


def main():
    args = sys.argv[1:]
    level, window = 0.4, 50
    if "--level" in args:
        i = args.index("--level")
        level = float(args[i + 1])
        del args[i : i + 2]
    if "--window" in args:
        i = args.index("--window")
        window = int(args[i + 1])
        del args[i : i + 2]
    for run in args:
        it, st = first_reach(run, level, window)
        print(f"{run}: " + ("never" if it is None else f"iteration {it}, {st} env steps"))


if __name__ == "__main__":
    main()
