#!/usr/bin/python3
"""What choosing on the truth would give on the Spachos sets. A yardstick, not a method.

Runs `landmarc evaluate --json` on every set under DATASETS/spachos with
every given algorithm and k = 1…8, and prints against exact LANDMARC (k = 4):

  the best configurations used on every set, ranked by their mean change
  over the sets (what a truth-free rule that picks one configuration could
  at best give), each with its worst set;
  the sets on which exact LANDMARC beats every configuration;
  the best configuration per set, chosen on that set's truth.

Usage: spachos_bounds.py --landmarc build/tools/landmarc --datasets ../shared/datasets
         [--algorithms landmarc,vire,...] [--top 5]
"""
import argparse
import json
import os
import subprocess
import sys

ALGORITHMS = "landmarc,vire,vire-offset,posterior,posterior-kalman,offline-rts,recommended"


def evaluate(landmarc, folder, algorithms):
    cmd = [landmarc, "evaluate", "--site", os.path.join(folder, "site.json"),
           "--readings", os.path.join(folder, "readings.csv"),
           "--truth", os.path.join(folder, "truth.csv"),
           "--algorithm", algorithms, "--k", "1,2,3,4,5,6,7,8", "--json"]
    r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if r.returncode != 0:
        sys.exit(f"spachos_bounds: {' '.join(cmd)} exited with {r.returncode}:\n{r.stderr}")
    out = {}
    for line in r.stdout.splitlines():
        row = json.loads(line)
        out[(row["algorithm"], row["k"])] = (row["mean_m"], row["p90_m"])
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--landmarc", required=True, help="the landmarc CLI")
    ap.add_argument("--datasets", required=True, help="folder holding spachos/<set>/")
    ap.add_argument("--algorithms", default=ALGORITHMS)
    ap.add_argument("--top", type=int, default=5)
    args = ap.parse_args()
    if args.algorithms.split(",")[0] != "landmarc":
        sys.exit("spachos_bounds: --algorithms must start with landmarc (the baseline)")
    root = os.path.join(args.datasets, "spachos")
    if not os.path.isdir(root):
        sys.exit(f"spachos_bounds: {root}: no such folder")
    sets = sorted(d for d in os.listdir(root) if os.path.isdir(os.path.join(root, d)))
    if not sets:
        sys.exit(f"spachos_bounds: {root}: no data set in it")
    figures = {s: evaluate(args.landmarc, os.path.join(root, s), args.algorithms) for s in sets}
    base = {s: figures[s][("landmarc", 4)] for s in sets}
    configs = sorted(figures[sets[0]])

    def change(s, c, i=0):
        return figures[s][c][i] / base[s][i] - 1

    ranked = sorted(configs, key=lambda c: sum(change(s, c) for s in sets) / len(sets))
    print(f"{len(configs)} configurations on {len(sets)} sets, against landmarc k = 4")
    print(f"{'configuration':28s} {'mean change':>12s} {'worst set, mean':>28s} {'worst p90':>10s}")
    for c in ranked[:args.top]:
        worst = max(sets, key=lambda s: change(s, c))
        print(f"{c[0] + ' k=' + str(c[1]):28s} {100 * sum(change(s, c) for s in sets) / len(sets):+11.1f}% "
              f"{worst:>19s} {100 * change(worst, c):+6.1f}% "
              f"{100 * max(change(s, c, 1) for s in sets):+9.1f}%")
    unbeaten = [s for s in sets if all(figures[s][c][0] >= base[s][0] - 1e-12 for c in configs)]
    print("sets where landmarc k = 4 beats every configuration:", ", ".join(unbeaten) or "none")
    best = {s: min(change(s, c) for c in configs) for s in sets}
    print(f"best configuration per set, chosen on its truth: mean change "
          f"{100 * sum(best.values()) / len(sets):+.1f}% "
          f"({', '.join(f'{s} {100 * v:+.0f}%' for s, v in best.items())})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
