"""Shared helpers for the benchmark scripts: machine report, backends, timers, data, tables.

Every script prints (and with ``--out`` writes) a Markdown document made of a
header from :func:`environment_report` (machine, library versions, BLAS
threads and kernel as threadpoolctl sees them, the OpenBLAS environment
variables, the git commit and the load average) and one or more tables from
:func:`markdown_table`. Scripts that time qgmm on both compute backends take
``--backend numpy numba`` (:func:`base_parser`) and run each measurement once
per backend in the same process (:func:`backends`, :func:`on_backends`).

Timings use ``time.perf_counter``; :func:`median_time` runs warm-up calls
first and reports the median of the repetitions. The machine has 2 cores
shared with other work, so every row also records the 1-minute load average
(``os.getloadavg``) at the time it was measured.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent

if str(REPO) not in sys.path:  # fallback when qgmm is not installed (pip install -e .)
    sys.path.append(str(REPO))

OPENBLAS_VARS = ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE", "OPENBLAS_NUM_THREADS",
                 "OMP_NUM_THREADS", "MKL_NUM_THREADS")


# --------------------------------------------------------------- reporting
def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _cpu_flags() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
                wanted = ("avx2", "fma", "avx512f", "avx512dq", "avx512vl")
                return " ".join(f for f in wanted if f in flags) or "none of avx2/fma/avx512"
    except OSError:
        pass
    return "unknown"


def _mem_total_gib() -> float:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) / 2**20
    except OSError:
        pass
    return float("nan")


#: The files whose speed these benchmarks measure.
CORE_FILES = tuple(f"qgmm/{n}.py" for n in ("mixture", "regression", "tangent", "quaternion",
                                             "gaussian", "space", "__init__"))


def git_commit() -> str:
    """Short commit hash of the work tree, with a note if the core has local edits.

    If ``qgmm`` is imported from somewhere else (e.g. ``PYTHONPATH`` pointing at a
    ``git archive`` of another commit), that path is reported, with the commit named by
    the environment variable ``QGMM_BENCH_COMMIT``.
    """
    import qgmm

    source = Path(qgmm.__file__).resolve().parent
    if source != REPO / "qgmm":
        label = os.environ.get("QGMM_BENCH_COMMIT", "unknown commit")
        return f"{label} (qgmm imported from {source})"
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO,
                              capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", *CORE_FILES], cwd=REPO,
                               capture_output=True, text=True, check=True).stdout.strip()
        core = subprocess.run(["git", "log", "-1", "--format=%h", "--", *CORE_FILES], cwd=REPO,
                              capture_output=True, text=True, check=True).stdout.strip()
        return (f"{head} (EM/GMR core last changed in {core})"
                + (" +uncommitted changes in the core" if dirty else ""))
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def load_average() -> str:
    """The 1, 5 and 15-minute load averages, e.g. ``'1.02 0.87 0.55'``."""
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


def load1() -> float:
    """The 1-minute load average (2 cores: above 1 means another job shares the CPUs)."""
    try:
        return os.getloadavg()[0]
    except OSError:
        return float("nan")


def _versions() -> list[tuple[str, str]]:
    out = [("python", platform.python_version())]
    for name in ("numpy", "numba", "scipy", "sklearn", "gmr", "yourdfpy", "qgmm",
                 "threadpoolctl"):
        try:
            module = __import__(name)
            out.append((name, getattr(module, "__version__", "?")))
        except ImportError:
            out.append((name, "not installed"))
    return out


def blas_info() -> list[dict]:
    """threadpoolctl's view of the loaded BLAS/OpenMP libraries (numpy is imported first)."""
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return []
    import scipy.linalg  # noqa: F401  (load scipy's BLAS too, if it has its own)

    return threadpool_info()


