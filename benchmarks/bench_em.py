"""EM: qgmm on both backends against scikit-learn and gmr, the size sweep, the kernels' passes.

Sections (``--only`` picks some; all but ``trees`` run by default):

- ``peers``: seconds per EM iteration of ``Space(position=3, orientation="quaternion")``
  on pose data, one column per qgmm backend, against scikit-learn's
  ``GaussianMixture(covariance_type="full")`` and gmr's ``GMM.from_samples`` on the
  same samples flattened to 6-D (position + rotation vector), all from the same start
  (one hard partition: ``init_labels`` for qgmm, its weights/means/covariances for the
  peers), ``tol=0``. Per iteration = ``(T(max_iter=n) - T(max_iter=1)) / (n_iter(n) -
  n_iter(1))`` of whole fits, median of the repetitions: what a fit pays once cancels.
  T is the process CPU time (one thread per library by default, ``--threads``: time
  spent waiting for a core on a shared machine is not in it); the wall-clock ratio is
  shown too.
- ``euclidean``: ``Space(x=6)`` against scikit-learn on the identical 6-D array from the
  same start: seconds per iteration and the two fitted log-likelihoods (EM is
  deterministic, so they must agree to rounding).
- ``passes``: one E-step pass (responsibilities, log-likelihood, moments) and one
  covariance pass of the in-memory engine at fixed parameters, per backend.
- ``scaling``: a whole fit (k-means++ start, ``max_iter`` iterations) in a fresh process
  per N and backend: fit time, seconds per iteration, peak RSS; then the fitted
  log-likelihood for several ``chunk_size`` values (must agree to 1e-10) and a refit
  with the same ``random_state`` (must be bit-identical).
- ``compile``: ``kernels.warm_up()`` in a fresh process with an empty numba cache, then
  in the next process (cached load).
- ``crossover``: a whole small-fit process (K = 8) per backend and N, where loading
  the kernels starts to pay (``qgmm.kernels.SMALL_WORK``).
- ``trees`` (``--tree NAME=DIR``, repeated): the ``peers`` fit of several source trees
  in child processes that take turns, so that a drifting machine hits all alike.

    python benchmarks/bench_em.py --out benchmarks/results/em.md
    python benchmarks/bench_em.py --only peers --n 1e6 --k 16 --backend numba
    python benchmarks/bench_em.py --only trees --tree before=/tmp/before --tree after=.
    python -m cProfile -s cumtime benchmarks/bench_em.py --only peers --n 1e6 --backend numpy
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from common import (
    REPO,
    base_parser,
    euclidean_params_from_labels,
    flatten_poses,
    fmt_n,
    fmt_time,
    hard_labels,
    load1,
    make_pose_data,
    markdown_table,
    median_time,
    on_backends,
    peak_rss_bytes,
    per_iteration,
    qgmm_fit,
    ratio,
    reset_peak_rss,
    run_sections,
    sklearn_fit,
)

import qgmm
from qgmm import QGMM, Space

POSE = Space(position=3, orientation="quaternion")
SECTIONS = ("peers", "euclidean", "passes", "scaling", "compile", "crossover", "trees")


@contextmanager
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ConvergenceWarning: tol=0 on purpose
        yield


def gmr_fit(E, init, K, n):
    """gmr's EM from the given start ``(weights, means, covariances)``, ``n`` iterations
    (``R_diff=0``: it never stops early). Returns ``(seconds, n, None, model)``."""
    from gmr import GMM

    w, mu, covs = init
    model = GMM(K, priors=w.copy(), means=mu.copy(), covariances=covs.copy(), random_state=0)
    t0 = time.perf_counter()
    model.from_samples(E, R_diff=0.0, n_iter=n)
    return time.perf_counter() - t0, n, None, model


def child_env(args, path=REPO) -> dict[str, str]:
    """The environment of a child process: qgmm from ``path``, this run's thread counts."""
    env = {**os.environ, "PYTHONPATH": str(Path(path).resolve())}
    if args.threads:
        env.update({v: str(args.threads) for v in ("NUMBA_NUM_THREADS",
                                                    "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")})
    return env


