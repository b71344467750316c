#!/usr/bin/python3
"""How far can any locator get on a simulated walk? Bounds, not methods.

Runs `landmarc simulate` and `landmarc locate` on a small RSSI site with
walking (W...) and still (S...) tracking tags, then scores, per window and
against the window's mean true position:

  fixes     each algorithm's own estimates;
  smoothed  the best of those fixes after a centred moving average and an
            affine correction, both fitted on the tracking tags' TRUTH
            (non-causal and truth-tuned: no locator may do this; it bounds
            what any post-processing of the fixes can give);
  kriged    a Gaussian posterior over a 0.1 m lattice whose map is the
            log-distance fit plus the reference tags' residuals kriged with
            the SIMULATOR'S OWN covariances (shadowing and standing waves),
            the tag's transmit offset marginalised: what the reference tags
            can tell about the map between them;
  exact     the same posterior on the EXACT static map, read from a second
            simulation of the same seed with a tag at every lattice point,
            no transmit offsets and no fading: what a locator could do if it
            knew the map everywhere. `+hmm` adds a random-walk prior between
            windows (forward filter over the lattice).

Usage: walk_bounds.py --landmarc build/tools/landmarc
         [--site deploy/sites/paper-walk-rssi.json] [--seed 2] [--duration 3600]
         [--window 2] [--work DIR]
Needs numpy and scipy (python3-sklearn pulls both in). See the README,
"Accuracy against exact LANDMARC", for figures and what they mean.
"""
import argparse
import csv
import json
import math
import os
import subprocess
import sys
import tempfile

import numpy as np
from scipy.special import j0

LATTICE_STEP = 0.1
# Standing waves of Clarke's model at K = 0 dB: their value in dB varies by
# about 30 dB^2 (a yardstick's choice: 12-30 gave walkers within 3 points).
STANDING_WAVE_VAR = 30.0
UNHEARD_DBM = -200.0  # far below any reading


def run(cmd):
    r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if r.returncode != 0:
        sys.exit(f"walk_bounds: {' '.join(cmd)} exited with {r.returncode}:\n{r.stderr}")


def read_site(path):
    with open(path) as f:
        site = json.load(f)
    if site.get("signal") != "RSSI_DBM":
        sys.exit(f"walk_bounds: {path}: signal must be RSSI_DBM")
    return site


def simulation_params(site):
    """The simulator's defaults (docs/simulator.md) with the site's overrides."""
    sim = site.get("simulation", {})
    return {
        "shadowing_var": sim.get("shadowing_sigma_db", 4.0) ** 2,
        "shadowing_corr": sim.get("shadowing_correlation_m", 2.0),
        "tag_var": sim.get("tag_power_sigma_db", 2.0) ** 2,
        "wavelength": 299792458.0 / sim.get("carrier_frequency_hz", 308e6),
        # Site time 0 is midnight: an hour's walk runs on night parameters.
        "night_fading": sim.get("night", {}).get("fading_sigma_db", 1.0),
        "step": sim.get("rssi_step_db", 1.0),
    }


def reader_sums(path, readers, key):
    """{key(row): (sum per reader, count per reader)} over a readings file."""
    out = {}
    with open(path) as f:
        for row in csv.DictReader(f):
            s = out.setdefault(key(row), np.zeros((2, len(readers))))
            r = readers.index(row["reader_id"])
            s[0, r] += float(row["value"])
            s[1, r] += 1
    return out


def means(sums, unheard):
    """Per-reader means of reader_sums' pair; `unheard` where none was read."""
    return np.where(sums[1] > 0, sums[0] / np.maximum(sums[1], 1), unheard)


def read_truth(path):
    truth = {}
    with open(path) as f:
        for row in csv.DictReader(f):
            truth.setdefault(row["tag_id"], {})[int(round(float(row["time_s"])))] = (
                float(row["x"]), float(row["y"]))
    return truth


def window_truth(truth, tag, w, window):
    rows = truth[tag]
    if len(rows) == 1:
        return np.array(next(iter(rows.values())))
    lo, hi = math.ceil(w * window - 1e-9), math.ceil((w + 1) * window - 1e-9)
    return np.mean([rows[s] for s in range(lo, hi) if s in rows], axis=0)