def environment_report(title: str, command: str | None = None) -> str:
    """Markdown header: title, command, date, machine, versions, BLAS, env vars, commit, load."""
    if command is None:
        script = Path(sys.argv[0]).resolve()
        try:
            script = script.relative_to(REPO)
        except ValueError:
            pass
        command = "python " + " ".join([str(script), *sys.argv[1:]])
    lines = [f"## {title}", ""]
    lines.append(f"- command: `{command}`")
    lines.append(f"- date: {_dt.datetime.now().isoformat(timespec='seconds')}")
    lines.append(f"- git commit: {git_commit()}")
    lines.append(f"- machine: {platform.system()} {platform.machine()}, {_cpu_model()} "
                 f"({_cpu_flags()}), {os.cpu_count()} logical CPUs, "
                 f"{_mem_total_gib():.1f} GiB RAM")
    lines.append("- versions: " + ", ".join(f"{n} {v}" for n, v in _versions()))
    for lib in blas_info():
        lines.append(
            f"- threadpool: {lib.get('internal_api')} {lib.get('version', '')} "
            f"kernel={lib.get('architecture', 'n/a')} threads={lib.get('num_threads')} "
            f"({Path(lib.get('filepath', '')).name})")
    env = ", ".join(f"{v}={os.environ[v]!r}" if v in os.environ else f"{v} unset"
                    for v in OPENBLAS_VARS)
    lines.append(f"- environment: {env}")
    if "numba" in sys.modules:
        lines.append(f"- numba threads: {sys.modules['numba'].get_num_threads()}")
    lines.append(f"- load average at start (1/5/15 min): {load_average()}")
    lines.append("")
    return "\n".join(lines)


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A GitHub Markdown table; floats are printed as given (format them before)."""
    out = ["| " + " | ".join(map(str, headers)) + " |",
           "| " + " | ".join("---" for _ in headers) + " |"]
    out += ["| " + " | ".join(map(str, row)) + " |" for row in rows]
    return "\n".join(out) + "\n"


def emit(text: str, out: str | None) -> None:
    """Print the document and, with ``--out``, write it to that file."""
    print(text, flush=True)
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(text)
        print(f"[written to {out}]", file=sys.stderr)


def base_parser(description: str, backends: bool = False,
                sections: Sequence[str] = ()) -> argparse.ArgumentParser:
    """``--quick``, ``--out``, ``--repeats``, ``--blas-threads``; with ``backends``,
    ``--backend`` (qgmm's compute backends to time, each in this process; default both);
    with ``sections``, ``--only`` (some of them; default all)."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--quick", action="store_true",
                        help="tiny sizes (runs in well under 30 s): checks that the script works")
    parser.add_argument("--out", help="also write the Markdown output to this file")
    parser.add_argument("--repeats", type=int, default=None,
                        help="repetitions per measurement (the median is reported)")
    parser.add_argument("--blas-threads", type=int, default=None,
                        help="limit BLAS/OpenMP threads (threadpoolctl) for the whole run")
    if backends:
        parser.add_argument("--backend", nargs="+", choices=["numpy", "numba"],
                            default=["numpy", "numba"],
                            help="qgmm backends to time, one column each (default: both)")
        parser.add_argument("--threads", type=int, default=None,
                            help="numba's and the BLAS libraries' threads for the whole run "
                                 "(default: as the machine sets them)")
    if sections:
        parser.add_argument("--only", nargs="+", choices=sections, default=list(sections),
                            help="run only these sections")
    return parser


def run_sections(args: argparse.Namespace, title: str, sections: dict[str, Callable],
                 notes: str) -> None:
    """Limit threads, load the backends, run ``sections[name](args, backends)`` for each
    name in ``args.only`` (each returns Markdown) and emit the document."""
    apply_thread_limit(args.blas_threads)
    names = backends(args)
    header = environment_report(title)
    print(header, file=sys.stderr, flush=True)
    parts = [fn(args, names) for name, fn in sections.items() if name in args.only]
    emit(header + "\n" + "\n".join(p for p in parts if p) + notes, args.out)


def backends(args: argparse.Namespace) -> list[str]:
    """The requested backends that work here (numba only when it imports), numba's kernels
    compiled or loaded first so that no timing pays for them."""
    from qgmm import kernels

    chosen = [b for b in args.backend if b == "numpy" or kernels.available()]
    if not chosen:
        sys.exit("qgmm: error: numba is not installed; use --backend numpy")
    if getattr(args, "threads", None):
        apply_thread_limit(args.threads)
        if kernels.available():
            import numba

            numba.set_num_threads(min(args.threads, numba.config.NUMBA_NUM_THREADS))
    if "numba" in chosen:
        kernels.warm_up()
    return chosen


def on_backends(names: Sequence[str], fn: Callable[[], object]) -> dict[str, object]:
    """``{backend: fn()}``, ``fn`` called under ``qgmm.set_backend`` of each name in turn."""
    import qgmm

    out = {}
    for name in names:
        with qgmm.set_backend(name):
            out[name] = fn()
    return out


def ratio(a: float, b: float) -> str:
    """``a / b`` to two decimals, 2 significant figures below 0.1 (``'n/a'`` if either is
    missing)."""
    if not (np.isfinite(a) and np.isfinite(b)) or b == 0:
        return "n/a"
    r = a / b
    return f"{r:.2g}" if abs(r) < 0.1 else f"{r:.2f}" if abs(r) < 10 else f"{r:.0f}"


_LIMITER = None


def apply_thread_limit(n: int | None) -> None:
    """Limit BLAS/OpenMP threads for the rest of the process (None: leave as is)."""
    global _LIMITER
    if n is None:
        return
    import scipy.linalg  # noqa: F401  (load every BLAS before limiting)
    from threadpoolctl import threadpool_limits

    _LIMITER = threadpool_limits(limits=n)