def start(N: int, K: int):
    X = make_pose_data(N, seed=1)
    E = flatten_poses(X)
    labels = hard_labels(E, K, seed=2)
    w, mu, covs = euclidean_params_from_labels(E, labels, K)
    return X, E, labels, (w, mu, covs)


def em_timings(args, names, space: Space, X, E, labels, init, reps: int, with_gmr: bool):
    """Per-iteration timings of qgmm (``{backend: PerIteration}``) on ``X`` and of
    scikit-learn (and gmr, or None) on ``E``, all from the partition ``labels``."""
    w, mu, covs = init
    K = len(w)
    with _quiet():
        ours = on_backends(names, lambda: per_iteration(
            lambda n: qgmm_fit(space, X, labels, K, n), args.iters, reps))
        sk = per_iteration(lambda n: sklearn_fit(E, (w, mu, np.linalg.inv(covs)), K, n),
                           args.iters, reps)
        gm = per_iteration(lambda n: gmr_fit(E, init, K, n), args.iters, reps) \
            if with_gmr else None
    return ours, sk, gm


# ------------------------------------------------------------------ sections
def _peer_cell(args, names, N: int, K: int) -> list[object]:
    X, E, labels, init = start(N, K)
    reps = args.repeats_for(N * K)
    ours, sk, gm = em_timings(args, names, POSE, X, E, labels, init, reps,
                              N * K <= args.gmr_max)
    cells = [fmt_n(N), K, *(fmt_time(ours[b].cpu) for b in names), fmt_time(sk.cpu),
             fmt_time(gm.cpu) if gm else "not run",
             *(ratio(ours[b].cpu, sk.cpu) for b in names),
             *(ratio(ours[b].cpu, gm.cpu) if gm else "" for b in names),
             *(ratio(ours[b].wall, sk.wall) for b in names)]
    return [*cells, reps, f"{max(o.load for o in ours.values()):.1f}"]


def section_peers(args, names) -> str:
    rows = []
    for N, K in args.cells:
        rows.append(_peer_cell(args, names, N, K))
        print(rows[-1], file=sys.stderr, flush=True)
    headers = ["N", "K", *(f"qgmm {b}" for b in names), "scikit-learn (6-D)", "gmr (6-D)",
               *(f"{b} / sklearn" for b in names), *(f"{b} / gmr" for b in names),
               *(f"wall clock: {b} / sklearn" for b in names), "reps", "load"]
    return ("### EM process CPU seconds per iteration, pose data (qgmm) vs 6-D (peers), same "
            f"start, n = {args.iters}, {args.threads or 'default'} thread(s) each\n\n"
            + markdown_table(headers, rows))


def section_euclidean(args, names) -> str:
    space = Space(x=6)
    rows = []
    N, K = args.euclid
    _, E, labels, init = start(N, K)
    ours, sk, _ = em_timings(args, names, space, E, E, labels, init, args.repeats_for(N * K),
                             False)
    ll_s = sk.model.score(E)
    for b in names:
        ll = ours[b].model.score(E)
        rows.append([fmt_n(N), K, b, fmt_time(ours[b].cpu), fmt_time(sk.cpu),
                     ratio(ours[b].cpu, sk.cpu), f"{ll:.10f}", f"{ll_s:.10f}",
                     f"{abs(ll - ll_s) / abs(ll_s):.1e}", f"{ours[b].load:.1f}"])
    return ("### Euclidean only: `Space(x=6)` vs scikit-learn on the identical array (process "
            "CPU seconds per iteration)\n\n"
            + markdown_table(["N", "K", "backend", "qgmm / iter", "sklearn / iter",
                              "qgmm / sklearn", "log-lik qgmm", "log-lik sklearn",
                              "rel. diff", "load"], rows))


