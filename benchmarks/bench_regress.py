"""Regression speed: QGMM.regress (position -> orientation, K=16) vs gmr's GMM.predict.

Models (fitted once, not timed):

- **QGMM pose**: ``Space(position=3, orientation="quaternion")``, K components,
  fitted by EM on pose data; queries are positions, output the orientation
  (mean quaternion + 3x3 covariance in the tangent space at the mean).
- **QGMM Euclidean**: ``Space(p=3, r=3)`` fitted on the same data flattened to
  6-D (position + rotation vector), regress ``p -> r``: our code path without
  quaternions.
- **gmr**: ``gmr.GMM`` with exactly the parameters of the Euclidean model,
  ``predict([0, 1, 2], P)`` (conditional means only: gmr has no batched
  covariance). The table checks that both give the same means.

Measured: ``M`` batched queries in one call (median of repetitions after a
warm-up; covariances are computed unless the model offers
``regress(..., covariance=False)``, detected by ``TypeError``), and the latency
of one unbatched query (each call timed by itself, median and 90th percentile
over many calls after a warm-up). The reference Riemannian GMR (riepybdlib)
figure quoted in the issue (about 3.1 ms per query) is context only; it is
not run here.

    python benchmarks/bench_regress.py
    python benchmarks/bench_regress.py --quick
"""

from __future__ import annotations

import time
import warnings

import numpy as np
from common import (
    apply_thread_limit,
    base_parser,
    emit,
    environment_report,
    flatten_poses,
    fmt_n,
    fmt_time,
    latency,
    load1,
    make_pose_data,
    markdown_table,
    median_time,
)
from gmr import GMM

from qgmm import QGMM, Space

POSE = Space(position=3, orientation="quaternion")
EUCLID = Space(p=3, r=3)
HEADERS = ["model", "what", "time", "per query", "target", "met", "reps", "load"]


def regress_means_only(model, inputs, output):
    """``regress(..., covariance=False)`` if the model has that option, else ``None``."""
    try:
        return model.regress(inputs, output, covariance=False)
    except TypeError:
        return None


def main() -> None:
    parser = base_parser(__doc__.splitlines()[0])
    parser.add_argument("--k", type=int, default=16)
    parser.add_argument("--queries", type=int, default=100_000)
    parser.add_argument("--calls", type=int, default=2000, help="single queries timed")
    parser.add_argument("--train", type=int, default=50_000, help="samples to fit the models")
    parser.add_argument("--fit-iter", type=int, default=30, help="max_iter of the model fits")
    args = parser.parse_args()
    if args.quick:
        args.queries, args.calls, args.train, args.fit_iter = 2000, 100, 3000, 5
    repeats = args.repeats or 5
    K, M = args.k, args.queries
    apply_thread_limit(args.blas_threads)
    header = environment_report(f"Regression: position -> orientation, K={K}")
    print(header, flush=True)

    X = make_pose_data(args.train, seed=3)
    E = flatten_poses(X)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pose = QGMM(POSE, K, max_iter=args.fit_iter, random_state=0).fit(X)
        euclid = QGMM(EUCLID, K, max_iter=args.fit_iter, random_state=0).fit(E)
    ref = GMM(K, priors=euclid.weights_, means=euclid.means_, covariances=euclid.covariances_)
    P = make_pose_data(M, seed=4)[:, :3]
    p1 = P[0]
    idx = np.array([0, 1, 2])

    rows = []

    def row(model, what, seconds, per, target, reps, load, met=None):
        rows.append([model, what, fmt_time(seconds), fmt_time(per), target,
                     "" if met is None else ("yes" if met else "**no**"), reps, f"{load:.1f}"])
        print(markdown_table(HEADERS, rows[-1:]).splitlines()[-1], flush=True)

    # first call on a fresh model builds and caches the conditioner
    t0 = time.perf_counter()
    pose.regress({"position": p1}, "orientation")
    row("QGMM pose", "first query (builds the conditioner)", time.perf_counter() - t0,
        time.perf_counter() - t0, "", 1, load1())

    t = median_time(lambda: pose.regress({"position": P}, "orientation"), repeats)
    row("QGMM pose", f"{fmt_n(M)} batched, mean + covariance", t.median, t.median / M,
        "< 0.3 s" if M == 100_000 else "", repeats, t.load,
        t.median < 0.3 if M == 100_000 else None)
    if regress_means_only(pose, {"position": P[:10]}, "orientation") is None:
        rows.append(["QGMM pose", f"{fmt_n(M)} batched, means only", "n/a", "n/a",
                     "< 0.15 s" if M == 100_000 else "",
                     "**no**: regress has no covariance=False option", "", ""])
    else:
        t = median_time(lambda: regress_means_only(pose, {"position": P}, "orientation"),
                        repeats)
        row("QGMM pose", f"{fmt_n(M)} batched, means only (covariance=False)", t.median,
            t.median / M, "< 0.15 s" if M == 100_000 else "", repeats, t.load,
            t.median < 0.15 if M == 100_000 else None)
    med, p90, load = latency(lambda: pose.regress({"position": p1}, "orientation"), args.calls)
    row("QGMM pose", f"one query (median; p90 {fmt_time(p90)})", med, med, "< 0.2 ms",
        args.calls, load, med < 2e-4)
    if regress_means_only(pose, {"position": p1}, "orientation") is not None:
        med, p90, load = latency(
            lambda: regress_means_only(pose, {"position": p1}, "orientation"), args.calls)
        row("QGMM pose", f"one query, means only (median; p90 {fmt_time(p90)})", med, med, "",
            args.calls, load)

    t = median_time(lambda: euclid.regress({"p": P}, "r"), repeats)
    row("QGMM Euclidean", f"{fmt_n(M)} batched, mean + covariance", t.median, t.median / M, "",
        repeats, t.load)
    med, p90, load = latency(lambda: euclid.regress({"p": p1}, "r"), args.calls)
    row("QGMM Euclidean", f"one query (median; p90 {fmt_time(p90)})", med, med, "",
        args.calls, load)

    t = median_time(lambda: ref.predict(idx, P), repeats)
    row("gmr GMM.predict", f"{fmt_n(M)} batched, means only", t.median, t.median / M, "", repeats,
        t.load)
    one = p1[None]
    med, p90, load = latency(lambda: ref.predict(idx, one), args.calls)
    row("gmr GMM.predict", f"one query (median; p90 {fmt_time(p90)})", med, med, "",
        args.calls, load)
    med, p90, load = latency(lambda: ref.condition(idx, p1), max(args.calls // 4, 50))
    row("gmr GMM.condition", f"one query, conditional mixture (median; p90 {fmt_time(p90)})",
        med, med, "", max(args.calls // 4, 50), load)
    rows.append(["riepybdlib (issue, not run here)", "one query", "≈ 3.1 ms", "≈ 3.1 ms", "",
                 "", "", ""])
    rows.append(["riepybdlib (issue, not run here)", "1e5 queries", "≈ 5 min", "≈ 3.1 ms", "",
                 "", "", ""])

    agree = np.max(np.abs(euclid.regress({"p": P[:2000]}, "r").mean - ref.predict(idx, P[:2000])))
    notes = (f"\nSanity check: QGMM Euclidean and gmr means agree to {agree:.1e} (max abs) on "
             f"2000 queries. Models fitted on {args.train} samples (max_iter={args.fit_iter}). "
             "'load' = 1-minute load average at the end of the measurement (2 cores).\n")
    emit(header + markdown_table(HEADERS, rows) + notes, args.out)


if __name__ == "__main__":
    main()
