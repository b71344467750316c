#!/usr/bin/python3
"""Locator throughput: LANDMARC's C++ core beside scikit-learn, one thread each.

Runs bench_locator (Google Benchmark) and, on the very same workloads that it
exports, scikit-learn's KNeighborsRegressor(n_neighbors=4, algorithm="brute",
weights=lambda d: 1/d**2), which computes the same estimate. Prints both
throughputs and their ratio, and checks that the answers agree first.

  tests/bench/compare_sklearn.py build/tests/bench/bench_locator
"""
import json
import os
import subprocess
import sys
import tempfile
import time

# One thread for every library, as for the C++ side.
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import numpy as np  # noqa: E402
from sklearn.neighbors import KNeighborsRegressor  # noqa: E402


def load(folder, name):
    with open(os.path.join(folder, name + ".shape")) as f:
        rows, cols = (int(v) for v in f.read().split())
    return np.fromfile(os.path.join(folder, name), dtype=np.float64).reshape(rows, cols)


def inverse_square(d):
    return 1.0 / d**2


def sklearn_rate(folder, prefix, repeats):
    refs = load(folder, prefix + "_ref_signals.f64")
    pos = load(folder, prefix + "_ref_positions.f64")
    queries = load(folder, prefix + "_queries.f64")
    ours = load(folder, prefix + "_answers.f64")
    model = KNeighborsRegressor(n_neighbors=4, algorithm="brute", weights=inverse_square)
    model.fit(refs, pos)
    answer = model.predict(queries)
    worst = float(np.abs(answer - ours).max())
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        model.predict(queries)
        best = min(best, time.perf_counter() - start)
    return len(queries) / best, worst, refs.shape


def main():
    if len(sys.argv) != 2:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    bench = sys.argv[1]
    with tempfile.TemporaryDirectory() as folder:
        out = os.path.join(folder, "bench.json")
        subprocess.run([bench, "--export", folder, "--benchmark_repetitions=3",
                        "--benchmark_report_aggregates_only=true",
                        "--benchmark_out=" + out, "--benchmark_out_format=json"],
                       check=True, stdout=subprocess.DEVNULL)
        with open(out) as f:
            results = json.load(f)["benchmarks"]
        ours = {r["run_name"]: r["items_per_second"] for r in results
                if r.get("aggregate_name") == "median"}
        rows = []
        for prefix, label, single, batch in (
                ("paper", "paper size", "BM_PaperSingle", "BM_PaperBatch"),
                ("large", "large site", "BM_LargeSingle", "BM_LargeBatch")):
            rate, worst, shape = sklearn_rate(folder, prefix, 3)
            rows.append((f"{label} (m={shape[0]}, n={shape[1]})", ours[single], ours[batch],
                         rate, worst))
    try:
        from threadpoolctl import threadpool_info
        for pool in threadpool_info():
            print(f"# {pool.get('internal_api')} {pool.get('version')} kernel "
                  f"{pool.get('architecture')}, {pool.get('num_threads')} thread(s)")
    except ImportError:
        pass
    print(f"{'workload':<28} {'ours, one tag':>14} {'ours, batch':>14} {'scikit-learn':>14}"
          f" {'batch/sklearn':>14} {'max |diff| m':>13}")
    for label, single, batch, rate, worst in rows:
        print(f"{label:<28} {single:>12.0f}/s {batch:>12.0f}/s {rate:>12.0f}/s"
              f" {batch / rate:>13.1f}x {worst:>13.2e}")
    # Estimates must agree (ties aside, which random float data does not have).
    return 0 if all(r[4] < 1e-6 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