def section_passes(args, names) -> str:
    from qgmm import _em
    from qgmm._array_pass import ArrayPass

    N, K = args.pass_n, 16
    X = make_pose_data(N, seed=1)
    with _quiet():
        model = QGMM(POSE, K, max_iter=3, random_state=0).fit(X[:20_000])
    params = (model.weights_, model.means_, model.covariances_)
    source = _em.Posterior(_em.estep_at(POSE, params, "full"))
    reps = args.repeats or 5
    result = {}
    for b in names:
        data = ArrayPass(POSE, X, np.ones(N), model.chunk_size, backend=b)
        _, kept = data.first(source, True)
        first = median_time(lambda d=data: d.first(source, True), reps)
        second = median_time(lambda d=data, k=kept: d.second(source, model.means_, "full", k),
                             reps)
        result[b] = (first, second)
    rows = []
    for i, what in enumerate(("pass 1: E-step, log-likelihood, moments",
                              "pass 2: covariances (kept responsibilities)")):
        times = [result[b][i].median for b in names]
        rows.append([what, *map(fmt_time, times),
                     ratio(times[-1], times[0]) if len(names) > 1 else "",
                     f"{max(result[b][i].load for b in names):.1f}"])
    return (f"### One pass of the in-memory engine, N = {fmt_n(N)}, K = {K}, median of {reps}"
            "\n\n" + markdown_table(["pass", *names, " / ".join(reversed(names)), "load"],
                                    rows))


def scaling_child(N: int, K: int, iters: int, backend: str) -> None:
    """Runs in a fresh process: print one JSON line for one (N, backend)."""
    X = make_pose_data(N, seed=5)
    if backend == "numba":
        qgmm.kernels.warm_up()
    before = peak_rss_bytes()
    reset_peak_rss()
    stamps: list[float] = []
    model = QGMM(POSE, K, max_iter=iters, tol=0.0, random_state=0)
    with _quiet(), qgmm.set_backend(backend):
        t0 = time.perf_counter()
        model.fit(X, callback=lambda p: stamps.append(time.perf_counter()))
        fit = time.perf_counter() - t0
    print(json.dumps({"fit": fit, "iter": float(np.median(np.diff(stamps))),
                      "peak": max(before, peak_rss_bytes()), "data": X.nbytes,
                      "load": load1()}))


def section_scaling(args, names) -> str:
    rows = []
    for n in map(int, args.scale_n):
        for b in names:
            cmd = [sys.executable, __file__, "--scaling-child", str(n), str(args.k[0]),
                   str(args.scale_iters), b]
            r = json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True,
                                          env=child_env(args)).stdout.splitlines()[-1])
            rows.append([fmt_n(n), b, fmt_time(r["fit"]), fmt_time(r["iter"]),
                         f"{r['iter'] / n * 1e9:.0f}", f"{r['data'] / 2**30:.2f} GiB",
                         f"{r['peak'] / 2**30:.2f} GiB", f"{r['load']:.1f}"])
            print(rows[-1], file=sys.stderr, flush=True)
    table = markdown_table(["N", "backend", "whole fit", "per iteration", "ns / sample / iter",
                            "data", "peak RSS", "load"], rows)
    # chunk-size invariance and determinism, in this process
    N, K = args.check_n, args.k[0]
    X = make_pose_data(N, seed=6)
    default = QGMM(POSE, K).chunk_size
    sizes = list(dict.fromkeys([default, 32_768, 1000, 4099, N]))
    with _quiet():
        fits = [QGMM(POSE, K, max_iter=3, tol=0.0, random_state=0, chunk_size=c).fit(X)
                for c in sizes]
        again = QGMM(POSE, K, max_iter=3, tol=0.0, random_state=0, chunk_size=default).fit(X)
    ref = fits[0].lower_bound_
    worst = max(abs(m.lower_bound_ - ref) / abs(ref) for m in fits)
    same = all(np.array_equal(getattr(again, a), getattr(fits[0], a))
               for a in ("weights_", "means_", "covariances_"))
    return (f"### Whole fits in a fresh process, K = {K}, k-means++ start, "
            f"{args.scale_iters} iterations\n\n" + table
            + f"\nchunk_size {sizes} at N = {fmt_n(N)}: largest relative difference of the "
            f"log-likelihood {worst:.1e} ({'within' if worst <= 1e-10 else '**outside**'} "
            f"1e-10); refit with the same random_state "
            f"{'bit-identical' if same else '**differs**'}.\n")