# ------------------------------------------------------------------ timing
@dataclass
class Timing:
    """Repeated wall-clock measurements of one thing (seconds)."""

    times: list[float] = field(default_factory=list)
    loads: list[float] = field(default_factory=list)

    @property
    def median(self) -> float:
        return statistics.median(self.times)

    @property
    def load(self) -> float:
        return max(self.loads) if self.loads else float("nan")


def latency(fn, calls: int, warmup: int = 20) -> tuple[float, float, float]:
    """(median, 90th percentile) seconds of ``calls`` single calls of ``fn`` after ``warmup``
    untimed ones, and the 1-minute load average after them."""
    for _ in range(warmup):
        fn()
    times = np.empty(calls)
    for i in range(calls):
        t0 = time.perf_counter()
        fn()
        times[i] = time.perf_counter() - t0
    return float(np.median(times)), float(np.percentile(times, 90)), load1()


def median_time(fn: Callable[[], object], repeats: int = 3, warmup: int = 1) -> Timing:
    """Call ``fn`` ``warmup`` times untimed, then ``repeats`` times timed with ``perf_counter``."""
    for _ in range(warmup):
        fn()
    timing = Timing()
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        timing.times.append(time.perf_counter() - t0)
        timing.loads.append(load1())
    return timing


def fmt_time(seconds: float) -> str:
    """Seconds in a readable unit (µs, ms or s), 3 significant digits."""
    if not np.isfinite(seconds):
        return "n/a"
    if seconds < 1e-3:
        return f"{seconds * 1e6:.3g} µs"
    if seconds < 1.0:
        return f"{seconds * 1e3:.3g} ms"
    return f"{seconds:.3g} s"


# -------------------------------------------------------------------- data
def make_pose_data(n: int, seed: int = 0, n_clusters: int = 8, chunk: int = 1_000_000
                   ) -> np.ndarray:
    """``(n, 7)`` pose samples ``[x, y, z, qw, qx, qy, qz]`` from a mixture of ``n_clusters``.

    Each cluster has a position mean in a 1 m cube with 5-15 cm spread and an
    orientation mean drawn uniformly, with 0.1-0.4 rad of rotation noise
    (``exp_map(mu, d) = exp(d/2) ⊗ mu``) correlated with the position offset,
    so covariances are full. Generated in chunks into one preallocated array,
    so the peak memory of generation is the data itself plus one chunk.
    Quaternions are canonical (w >= 0), as a sensor gives them.
    """
    from qgmm import quaternion as Q

    rng = np.random.default_rng(seed)
    pos_means = rng.uniform(-0.5, 0.5, size=(n_clusters, 3))
    pos_sd = rng.uniform(0.05, 0.15, size=n_clusters)
    rot_means = Q.random(n_clusters, rng)
    rot_sd = rng.uniform(0.1, 0.4, size=n_clusters)
    coupling = rng.normal(scale=1.0, size=(n_clusters, 3, 3))
    out = np.empty((n, 7))
    for start in range(0, n, chunk):
        m = min(chunk, n - start)
        labels = rng.integers(n_clusters, size=m)
        e = rng.standard_normal((m, 3))
        out[start:start + m, :3] = pos_means[labels] + pos_sd[labels, None] * e
        d = rot_sd[labels, None] * (0.6 * rng.standard_normal((m, 3))
                                    + 0.4 * np.einsum("mij,mj->mi", coupling[labels], e))
        q = Q.exp_map(rot_means[labels], d)
        out[start:start + m, 3:] = Q.canonical(q)
    return out


def flatten_poses(X: np.ndarray) -> np.ndarray:
    """6-D Euclidean version of pose data: position and the rotation vector of the
    quaternion (relative to the identity) -- what a user gives scikit-learn."""
    from qgmm import quaternion as Q

    return np.column_stack([X[:, :3], Q.to_rotvec(X[:, 3:])])


def hard_labels(X: np.ndarray, K: int, seed: int = 0) -> np.ndarray:
    """Labels of the nearest of ``K`` random data points (Euclidean, in chunks): a cheap,
    reproducible start shared by both libraries."""
    rng = np.random.default_rng(seed)
    centers = X[rng.choice(X.shape[0], K, replace=False)]
    labels = np.empty(X.shape[0], dtype=np.intp)
    for s in range(0, X.shape[0], 262_144):
        block = X[s:s + 262_144]
        d2 = (block**2).sum(1)[:, None] - 2 * block @ centers.T + (centers**2).sum(1)[None]
        labels[s:s + 262_144] = np.argmin(d2, axis=1)
    # make sure every component has a few members
    for k in range(K):
        if not np.any(labels == k):
            labels[rng.choice(X.shape[0], 10, replace=False)] = k
    return labels