def read_fixes(path, window):
    fixes = {}
    with open(path) as f:
        for row in csv.DictReader(f):
            w = int(round(float(row["window_start_s"]) / window))
            fixes[(w, row["tag_id"])] = np.array([float(row["x"]), float(row["y"])])
    return fixes


def errors(estimates, truth, window):
    """{tag: [(window, error)]} over the windows with an estimate."""
    out = {}
    for (w, tag), xy in sorted(estimates.items()):
        if tag in truth:
            out.setdefault(tag, []).append((w, np.linalg.norm(xy - window_truth(truth, tag, w, window))))
    return out


def figures(errs, group):
    e = np.array([x for t, v in errs.items() if t.startswith(group) for _, x in v])
    return e.mean(), np.percentile(e, 90)


def smoothed_bound(fixes, truth, window, walkers):
    """Best centred moving average (±0…8 windows) plus a truth-fitted affine map."""
    tracks = {}
    for tag in walkers:
        ws = sorted(w for (w, t) in fixes if t == tag)
        tracks[tag] = (ws, np.array([fixes[(w, tag)] for w in ws]),
                       np.array([window_truth(truth, tag, w, window) for w in ws]))
    best = None
    for half in range(0, 9):
        xs, ys, per_tag = [], [], {}
        for tag, (ws, f, true_xy) in tracks.items():
            c = np.cumsum(np.vstack([np.zeros(2), f]), 0)
            i = np.arange(len(f))
            lo, hi = np.maximum(0, i - half), np.minimum(len(f), i + half + 1)
            sm = (c[hi] - c[lo]) / (hi - lo)[:, None]
            per_tag[tag] = (ws, sm)
            xs.append(np.hstack([sm, np.ones((len(sm), 1))]))
            ys.append(true_xy)
        a, *_ = np.linalg.lstsq(np.vstack(xs), np.vstack(ys), rcond=None)
        est = {}
        for tag, (ws, sm) in per_tag.items():
            for w, xy in zip(ws, np.hstack([sm, np.ones((len(sm), 1))]) @ a):
                est[(w, tag)] = xy
        fig = figures(errors(est, truth, window), "W")
        if best is None or fig[0] < best[0][0]:
            best = (fig, half)
    return best


class LatticePosterior:
    """Gaussian likelihood of a window's vector at every lattice point."""

    def __init__(self, lattice, mean, var, tag_var, noise_var):
        self.lattice, self.mean, self.var = lattice, mean, var
        self.tag_var, self.noise_var = tag_var, noise_var

    def log_likelihood(self, z, n):
        heard = n > 0
        d = z[heard][None, :] - self.mean[:, heard]
        v = self.var[:, heard] + self.noise_var / n[heard]
        iv = 1.0 / v
        # Covariance diag(v) + tag_var 11^T (one transmit offset for all
        # readers): Sherman-Morrison at each lattice point.
        s = (d * iv).sum(1)
        c = 1.0 + self.tag_var * iv.sum(1)
        quad = (d * d * iv).sum(1) - self.tag_var * s * s / c
        return -0.5 * (quad + np.log(v).sum(1) + np.log(c))


def kriged_map(lattice, readers, ref_xy, ref_val, p):
    """Log-distance fit plus kriged residuals, with the simulator's covariances."""
    def cov(a, b):
        d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
        # Standing waves correlate as J0(2 pi d / lambda).
        return p["shadowing_var"] * np.exp(-d / p["shadowing_corr"]) + STANDING_WAVE_VAR * j0(
            2 * np.pi * d / p["wavelength"])
    mean = np.zeros((len(lattice), len(readers)))
    var = np.zeros_like(mean)
    k_inv = np.linalg.inv(cov(ref_xy, ref_xy) + np.eye(len(ref_xy)) * p["tag_var"])
    k_star = cov(lattice, ref_xy)
    prior_var = p["shadowing_var"] + STANDING_WAVE_VAR
    for r, pos in enumerate(readers):
        def design(xy):
            d = np.maximum(np.linalg.norm(xy - pos, axis=1), 1.0)
            return np.stack([np.ones(len(xy)), -10 * np.log10(d)], 1)
        coef, *_ = np.linalg.lstsq(design(ref_xy), ref_val[:, r], rcond=None)
        resid = ref_val[:, r] - design(ref_xy) @ coef
        mean[:, r] = design(lattice) @ coef + k_star @ k_inv @ resid
        var[:, r] = prior_var - np.einsum("ij,jk,ik->i", k_star, k_inv, k_star)
    return mean, var