def section_compile(args, names) -> str:
    if "numba" not in names:
        return ""
    code = ("import time; t0 = time.perf_counter(); from qgmm import kernels; "
            "kernels.warm_up(); print(time.perf_counter() - t0)")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    times = []
    with tempfile.TemporaryDirectory() as cache:
        env["NUMBA_CACHE_DIR"] = cache
        for _ in range(2):
            out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                                 text=True, check=True)
            times.append(float(out.stdout.split()[-1]))
    return ("### numba kernels: `kernels.warm_up()` in a fresh process\n\n" + markdown_table(
        ["empty cache (compile)", "next process (cached load, numba import included)",
         "load"], [[fmt_time(times[0]), fmt_time(times[1]), f"{load1():.1f}"]]))


_SMALL_FIT = """
import sys, time, warnings
t0, c0 = time.perf_counter(), time.process_time()
import numpy as np
import qgmm
from qgmm import QGMM, Space, quaternion as Q
n = int(sys.argv[1])
rng = np.random.default_rng(0)
centres = rng.normal(size=(8, 3))
X = np.column_stack([centres[rng.integers(0, 8, n)] + 0.1 * rng.normal(size=(n, 3)),
                     Q.random(n, rng)])
warnings.simplefilter("ignore")
with qgmm.set_backend(sys.argv[2]):
    QGMM(Space(position=3, orientation="quaternion"), 8, random_state=0, tol=1e-4,
         max_iter=100).fit(X)
print(time.perf_counter() - t0, time.process_time() - c0)
"""


def section_crossover(args, names) -> str:
    env = child_env(args)
    best: dict = {}
    for n in args.cross_n:
        for _ in range(args.repeats or 2):  # backends take turns; the fastest turn is kept
            for b in names:
                out = subprocess.run([sys.executable, "-c", _SMALL_FIT, str(n), b], env=env,
                                     check=True, capture_output=True, text=True)
                wall, cpu = map(float, out.stdout.split()[-2:])
                if wall < best.get((n, b), (np.inf,))[0]:
                    best[n, b] = (wall, cpu)
    last, first = names[-1], names[0]
    rows = [[n, 8 * n, *(fmt_time(best[n, b][i]) for i in (0, 1) for b in names),
             *([ratio(best[n, last][i], best[n, first][i]) for i in (0, 1)]
               if len(names) > 1 else [])] for n in args.cross_n]
    return ("### A whole small-fit process (imports, data, fit with K = 8, tol 1e-4), "
            f"fastest of {args.repeats or 2}\n\n" + markdown_table(
                ["N", "work (N x K)", *(f"wall {b}" for b in names),
                 *(f"process CPU {b}" for b in names),
                 *([f"wall {last} / {first}", f"CPU {last} / {first}"]
                   if len(names) > 1 else [])], rows))


def trees_child(N: int, K: int, iters: int, backend: str) -> None:
    X, _, labels, _ = start(N, K)
    with _quiet(), qgmm.set_backend(backend):
        qgmm_fit(POSE, X, labels, K, 2)  # compile or load the kernels
        _, _, intervals, _ = qgmm_fit(POSE, X, labels, K, iters)
    print(json.dumps({"seconds": statistics.median(intervals), "qgmm": qgmm.__file__}))