def euclidean_params_from_labels(X: np.ndarray, labels: np.ndarray, K: int,
                                 reg_covar: float = 1e-6):
    """Weights, means, full covariances (+ reg_covar) of a hard partition of Euclidean ``X``:
    the same M-step both libraries run from one-hot responsibilities."""
    D = X.shape[1]
    nk = np.bincount(labels, minlength=K).astype(float)
    means = np.zeros((K, D))
    np.add.at(means, labels, X)
    means /= nk[:, None]
    covs = np.zeros((K, D, D))
    for k in range(K):
        Z = X[labels == k] - means[k]
        covs[k] = Z.T @ Z / nk[k] + reg_covar * np.eye(D)
    return nk / nk.sum(), means, covs


def peak_rss_bytes() -> int:
    """Peak resident set size of this process (VmHWM from /proc/self/status), bytes."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def reset_peak_rss() -> bool:
    """Reset VmHWM to the current RSS (Linux: write 5 to /proc/self/clear_refs)."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


# ------------------------------------------------------------- EM timing
def qgmm_fit(space, X, labels, K, n, **kwargs):
    """Fit ``QGMM(space, K, max_iter=n, tol=0)`` from ``init_labels=labels``.

    Returns ``(seconds, n_iter_, callback intervals (s), model)``.
    """
    import time as _time

    from qgmm import QGMM

    model = QGMM(space, K, max_iter=n, tol=0.0, n_init=1, random_state=0, **kwargs)
    stamps: list[float] = []
    t0 = _time.perf_counter()
    model.fit(X, init_labels=labels, callback=lambda p: stamps.append(_time.perf_counter()))
    seconds = _time.perf_counter() - t0
    return seconds, model.n_iter_, list(np.diff(stamps)), model


def sklearn_fit(E, init, K, n):
    """Fit scikit-learn ``GaussianMixture(K, "full", max_iter=n, tol=0, n_init=1)`` from
    ``init = (weights, means, precisions)``. Returns ``(seconds, n_iter_, None, model)``."""
    from sklearn.mixture import GaussianMixture

    w, mu, prec = init
    model = GaussianMixture(K, covariance_type="full", max_iter=n, tol=0.0, n_init=1,
                            init_params="random_from_data", weights_init=w, means_init=mu,
                            precisions_init=prec, random_state=0)
    t0 = time.perf_counter()
    model.fit(E)
    return time.perf_counter() - t0, model.n_iter_, None, model


@dataclass
class PerIteration:
    """Result of :func:`per_iteration`: seconds per EM iteration by two clocks."""

    wall: float  # wall clock (perf_counter), median of the repetitions
    cpu: float  # this process's CPU time (process_time), median of the repetitions
    iterations: int  # n_iter_ of the long fit
    load: float  # highest 1-minute load average seen
    model: object  # the last long fit


def per_iteration(fit: Callable[[int], tuple], n: int, repeats: int) -> PerIteration:
    """Seconds per EM iteration: median over ``repeats`` of
    ``(T(max_iter=n) - T(max_iter=1)) / (n_iter_(n) - n_iter_(1))``, with T the wall
    clock and, separately, the process CPU time of a whole ``fit(m)`` call.

    ``fit(m)`` fits with ``max_iter=m, tol=0`` and returns ``(seconds, n_iter_,
    callback intervals or None, model)``. One untimed ``fit(1)`` warms up first.
    The difference cancels what every fit pays once (validation, initialisation,
    the final scoring pass), leaving only EM iterations. With one thread per library
    the CPU time is the steadier figure on a shared machine: time spent waiting for a
    core is not in it.
    """
    def timed(m: int):
        t0, c0 = time.perf_counter(), time.process_time()
        _, iterations, _, model = fit(m)
        return time.perf_counter() - t0, time.process_time() - c0, iterations, model

    fit(1)
    wall, cpu, loads = [], [], []
    model = None
    i_n = 0
    for _ in range(repeats):
        w1, c1, i1, _ = timed(1)
        wn, cn, i_n, model = timed(n)
        if i_n <= i1:
            raise RuntimeError(f"fit ran {i_n} iterations with max_iter={n}, tol=0")
        wall.append((wn - w1) / (i_n - i1))
        cpu.append((cn - c1) / (i_n - i1))
        loads.append(load1())
    return PerIteration(float(np.median(wall)), float(np.median(cpu)), i_n, max(loads), model)


def fmt_n(n: float) -> str:
    """``100000 -> '1e5'``, ``20000 -> '2e4'``, ``3000 -> '3e3'``."""
    mantissa, exponent = f"{float(n):.0e}".split("e")
    return f"{mantissa}e{int(exponent)}" if float(mantissa) * 10 ** int(exponent) == n \
        else str(int(n))
