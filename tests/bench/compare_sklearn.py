#!/usr/bin/python3
"""Locator throughput: LANDMARC's C++ core beside scikit-learn, one thread each.

Runs bench_locator (Google Benchmark) and, on the very same workloads that it
exports, scikit-learn's KNeighborsRegressor(n_neighbors=4, algorithm="brute",
weights=lambda d: 1/d**2), which computes the same estimate. Prints both
throughputs and their ratio, and checks that the answers agree first.

  tests/bench/compare_sklearn.py build/tests/bench/bench_locator

With --workload BUILD it instead runs the whole-site comparison on every
core (36 readers, 10,000 references, 20,000 tags, 1.08 M CSV rows, exported
by BUILD/tests/bench/bench_ingest): `landmarc locate` as a whole process
(parsing included) and our locator's compute alone, beside scikit-learn's
`predict` and FAISS `IndexFlatL2` search (k = 4, then the same 1/d^2 mean)
with their native kernels, wall time, best of 3, all in one run.

  env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE \
    tests/bench/compare_sklearn.py --workload build
"""
import json
import os
import subprocess
import sys
import tempfile
import time

# One thread for every library, as for the C++ side; the whole-site mode
# gives every side all cores instead.
THREADS = str(os.cpu_count() or 1) if "--workload" in sys.argv else "1"
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = THREADS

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


def best_of(repeats, fn):
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def inverse_square_mean(dist2, index, pos):
    """The 1/d^2-weighted mean of the k neighbours' positions (exact matches
    take the plain mean of the exact matches, as LANDMARC does)."""
    d2 = np.maximum(dist2, 0.0)
    exact = d2 == 0
    w = np.where(exact.any(axis=1, keepdims=True), exact.astype(float), 1.0 / np.where(exact, 1, d2))
    return (w[:, :, None] * pos[index]).sum(axis=1) / w.sum(axis=1, keepdims=True)


def whole_site(build, repeats=3):
    bench = os.path.join(build, "tests", "bench", "bench_ingest")
    landmarc = os.path.join(build, "tools", "landmarc")
    with tempfile.TemporaryDirectory() as folder:
        lines = subprocess.run([bench, "--export", folder, "--repeats", str(repeats)], check=True,
                               capture_output=True, text=True).stdout.splitlines()
        compute = {}
        for line in lines:
            fields = dict(f.split("=", 1) for f in line.split()[1:])
            if line.startswith("locate_compute"):
                compute[int(fields["threads"])] = float(fields["wall_s"])
        refs = load(folder, "issue_ref_signals.f64")
        pos = load(folder, "issue_ref_positions.f64")
        queries = load(folder, "issue_queries.f64")
        out = os.path.join(folder, "estimates.csv")
        cmd = [landmarc, "--log-level", "warn", "locate", "--site",
               os.path.join(folder, "site.json"), "--readings",
               os.path.join(folder, "readings.csv"), "--out", out]
        process = best_of(repeats, lambda: subprocess.run(cmd, check=True))
        # Our estimates, in tag order, for the agreement check.
        ours = np.loadtxt(out, delimiter=",", skiprows=1, usecols=(2, 3), dtype=np.float64)

        model = KNeighborsRegressor(n_neighbors=4, algorithm="brute", weights=inverse_square)
        model.fit(refs, pos)
        answer = model.predict(queries)
        sklearn = best_of(repeats, lambda: model.predict(queries))
        # Where scikit-learn differs, its |a|^2 + |b|^2 - 2ab distances have
        # picked another neighbour at a near-tie: settle those tags with the
        # exact distance, summed directly, ties by site order.
        differ = np.flatnonzero(np.abs(ours - answer[:, :2]).max(axis=1) > 1e-6)
        worst_exact = 0.0
        for t in differ:
            d2 = ((refs - queries[t]) ** 2).sum(axis=1)
            nearest = np.argsort(d2, kind="stable")[:4]
            exact = inverse_square_mean(d2[nearest][None, :], nearest[None, :], pos)[0]
            worst_exact = max(worst_exact, float(np.abs(ours[t] - exact[:2]).max()))
        print(f"# scikit-learn differs from us on {len(differ)} of {len(ours)} tags; "
              f"there we match the exact answer to {worst_exact:.1e} m")
        rows = [("landmarc locate (whole process, parsing included)", process, worst_exact),
                (f"landmarc locator compute, {max(compute)} threads", compute[max(compute)], 0.0),
                ("landmarc locator compute, 1 thread", compute[1], 0.0),
                ("scikit-learn KNeighborsRegressor.predict", sklearn, 0.0)]
        try:
            import faiss
            faiss.omp_set_num_threads(int(THREADS))
            index = faiss.IndexFlatL2(refs.shape[1])
            index.add(np.ascontiguousarray(refs, dtype=np.float32))
            q32 = np.ascontiguousarray(queries, dtype=np.float32)

            def faiss_predict():
                d2, ix = index.search(q32, 4)
                return inverse_square_mean(d2.astype(np.float64), ix, pos)
            got = faiss_predict()
            rows.append(("FAISS IndexFlatL2.search + 1/d^2 mean (float32)",
                         best_of(repeats, faiss_predict), float(np.abs(got - answer).max())))
        except ImportError:
            print("# FAISS not installed (python3-faiss): left out", file=sys.stderr)
    print(f"# {queries.shape[0]} tags, {refs.shape[0]} references, {refs.shape[1]} readers, "
          f"{THREADS} threads for every side; wall seconds, best of {repeats}")
    print(f"{'side':<52} {'wall s':>8} {'tags/s':>10} {'vs sklearn':>10} {'max |diff| m':>13}")
    for label, seconds, diff in rows:
        print(f"{label:<52} {seconds:>8.3f} {queries.shape[0] / seconds:>10.0f}"
              f" {sklearn / seconds:>9.2f}x {diff:>13.2e}")
    # Ours must agree with scikit-learn (exact); FAISS computes in float32
    # and may pick other neighbours at near-ties, so it is reported, not checked.
    return 0 if rows[0][2] < 1e-6 else 1


def main():
    if len(sys.argv) == 3 and sys.argv[1] == "--workload":
        return whole_site(sys.argv[2])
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