def section_trees(args, names) -> str:
    trees = [t.split("=", 1) for t in args.tree]
    if not trees:
        return ""
    (N, K), = args.cells[-1:]
    seconds: dict = {}
    for _ in range(args.rounds):
        for b in names:
            for name, path in trees:
                env = child_env(args, path)
                out = subprocess.run([sys.executable, __file__, "--trees-child", str(N), str(K),
                                      str(args.iters), b], capture_output=True, text=True,
                                     env=env, cwd=Path(__file__).parent, check=True)
                r = json.loads(out.stdout.splitlines()[-1])
                seconds.setdefault((name, b), []).append(r["seconds"])
    first = trees[0][0]
    rows = []
    for (name, b), values in seconds.items():
        per_round = statistics.median(v / p for v, p in zip(values, seconds[first, b],
                                                            strict=True))
        rows.append([name, b, " ".join(f"{v * 1e3:.0f}" for v in values),
                     fmt_time(statistics.median(values)), f"{per_round:.2f}"])
    return (f"### Source trees in alternation, N = {fmt_n(N)}, K = {K}, {args.rounds} rounds\n\n"
            + "".join(f"- {name}: {path}\n" for name, path in trees) + "\n"
            + markdown_table(["tree", "backend", "per round (ms)", "median",
                              f"ratio to {first} (median of rounds)"], rows))


def main() -> None:
    if len(sys.argv) == 6 and sys.argv[1] in ("--scaling-child", "--trees-child"):
        child = scaling_child if sys.argv[1] == "--scaling-child" else trees_child
        child(int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5])
        return
    parser = base_parser(__doc__.splitlines()[0], backends=True, sections=SECTIONS)
    parser.add_argument("--n", type=float, nargs="+", default=[1e4, 1e5, 1e6],
                        help="sample counts of the peers grid")
    parser.add_argument("--k", type=int, nargs="+", default=[16], help="components (grid)")
    parser.add_argument("--iters", type=int, default=4, help="max_iter of the long fits")
    parser.add_argument("--gmr-max", type=float, default=2e6,
                        help="largest N x K on which gmr runs (it is slow)")
    parser.add_argument("--scale-n", type=float, nargs="+", default=[1e6, 1e7])
    parser.add_argument("--cross-n", type=int, nargs="+", default=[1000, 4000, 16000, 64000],
                        help="rows of the small fits (section crossover)")
    parser.add_argument("--tree", action="append", default=[], metavar="NAME=DIR",
                        help="a directory holding a qgmm package (section trees)")
    parser.add_argument("--rounds", type=int, default=4, help="rounds of section trees")
    parser.set_defaults(threads=1)  # one core per library: the steadiest on a shared machine
    args = parser.parse_args()
    if args.only == list(SECTIONS):
        args.only = list(SECTIONS[:-1])  # trees only with --tree
    args.euclid, args.pass_n, args.check_n = (100_000, 16), 1_000_000, 100_000
    args.scale_iters = 3
    if args.quick:
        args.n, args.k, args.iters, args.scale_n = [3000], [4], 3, [5000]
        args.euclid, args.pass_n, args.check_n, args.cross_n = (3000, 4), 5000, 3000, [1000]
        args.rounds = 1
        args.only = [s for s in args.only if s != "compile"]  # a compile takes 15-60 s
    if args.tree and "trees" not in args.only:
        args.only = [*args.only, "trees"]
    for name, path in (t.split("=", 1) for t in args.tree):
        if not (Path(path) / "qgmm" / "__init__.py").is_file():
            parser.error(f"--tree {name}={path}: no qgmm/__init__.py under {path}")
    args.cells = [(int(n), k) for n in args.n for k in args.k]
    args.repeats_for = lambda work: args.repeats or (3 if work < 2e6 else 1)
    notes = ("\nRatios < 1: qgmm is faster. Every ratio compares two runs of this process on "
             "the same data; 'load' is the highest 1-minute load average seen (2 cores).\n")
    run_sections(args, "EM: qgmm vs scikit-learn and gmr",
                 {s: globals()[f"section_{s}"] for s in SECTIONS}, notes)


if __name__ == "__main__":
    main()
