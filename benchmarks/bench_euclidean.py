"""Euclidean-only QGMM vs scikit-learn on identical 6-D data: time per iteration, log-likelihood.

Both fit the same ``(N, 6)`` array (position + rotation vector of the pose data
of ``bench_em.py``) with full covariances, ``tol=0``, ``n_init=1``, the same
``max_iter`` and exactly the same starting parameters (the weights, means and
covariances of one hard partition: QGMM via ``init_labels``, scikit-learn via
``weights_init/means_init/precisions_init``). Since EM is deterministic, both
then follow the same trajectory, so the fitted mean log-likelihoods
(``score(E)`` of the final models) must agree to rounding; the table shows
them and their relative difference.

Time per iteration as in ``bench_em.py``: ``(T(max_iter=n) - T(max_iter=1)) /
(n_iter_(n) - n_iter_(1))``, median of the repetitions.

    python benchmarks/bench_euclidean.py
    python benchmarks/bench_euclidean.py --quick
"""

from __future__ import annotations

import warnings

import numpy as np
from common import (
    apply_thread_limit,
    base_parser,
    emit,
    environment_report,
    euclidean_params_from_labels,
    flatten_poses,
    fmt_n,
    fmt_time,
    hard_labels,
    make_pose_data,
    markdown_table,
    per_iteration,
    qgmm_fit,
    sklearn_fit,
)

from qgmm import Space

SPACE = Space(x=6)
HEADERS = ["N", "K", "QGMM / iter", "sklearn / iter", "ratio QGMM/sklearn", "iterations",
           "log-lik QGMM", "log-lik sklearn", "rel. diff", "reps", "load"]


def main() -> None:
    parser = base_parser(__doc__.splitlines()[0])
    parser.add_argument("--n", type=float, nargs="+", default=[1e4, 1e5, 1e6])
    parser.add_argument("--k", type=int, nargs="+", default=[4, 16])
    parser.add_argument("--iters", type=int, default=5, help="max_iter of the long fit")
    parser.add_argument("--big-repeats", type=int, default=2,
                        help="repetitions when N*K >= 3.2e7 (the largest cells)")
    args = parser.parse_args()
    if args.quick:
        args.n, args.k, args.iters = [3000], [4], 3
    repeats = args.repeats or 3
    apply_thread_limit(args.blas_threads)
    header = environment_report("Euclidean-only QGMM vs scikit-learn on identical 6-D data")
    print(header, flush=True)

    rows = []
    for n_float in args.n:
        N = int(n_float)
        E = flatten_poses(make_pose_data(N, seed=1))
        for K in args.k:
            reps = repeats if N * K < 3.2e7 else min(repeats, args.big_repeats)
            labels = hard_labels(E, K, seed=2)
            w, mu, covs = euclidean_params_from_labels(E, labels, K)
            init = (w, mu, np.linalg.inv(covs))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # ConvergenceWarning: tol=0 on purpose
                q = per_iteration(lambda n, E=E, lab=labels, K=K: qgmm_fit(SPACE, E, lab, K, n),
                                  args.iters, reps)
                s = per_iteration(lambda n, E=E, init=init, K=K: sklearn_fit(E, init, K, n),
                                  args.iters, reps)
            ll_q, ll_s = q.model.score(E), s.model.score(E)
            rows.append([
                fmt_n(N), K, fmt_time(q.median), fmt_time(s.median),
                f"{q.median / s.median:.2f}", f"{q.iterations}/{s.iterations}",
                f"{ll_q:.10f}", f"{ll_s:.10f}", f"{abs(ll_q - ll_s) / abs(ll_s):.1e}", reps,
                f"{max(q.load, s.load):.1f}",
            ])
            print(markdown_table(HEADERS, rows[-1:]).splitlines()[-1], flush=True)

    notes = (
        "\nlog-lik = mean log-likelihood of the data under the final model of the long fit "
        f"(max_iter = {args.iters}, same start for both). per iteration = (T(n) - T(1)) / "
        "(iterations(n) - iterations(1)), median of the repetitions after one warm-up fit. "
        "'load' = highest 1-minute load average during the cell (2 cores).\n")
    emit(header + markdown_table(HEADERS, rows) + notes, args.out)


if __name__ == "__main__":
    main()
