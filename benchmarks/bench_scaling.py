"""Scaling: QGMM fit time and peak memory vs N (pose data, K=16), chunk-size invariance,
determinism.

Each N runs in a fresh subprocess (``--child N``), so that its peak resident set
size is its own. The child generates the data in chunks into one array, records
its RSS (data + interpreter + libraries), resets the kernel's peak counter
(``/proc/self/clear_refs``) and fits ``QGMM(K=16, max_iter=iters, tol=0)`` with
kmeans++ initialisation, printing progress per iteration to stderr. Reported:

- fit time (whole ``fit``) and the median time per EM iteration (between
  callbacks), also as ns per sample per iteration (flat when time is linear in N);
- peak RSS during the fit (VmHWM after the reset, includes the data) and the
  child's lifetime peak (the larger of VmHWM before the reset and during the fit);
- working set = peak during fit - RSS before fit.

Then, at a small N in this process: the fitted log-likelihood for several
``chunk_size`` values (the default, 32768, 1000, 4099 and N; must agree to 1e-10
relative) and two fits with the same ``random_state`` and chunk size (must be
bit-identical).

    python benchmarks/bench_scaling.py                  # N = 1e5, 1e6, 1e7 (several minutes)
    python benchmarks/bench_scaling.py --quick
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from common import (
    apply_thread_limit,
    base_parser,
    current_rss_bytes,
    emit,
    environment_report,
    fmt_n,
    fmt_time,
    load1,
    make_pose_data,
    markdown_table,
    peak_rss_bytes,
    reset_peak_rss,
)

from qgmm import QGMM, Space

SPACE = Space(position=3, orientation="quaternion")
GIB = 2.0**30


def fmt_bytes(b: float) -> str:
    """Bytes as MiB below 1 GiB, else GiB."""
    if not np.isfinite(b):
        return "n/a"
    if b < 10 * 2**20:
        return f"{b / 2**20:.1f} MiB"
    return f"{b / 2**20:.0f} MiB" if b < GIB else f"{b / GIB:.2f} GiB"


def child(N: int, K: int, iters: int) -> None:
    """Run one size; print ``RESULT {json}`` as the last line of stdout."""
    t0 = time.perf_counter()
    X = make_pose_data(N, seed=5)
    gen = time.perf_counter() - t0
    rss_data = current_rss_bytes()
    peak_gen = peak_rss_bytes()
    was_reset = reset_peak_rss()
    stamps = [time.perf_counter()]

    def progress(p):
        stamps.append(time.perf_counter())
        print(f"[N={N:.0e}] iteration {p.iteration}: mean log-likelihood "
              f"{p.log_likelihood:.6f} ({stamps[-1] - stamps[-2]:.2f} s)",
              file=sys.stderr, flush=True)

    model = QGMM(SPACE, K, max_iter=iters, tol=0.0, random_state=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        model.fit(X, callback=progress)
        fit = time.perf_counter() - t0
    per_iter = np.diff(stamps)[1:]  # first interval includes validation and initialisation
    result = {
        "N": N, "K": K, "iters": model.n_iter_, "gen_s": gen, "fit_s": fit,
        "iter_s": float(np.median(per_iter)) if per_iter.size else float("nan"),
        "first_s": float(stamps[1] - stamps[0]) if len(stamps) > 1 else float("nan"),
        "data_bytes": X.nbytes, "rss_before": rss_data, "peak_gen": peak_gen,
        "peak_fit": peak_rss_bytes() if was_reset else float("nan"),
        "reset": was_reset, "lower_bound": model.lower_bound_, "load": load1(),
    }
    print("RESULT " + json.dumps(result), flush=True)


def run_child(N: int, K: int, iters: int, blas_threads: int | None = None) -> dict:
    """Run one size in a fresh interpreter and parse its ``RESULT`` line."""
    proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", str(N),
                           "--k", str(K), "--iters", str(iters)]
                          + ([] if blas_threads is None else ["--blas-threads", str(blas_threads)]),
                          stdout=subprocess.PIPE, text=True, check=True)
    line = [s for s in proc.stdout.splitlines() if s.startswith("RESULT ")][-1]
    result = json.loads(line[len("RESULT "):])
    # the child's lifetime peak: before the reset (imports, data generation) or during the fit
    result["peak_lifetime"] = max(result["peak_gen"], result["peak_fit"])
    return result


def chunk_and_determinism(N: int, K: int, iters: int) -> tuple[str, bool]:
    X = make_pose_data(N, seed=6)
    rows, lbs, models = [], [], []
    default = QGMM(SPACE, K).chunk_size
    sizes = list(dict.fromkeys([default, 32_768, 1000, 4099, N]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for cs in sizes:
            m = QGMM(SPACE, K, max_iter=iters, tol=0.0, random_state=0, chunk_size=cs).fit(X)
            lbs.append(m.lower_bound_)
            models.append(m)
        again = QGMM(SPACE, K, max_iter=iters, tol=0.0, random_state=0,
                     chunk_size=sizes[0]).fit(X)
    ref = lbs[0]
    ok = True
    for cs, lb, m in zip(sizes, lbs, models, strict=True):
        rel = abs(lb - ref) / abs(ref)
        dm = float(np.max(np.abs(m.means_ - models[0].means_)))
        good = rel <= 1e-10
        ok &= good
        label = f"chunk_size={cs}" + (" (default)" if cs == default else "")
        rows.append([label, f"{lb:.12f}", f"{rel:.1e}", f"{dm:.1e}",
                     "yes" if good else "**no**"])
    same = (np.array_equal(again.means_, models[0].means_)
            and np.array_equal(again.covariances_, models[0].covariances_)
            and np.array_equal(again.weights_, models[0].weights_)
            and again.lower_bound_ == models[0].lower_bound_)
    ok &= same
    rows.append([f"chunk_size={sizes[0]} again (same random_state)", f"{again.lower_bound_:.12f}",
                 f"{abs(again.lower_bound_ - ref) / abs(ref):.1e}",
                 f"{float(np.max(np.abs(again.means_ - models[0].means_))):.1e}",
                 "yes (bit-identical)" if same else "**no**"])
    table = markdown_table(["fit", "log-likelihood", f"rel. diff to chunk_size={sizes[0]}",
                            "max abs diff of means", "within 1e-10 / identical"], rows)
    return (f"\n### Chunk size and determinism (N={N}, K={K}, {iters} iterations, kmeans++ "
            f"init, random_state=0)\n\n" + table), ok


def main() -> None:
    parser = base_parser(__doc__.splitlines()[0])
    parser.add_argument("--n", type=float, nargs="+", default=[1e5, 1e6, 1e7])
    parser.add_argument("--k", type=int, default=16)
    parser.add_argument("--iters", type=int, default=3)
    parser.add_argument("--child", type=int, help=argparse_hidden())
    parser.add_argument("--check-n", type=int, default=100_000,
                        help="N of the chunk-size/determinism check")
    args = parser.parse_args()
    if args.child:
        apply_thread_limit(args.blas_threads)
        child(args.child, args.k, args.iters)
        return
    if args.quick:
        args.n, args.iters, args.check_n = [5000], 2, 3000
    apply_thread_limit(args.blas_threads)
    header = environment_report(f"Scaling: fit time and peak RSS, pose data, K={args.k}")
    print(header, flush=True)

    headers = ["N", "iterations", "fit time", "per iteration", "ns / sample / iter",
               "data", "RSS before fit", "peak RSS during fit", "working set",
               "peak RSS lifetime", "< 3 GB", "load"]
    rows = []
    for n_float in args.n:
        r = run_child(int(n_float), args.k, args.iters, args.blas_threads)
        work = r["peak_fit"] - r["rss_before"]
        rows.append([
            fmt_n(r["N"]), r["iters"], fmt_time(r["fit_s"]), fmt_time(r["iter_s"]),
            f"{r['iter_s'] / r['N'] * 1e9:.0f}", fmt_bytes(r["data_bytes"]),
            fmt_bytes(r["rss_before"]), fmt_bytes(r["peak_fit"]), fmt_bytes(work),
            fmt_bytes(r["peak_lifetime"]),
            "yes" if max(r["peak_fit"], r["peak_lifetime"]) < 3e9 else "**no**",
            f"{r['load']:.1f}"])
        print(markdown_table(headers, rows[-1:]).splitlines()[-1], flush=True)
    check, ok = chunk_and_determinism(args.check_n, args.k, 5 if not args.quick else 2)
    notes = ("\nper iteration = median time between fit callbacks after the first (the first "
             "includes validation and kmeans++ on <= 1e5 samples). Peak RSS during fit = VmHWM "
             "after resetting it once the data exist (it includes the data); lifetime = the "
             "child's VmHWM over its whole life (imports, generating the data, fit). "
             "3 GB = 3e9 bytes.\n")
    emit(header + markdown_table(headers, rows) + notes + check
         + f"\nchunk-size and determinism checks: {'passed' if ok else '**FAILED**'}\n",
         args.out)


def argparse_hidden():
    import argparse

    return argparse.SUPPRESS


if __name__ == "__main__":
    main()