def exact_map(args, site, lattice, reader_ids, work):
    """Every lattice point's static mean power, simulated with the same seed."""
    grid = dict(site)
    grid["tracking_tags"] = [{"id": f"G{i}", "position": {"x": x, "y": y, "z": 0.0}}
                             for i, (x, y) in enumerate(lattice)]
    sim = dict(site.get("simulation", {}))
    sim.update({"tag_power_sigma_db": 0.0, "profile": "NIGHT",
                "night": {"fading_sigma_db": 0.0, "blockage_rate_per_hour": 0.0},
                "beacon_loss_probability": 0.0, "reader_capacity": 10000000,
                "rssi_step_db": 0.01})
    grid["simulation"] = sim
    path = os.path.join(work, "grid-site.json")
    with open(path, "w") as f:
        json.dump(grid, f)
    readings = os.path.join(work, "grid.csv")
    run([args.landmarc, "simulate", "--site", path, "--duration", "3", "--seed", str(args.seed),
         "--readings", readings, "--truth", os.path.join(work, "grid_truth.csv")])
    sums = reader_sums(readings, reader_ids, lambda row: row["tag_id"])
    mean = np.full((len(lattice), len(reader_ids)), UNHEARD_DBM)
    for i in range(len(lattice)):
        if f"G{i}" in sums:
            mean[i] = means(sums[f"G{i}"], UNHEARD_DBM)
    return mean


def posterior_estimates(model, vectors, tags, lattice, move=None):
    """Posterior means per window; with `move`, a forward filter whose
    prior is the previous window's belief blurred by `move` metres per axis."""
    n1 = int(round(math.sqrt(len(lattice))))
    axis = lattice[::n1, 0]
    blur = None
    if move is not None:
        blur = np.exp(-0.5 * ((axis[:, None] - axis[None, :]) / move) ** 2)
        blur /= blur.sum(1, keepdims=True)
    est = {}
    for tag in tags:
        belief = np.full(len(lattice), 1.0 / len(lattice))
        for w in sorted(w for (w, t) in vectors if t == tag):
            s = vectors[(w, tag)]
            ll = model.log_likelihood(means(s, 0.0), s[1])
            like = np.exp(ll - ll.max())
            if blur is not None:
                like = like * (blur @ belief.reshape(n1, n1) @ blur.T).ravel()
            belief = like / like.sum()
            est[(w, tag)] = belief @ lattice
    return est


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--landmarc", required=True, help="the landmarc CLI")
    ap.add_argument("--site", default="deploy/sites/paper-walk-rssi.json")
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--duration", type=float, default=3600)
    ap.add_argument("--window", type=float, default=2)
    ap.add_argument("--algorithms", default="landmarc,posterior,recommended")
    ap.add_argument("--work", help="folder for the simulated files (default: a temporary one)")
    args = ap.parse_args()
    if args.algorithms.split(",")[0] != "landmarc":
        sys.exit("walk_bounds: --algorithms must start with landmarc (the baseline)")
    if args.work:
        os.makedirs(args.work, exist_ok=True)
        return bounds(args, args.work)
    with tempfile.TemporaryDirectory(prefix="walk-bounds-") as work:
        return bounds(args, work)


