"""Mean ± std over seeds of the evaluation figures of groups of runs.

    python3 summarize.py NAME=DIR1,DIR2,... [NAME=...]

Each DIR holds `eval.json` (from `pfg eval`) and `log.csv` (from `pfg train`). Prints one
markdown row per group: falls (pose), position / rotation closer, position / rotation p60,
LVTE, AVTE, falls (velocity), IK solution rate, and the training time (Σ sim + update seconds).
"""
import csv
import json
import statistics
import sys
from pathlib import Path


def stats(values, fmt):
    # eval.json writes an infinite error (more than 40 % falls) or a NaN as null.
    values = [float("inf") if v is None else v for v in values]
    if any(v != v or v == float("inf") for v in values):
        return "∞"
    m = statistics.mean(values)
    s = statistics.stdev(values) if len(values) > 1 else 0.0
    return f"{m:{fmt}} ± {s:{fmt}}"


def main():
    print("| runs | seeds | falls (pose) | pos. closer | rot. closer | pos. p60 [m] | rot. p60 [rad] "
          "| LVTE [m/s] | AVTE [rad/s] | falls (vel.) | IK solution rate | train [s] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for arg in sys.argv[1:]:
        name, dirs = arg.split("=", 1)
        rows = []
        for d in dirs.split(","):
            e = json.load(open(Path(d) / "eval.json"))[0]
            with open(Path(d) / "log.csv") as f:
                log = list(csv.DictReader(f))
            train = sum(float(r["sim_seconds"]) + float(r["update_seconds"]) for r in log)
            p, v = e["pose"], e["velocity"]
            rows.append({
                "falls": p["falls"], "pc": 100 * p["position_closer_fraction"],
                "rc": 100 * p["rotation_closer_fraction"], "pp": p["position_p60"],
                "rp": p["rotation_p60"], "lv": v["lvte_mean"], "av": v["avte_mean"],
                "vf": v["falls"], "ik": p["ik_solution_rate"], "t": train,
            })
        col = lambda k: [r[k] for r in rows]
        print(f"| {name} | {len(rows)} | {stats(col('falls'), '.1f')} | {stats(col('pc'), '.1f')} % "
              f"| {stats(col('rc'), '.1f')} % | {stats(col('pp'), '.3f')} | {stats(col('rp'), '.2f')} "
              f"| {stats(col('lv'), '.3f')} | {stats(col('av'), '.3f')} | {stats(col('vf'), '.1f')} "
              f"| {stats(col('ik'), '.3f')} | {stats(col('t'), '.0f')} |")


if __name__ == "__main__":
    main()
