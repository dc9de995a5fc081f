"""EM on Dask: a LocalCluster against the in-memory fit, and a fit from an on-disk store.

Part 1 (``--n``): the same ``N`` poses (K components, ``--block`` rows per
block) fitted in memory and on a ``LocalCluster`` of ``--workers`` processes
with one thread each (the data generated on the workers and persisted there),
and on dask's threaded scheduler without a client; all three start from the
same means (``means_init``), so their results must agree to rounding (the
largest difference of the means is reported). Seconds per iteration are the
median interval between consecutive ``fit`` callbacks (so the initialisation
and the final scoring pass are not in it). The scheduler overhead per
iteration is measured twice: (a) the same fit on ``--block / 1000``-times
smaller blocks (same number of blocks and tasks, negligible arithmetic), and
(b) on the real data, the interval minus the busiest worker's task time in it
(from the task stream).

Part 2 (``--store-n``): ``N`` poses written block by block to a folder of NPZ
files (float64, ``--store-block`` rows per file) under ``--tmp``, then fitted
with ``qgmm.distributed.from_npz_folder`` on the cluster with k-means++
initialisation (a random subsample gathered from the files) and
``max_iter=--store-iters``: seconds per iteration, the time to the first
callback (initialisation + iteration 1), and the peak RSS of each worker and
of the client. The folder is deleted at the end unless ``--keep-store``.

Part 1 runs once per ``--backend`` (the Dask pass ships the client's backend to the
workers); part 2 and the malloc comparison use the active backend.

    python benchmarks/bench_dask.py --out benchmarks/results/dask.md
    python benchmarks/bench_dask.py --n 10000000 --store-n 0 --backend numba
    python benchmarks/bench_dask.py --n 0 --store-n 100000000 --store-block 1000000 --tmp /tmp
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
from common import (
    backends,
    base_parser,
    emit,
    environment_report,
    fmt_n,
    load1,
    markdown_table,
    peak_rss_bytes,
)

from qgmm import QGMM, ConvergenceWarning, Space
from qgmm import quaternion as Q

SPACE = Space(position=3, orientation="quaternion")


def pose_block(index: int, rows: int, seed: int = 0, n_clusters: int = 8) -> np.ndarray:
    """``(rows, 7)`` poses of block ``index``: the same 8-cluster mixture for every block
    (cluster parameters from ``seed``), samples from ``(seed, index)``."""
    rng = np.random.default_rng(seed)
    pos_means = rng.uniform(-0.5, 0.5, size=(n_clusters, 3))
    pos_sd = rng.uniform(0.05, 0.15, size=n_clusters)
    rot_means = Q.random(n_clusters, rng)
    rot_sd = rng.uniform(0.1, 0.4, size=n_clusters)
    rng = np.random.default_rng([seed, index])
    labels = rng.integers(n_clusters, size=rows)
    out = np.empty((rows, 7))
    out[:, :3] = pos_means[labels] + pos_sd[labels, None] * rng.standard_normal((rows, 3))
    d = rot_sd[labels, None] * rng.standard_normal((rows, 3))
    out[:, 3:] = Q.canonical(Q.exp_map(rot_means[labels], d))
    return out


def block_sizes(n: int, block: int) -> list[int]:
    return [min(block, n - s) for s in range(0, n, block)]


def dask_poses(n: int, block: int):
    import dask
    import dask.array as da

    parts = [da.from_delayed(dask.delayed(pose_block)(i, rows), shape=(rows, 7), dtype=float)
             for i, rows in enumerate(block_sizes(n, block))]
    return da.concatenate(parts)


class Stamps:
    """Callback that records the time of each EM iteration."""

    def __init__(self) -> None:
        self.times: list[float] = []

    def __call__(self, progress) -> None:
        self.times.append(time.perf_counter())

    def per_iteration(self) -> float:
        return float(np.median(np.diff(self.times))) if len(self.times) > 1 else float("nan")


def fit(X, K: int, iters: int, means, **kwargs) -> tuple[QGMM, Stamps, float]:
    stamps = Stamps()
    # the seed matters even with means_init: it draws the subsample that sets the start's
    # covariances when N > INIT_MAX_SAMPLES
    model = QGMM(SPACE, K, max_iter=iters, tol=0.0, means_init=means, random_state=0,
                 **kwargs)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        model.fit(X, callback=stamps)
    return model, stamps, time.perf_counter() - t0


def worker_peak_rss(client) -> list[float]:
    """Peak RSS (GiB) of each worker process: VmHWM, which starts afresh with the worker's
    address space (``ru_maxrss`` survives exec on Linux, so a worker spawned by a client that
    had grown to 2.6 GiB reported 2.6 GiB whatever it used)."""
    def vm_hwm() -> int:  # defined here so that it pickles by value for the workers
        for line in open("/proc/self/status").read().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
        return 0

    peaks = client.run(vm_hwm)
    return [v / 2**30 for _, v in sorted(peaks.items())]


def busiest_worker_time(records, t_start: float, t_stop: float) -> float:
    """Seconds the busiest worker spent in tasks between two wall-clock times (time.time)."""
    busy: dict[str, float] = {}
    for rec in records:
        for ss in rec["startstops"]:
            if ss["action"] != "compute":
                continue
            lo, hi = max(ss["start"], t_start), min(ss["stop"], t_stop)
            if hi > lo:
                busy[rec["worker"]] = busy.get(rec["worker"], 0.0) + hi - lo
    return max(busy.values(), default=0.0)


def cluster(workers: int):
    from distributed import Client, LocalCluster

    lc = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      dashboard_address=":0", silence_logs=40)
    return lc, Client(lc)


def tiny_overhead(n: int, K: int, block: int, iters: int) -> Stamps:
    """Seconds per iteration on the active client for blocks 1000x smaller (same tasks)."""
    from distributed import wait

    from qgmm import kernels

    tiny = dask_poses(max(K, n // 1000), max(K, block // 1000)).persist()
    wait(tiny)
    with kernels.set_backend("numpy"):
        fit(tiny, K, 2, tiny[:K].compute())  # warm-up
        _, stamps, _ = fit(tiny, K, max(iters, 5), tiny[:K].compute())
    return stamps


def overhead_only(args) -> str:
    lc, client = cluster(args.workers)
    with lc, client:
        stamps = tiny_overhead(args.n, args.k, args.block, args.iters)
    n_blocks = len(block_sizes(args.n, args.block))
    return (f"Scheduler overhead alone (LocalCluster, {args.workers} workers, {n_blocks} blocks "
            f"of {max(args.k, args.block // 1000)} rows, K = {args.k}, numpy backend): "
            f"{stamps.per_iteration():.3f} s per iteration (median of "
            f"{len(stamps.times) - 1} intervals); 1-minute load average {load1():.2f}.\n")


def part_memory_vs_cluster(args, names) -> str:
    import dask
    from distributed import get_task_stream, wait

    import qgmm

    n, K, block, iters = args.n, args.k, args.block, args.iters
    X = np.concatenate([pose_block(i, rows) for i, rows in enumerate(block_sizes(n, block))])
    means = X[np.linspace(0, n - 1, K).astype(int)]
    rows, loads = [], [load1()]
    mem = {}
    for b in names:
        with qgmm.set_backend(b):
            mem[b] = fit(X, K, iters, means)
        loads.append(load1())
        model, stamps, total = mem[b]
        rows.append(["in memory, 1 process", b, f"{stamps.per_iteration():.3f}", "1.00",
                     f"{total:.1f}", "-", f"{peak_rss_bytes() / 2**30:.2f} (this process)"])
    ref = mem[names[0]][0].means_

    if not args.no_threads:
        for b in names:
            with dask.config.set(scheduler="threads", num_workers=args.workers), \
                    qgmm.set_backend(b):
                thr, thr_t, thr_total = fit(dask_poses(n, block).persist(), K, iters, means)
            loads.append(load1())
            rows.append([f"dask threaded scheduler, {args.workers} threads", b,
                         f"{thr_t.per_iteration():.3f}",
                         f"{thr_t.per_iteration() / mem[b][1].per_iteration():.2f}",
                         f"{thr_total:.1f}", f"{np.abs(thr.means_ - ref).max():.1e}", "-"])
            del thr

    lc, client = cluster(args.workers)
    overheads: list[float] = []
    with lc, client:
        Xd = dask_poses(n, block).persist()
        wait(Xd)
        for b in names:
            with get_task_stream(client) as stream, qgmm.set_backend(b):
                wall0 = time.time()
                clu, clu_t, clu_total = fit(Xd, K, iters, means)
            loads.append(load1())
            # wall-clock times of the callbacks: perf_counter offsets from the fit start
            offset = wall0 - (clu_t.times[0] - (clu_total - (clu_t.times[-1] - clu_t.times[0])))
            walls = [offset + t for t in clu_t.times]
            overheads += [(y - x) - busiest_worker_time(stream.data, x, y)
                          for x, y in zip(walls[:-1], walls[1:], strict=True)]
            rss = worker_peak_rss(client)
            rows.append([f"LocalCluster, {args.workers} worker processes x 1 thread", b,
                         f"{clu_t.per_iteration():.3f}",
                         f"{clu_t.per_iteration() / mem[b][1].per_iteration():.2f}",
                         f"{clu_total:.1f}", f"{np.abs(clu.means_ - ref).max():.1e}",
                         " / ".join(f"{r:.2f}" for r in rss)])
        del Xd
        tiny_t = tiny_overhead(n, K, block, iters)
    n_blocks = len(block_sizes(n, block))
    text = [f"### {fmt_n(n)} poses, K = {K}, {n_blocks} blocks of {fmt_n(block)} rows, "
            f"{iters} iterations (tol = 0), same means_init", "",
            markdown_table(["run", "backend", "s / iteration",
                            "ratio to in memory (same backend)", "whole fit (s)",
                            f"max abs diff of means to in-memory {names[0]}",
                            "peak RSS (GiB)"], rows),
            f"Scheduler overhead per iteration (LocalCluster, {n_blocks} blocks, "
            f"{2 * n_blocks + 2} tasks and 3 graph submissions per iteration): "
            f"(a) {tiny_t.per_iteration():.3f} s with blocks 1000x smaller (numpy backend: "
            "numba's parallel launches would add their own latency); "
            f"(b) {np.median(overheads):.3f} s = interval minus the busiest worker's task time "
            f"on the real data (median over {len(overheads)} iterations).",
            "", f"1-minute load average during the runs: {max(loads):.2f} (highest seen); "
            "the client, scheduler and workers count in it (2 CPUs); ratios matter more than "
            "seconds.", ""]
    return "\n".join(text)


def part_store(args) -> str:
    from qgmm.distributed import from_npz_folder

    n, K, block, iters = args.store_n, args.k, args.store_block, args.store_iters
    reuse = args.store is not None and any(Path(args.store).glob("part*.npz"))
    root = Path(args.store) if args.store is not None else \
        Path(tempfile.mkdtemp(prefix="qgmm_store_", dir=args.tmp))
    root.mkdir(parents=True, exist_ok=True)
    loads = [load1()]
    try:
        t0 = time.perf_counter()
        if not reuse:  # the same files as an earlier run with the same --store-n/--store-block
            for i, rows in enumerate(block_sizes(n, block)):
                np.savez(root / f"part{i:05d}.npz", X=pose_block(i, rows, seed=1))
        gen = time.perf_counter() - t0
        size = sum(f.stat().st_size for f in root.glob("*.npz")) / 2**30
        loads.append(load1())
        lc, client = cluster(args.workers)
        with lc, client:
            X = from_npz_folder(root, SPACE)
            if X.shape[0] != n:
                raise SystemExit(f"{root} holds {X.shape[0]} poses, not --store-n {n}")
            stamps = Stamps()
            model = QGMM(SPACE, K, max_iter=iters, tol=0.0, random_state=0)
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                model.fit(X, callback=stamps)
            total = time.perf_counter() - t0
            loads.append(load1())
            rss = worker_peak_rss(client)
    finally:
        if not args.keep_store and args.store is None:
            shutil.rmtree(root, ignore_errors=True)
    first = stamps.times[0] - t0
    per_iter = stamps.per_iteration()
    rows = [[fmt_n(n), f"{len(block_sizes(n, block))} x {fmt_n(block)}", f"{size:.2f}",
             "(reused)" if reuse else f"{gen:.1f}", f"{first:.1f}", f"{per_iter:.2f}",
             f"{total:.1f}",
             " / ".join(f"{r:.2f}" for r in rss), f"{peak_rss_bytes() / 2**30:.2f}"]]
    return "\n".join([
        f"### {fmt_n(n)} poses from an NPZ folder on disk, K = {K}, {args.workers} worker "
        f"processes x 1 thread, max_iter = {iters}, k-means++ initialisation", "",
        markdown_table(["N", "files x rows", "store (GiB)", "writing (s)",
                        "init + iteration 1 (s)", "s / iteration", "whole fit (s)",
                        "peak RSS per worker (GiB)", "client peak RSS (GiB)"], rows),
        f"1-minute load average during the run: {max(loads):.2f} (highest seen).", ""])


def malloc_child(rows: int, K: int, repeats: int) -> None:
    """Run in a process started with MALLOC_TRIM_THRESHOLD_=65536 (as dask's workers):
    time one block's pass 1 + pass 2 at glibc's frozen 128 KiB mmap threshold and at
    qgmm's WORKER_MMAP_THRESHOLD, interleaved; prints ``seconds_128k seconds_64m`` per repeat."""
    import ctypes

    import qgmm.distributed as qd

    libc = ctypes.CDLL("libc.so.6")
    X = pose_block(0, rows)
    model = QGMM(SPACE, K, max_iter=1, tol=0.0, means_init=X[:K])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        model.fit(X[:20_000])
    from qgmm import _em

    estep = _em.estep_at(SPACE, (model.weights_, model.means_, model.covariances_),
                         model.covariance_type)
    base = {"space": SPACE, "source": _em.Posterior(estep), "chunk_size": 2048,
            "mmap_threshold": None, "means": model.means_,
            "covariance_type": model.covariance_type,
            "backend": "numpy"}  # the numpy kernel is the one malloc slows
    for _ in range(repeats):
        times = []
        for threshold in (128 * 1024, qd.WORKER_MMAP_THRESHOLD):
            libc.mallopt(ctypes.c_int(-3), ctypes.c_int(threshold))
            t0 = time.perf_counter()
            qd._first_block(X, None, None, {**base, "keep": False}, 0, 0)
            qd._second_block(X, None, None, None, base, 0, 0)
            times.append(time.perf_counter() - t0)
        print(*times, flush=True)


def part_malloc(args) -> str:
    import os
    import subprocess

    import qgmm.distributed as qd

    rows, K, repeats = (20_000, 4, 2) if args.quick else (200_000, args.k, 5)
    env = {**os.environ, "MALLOC_TRIM_THRESHOLD_": "65536"}
    proc = subprocess.run([sys.executable, __file__, "--malloc-child", str(rows), str(K),
                           str(repeats)], env=env, capture_output=True, text=True, check=True)
    pairs = np.array([[float(v) for v in line.split()] for line in proc.stdout.splitlines()])
    ratio = np.median(pairs[:, 0] / pairs[:, 1])
    return "\n".join([
        f"### Malloc on dask workers: one block of {fmt_n(rows)} poses, K = {K}, pass 1 + "
        f"pass 2, in a process with MALLOC_TRIM_THRESHOLD_=65536", "",
        markdown_table(["mmap threshold", "median s", "ratio"], [
            ["128 KiB (glibc frozen by the variable, as on a dask worker)",
             f"{np.median(pairs[:, 0]):.3f}", f"{ratio:.2f}"],
            [f"{qd.WORKER_MMAP_THRESHOLD // 2**20} MiB (set by qgmm.distributed on the worker)",
             f"{np.median(pairs[:, 1]):.3f}", "1.00"]]),
        f"Interleaved, {repeats} repeats; the ratio is the median of the per-repeat ratios. "
        f"1-minute load average: {load1():.2f}.", ""])


def main() -> None:
    if len(sys.argv) == 5 and sys.argv[1] == "--malloc-child":
        malloc_child(*map(int, sys.argv[2:]))
        return
    parser = base_parser(__doc__.splitlines()[0], backends=True)
    parser.add_argument("--n", type=int, default=2_000_000, help="poses for part 1 (0: skip)")
    parser.add_argument("--k", type=int, default=16)
    parser.add_argument("--block", type=int, default=250_000, help="rows per block (part 1)")
    parser.add_argument("--iters", type=int, default=3, help="EM iterations (part 1)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--store-n", type=int, default=2_000_000,
                        help="poses for part 2 (0: skip)")
    parser.add_argument("--store-block", type=int, default=500_000, help="rows per file")
    parser.add_argument("--store-iters", type=int, default=2)
    parser.add_argument("--tmp", default=None, help="where part 2 writes its store")
    parser.add_argument("--keep-store", action="store_true")
    parser.add_argument("--store", default=None,
                        help="part 2's folder: written if it has no part*.npz, else reused "
                             "(it must then hold --store-n poses); never deleted")
    parser.add_argument("--no-malloc", action="store_true", help="skip the malloc comparison")
    parser.add_argument("--overhead-only", action="store_true",
                        help="part 1: only the scheduler overhead on tiny blocks")
    parser.add_argument("--no-threads", action="store_true",
                        help="part 1 without the threaded-scheduler run")
    args = parser.parse_args()
    if args.quick:
        args.n, args.k, args.block, args.iters = 40_000, 4, 10_000, 3
        args.store_n, args.store_block = 20_000, 5_000
    names = backends(args)
    out = [environment_report("EM on Dask")]
    if not args.no_malloc:
        out.append(part_malloc(args))
    if args.overhead_only:
        out.append(overhead_only(args))
    elif args.n:
        out.append(part_memory_vs_cluster(args, names))
    if args.store_n:
        out.append(part_store(args))
    emit("\n".join(out), args.out)


if __name__ == "__main__":
    main()