def bounds(args, work):
    site = read_site(args.site)
    p = simulation_params(site)
    readings, truth_path = os.path.join(work, "walk.csv"), os.path.join(work, "walk_truth.csv")
    print(f"simulating {args.site}, seed {args.seed}, {args.duration:g} s, in {work}", flush=True)
    run([args.landmarc, "simulate", "--site", args.site, "--duration", str(args.duration),
         "--seed", str(args.seed), "--readings", readings, "--truth", truth_path])
    truth = read_truth(truth_path)
    walkers = sorted(t for t in truth if t.startswith("W"))
    if not walkers:
        sys.exit(f"walk_bounds: {args.site}: no tracking tag id starts with W")

    rows = []
    algorithms = args.algorithms.split(",")
    fixes = {}
    for a in algorithms:
        out = os.path.join(work, f"est_{a}.csv")
        run([args.landmarc, "locate", "--site", args.site, "--readings", readings, "--out", out,
             "--window", str(args.window), "--algorithm", a])
        fixes[a] = read_fixes(out, args.window)
        e = errors(fixes[a], truth, args.window)
        rows.append((f"fixes: {a}", figures(e, "W"), figures(e, "S")))
    for a in algorithms[1:]:
        fig, half = smoothed_bound(fixes[a], truth, args.window, walkers)
        rows.append((f"smoothed (truth-tuned, ±{half}): {a}", fig, None))

    reader_ids = sorted(r["id"] for r in site["readers"])
    readers = [np.array([r["position"]["x"], r["position"]["y"]])
               for r in sorted(site["readers"], key=lambda r: r["id"])]
    refs = sorted(site["reference_tags"], key=lambda t: t["id"])
    ref_ids = [t["id"] for t in refs]
    ref_xy = np.array([[t["position"]["x"], t["position"]["y"]] for t in refs])
    vectors = reader_sums(readings, reader_ids,
                          lambda row: (int(float(row["time_s"]) // args.window), row["tag_id"]))
    ref_sums = {}
    for (w, tag), s in vectors.items():
        if tag in ref_ids:
            ref_sums[tag] = ref_sums.get(tag, 0) + s
    ref_val = np.array([means(ref_sums[i], 0.0) for i in ref_ids])
    lo, hi = ref_xy.min(0) - 0.4, ref_xy.max(0) + 0.4
    axis = np.arange(lo[0], hi[0] + 1e-9, LATTICE_STEP)
    if not np.allclose(axis, np.arange(lo[1], hi[1] + 1e-9, LATTICE_STEP)):
        sys.exit("walk_bounds: the reference tags must span a square")
    gx, gy = np.meshgrid(axis, axis, indexing="ij")
    lattice = np.stack([gx.ravel(), gy.ravel()], 1)
    noise_var = p["night_fading"] ** 2 + p["step"] ** 2 / 12
    tags = sorted(t for t in truth)

    mean, var = kriged_map(lattice, readers, ref_xy, ref_val, p)
    kriged = LatticePosterior(lattice, mean, var, p["tag_var"], noise_var)
    e = errors(posterior_estimates(kriged, vectors, tags, lattice), truth, args.window)
    rows.append(("kriged map (simulator's covariances)", figures(e, "W"), figures(e, "S")))
    for move in (0.5, 1.0, 2.0):
        e = errors(posterior_estimates(kriged, vectors, tags, lattice, move), truth, args.window)
        rows.append((f"kriged map +hmm ({move:g} m per window)", figures(e, "W"), figures(e, "S")))

    exact_mean = exact_map(args, site, lattice, reader_ids, work)
    # The premise: the second simulation has the walk's static fields. A
    # reference tag's long-run mean is then the exact map at its spot plus
    # its own transmit offset, one constant for every reader.
    at_refs = [int(np.argmin(np.linalg.norm(lattice - xy, axis=1))) for xy in ref_xy]
    spread = (ref_val - exact_mean[at_refs]).std(1).max()
    print(f"exact map check: reference tags' offsets vary by at most {spread:.2f} dB over readers")
    if spread > 0.5:
        sys.exit("walk_bounds: the grid simulation does not reproduce the walk's static map")
    exact = LatticePosterior(lattice, exact_mean,
                             np.zeros((len(lattice), len(reader_ids))),
                             p["tag_var"], noise_var)
    e = errors(posterior_estimates(exact, vectors, tags, lattice), truth, args.window)
    rows.append(("exact map", figures(e, "W"), figures(e, "S")))
    for move in (0.5, 1.0, 2.0):
        e = errors(posterior_estimates(exact, vectors, tags, lattice, move), truth, args.window)
        rows.append((f"exact map +hmm ({move:g} m per window)", figures(e, "W"), figures(e, "S")))

    base_w, base_s = rows[0][1], rows[0][2]
    print(f"{'':44s} {'walkers mean / p90 m':>22s} {'vs landmarc':>14s}   {'still mean / p90 m':>20s}")
    for name, w, s in rows:
        still = f"{s[0]:7.3f} / {s[1]:.3f}" if s else ""
        print(f"{name:44s} {w[0]:9.3f} / {w[1]:.3f}   {100 * (w[0] / base_w[0] - 1):+5.0f} % / "
              f"{100 * (w[1] / base_w[1] - 1):+4.0f} %   {still:>20s}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
