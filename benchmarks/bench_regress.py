"""Regression: GMR and conditioning against gmr, products of mixtures, task-parameterised GMR.

Sections (``--only`` picks some), each timed once per qgmm backend in this process:

- ``gmr``: K = 16 models fitted once (not timed) on pose data. ``QGMM.regress``
  position -> orientation on the pose model (one query; 10^5 queries with and without
  covariances), and on the Euclidean model ``Space(p=3, r=3)`` fitted to the same data
  flattened to 6-D against gmr's ``GMM`` holding exactly its parameters:
  ``GMM.predict`` (means) and ``GMM.condition`` (the conditional mixture of one query)
  against ``regress(covariance=False)`` and ``QGMM.condition``. The means must agree.
- ``product``: ``qgmm.product`` of a 16- and an 8-component model (narrow x wide pose
  components: cubature; wide x wide: Gauss-Hermite; Euclidean: closed form), against
  ``gaussian.precision_cholesky`` of the 128 pair covariances.
- ``tp``: ``TaskParameterizedQGMM`` (P = 2 frames, K = 10): the fit of 200
  demonstrations x 200 steps against one ``score_samples`` of its samples, and a
  reproduction of 200 steps against one ``regress`` of the same steps.

    python benchmarks/bench_regress.py --out benchmarks/results/regress.md
    python benchmarks/bench_regress.py --only gmr --backend numba
"""

from __future__ import annotations

import sys
import time
import warnings

import numpy as np
from common import (
    base_parser,
    flatten_poses,
    fmt_n,
    fmt_time,
    latency,
    load1,
    make_pose_data,
    markdown_table,
    median_time,
    on_backends,
    ratio,
    run_sections,
)

from qgmm import QGMM, Space, gaussian, product
from qgmm import quaternion as Q

POSE = Space(position=3, orientation="quaternion")
SECTIONS = ("gmr", "product", "tp")


def section_gmr(args, names) -> str:
    from gmr import GMM

    K, M = 16, args.queries
    X = make_pose_data(args.train, seed=3)
    E = flatten_poses(X)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pose = QGMM(POSE, K, max_iter=30, random_state=0).fit(X)
        euclid = QGMM(Space(p=3, r=3), K, max_iter=30, random_state=0).fit(E)
    ref = GMM(K, priors=euclid.weights_, means=euclid.means_, covariances=euclid.covariances_)
    P = make_pose_data(M, seed=4)[:, :3]
    p1, idx = P[0], np.array([0, 1, 2])
    reps, calls = args.repeats or 5, args.calls

    def one(fn):
        return lambda: latency(fn, calls)[0]

    def batch(fn):
        return lambda: median_time(fn, reps).median

    cases = [  # what, qgmm call, gmr peer (or None)
        ("pose: one query, mean + covariance", one(
            lambda: pose.regress({"position": p1}, "orientation")), None),
        (f"pose: {fmt_n(M)} queries, mean + covariance", batch(
            lambda: pose.regress({"position": P}, "orientation")), None),
        (f"pose: {fmt_n(M)} queries, means only", batch(
            lambda: pose.regress({"position": P}, "orientation", covariance=False)), None),
        ("6-D: one query, means only vs gmr predict", one(
            lambda: euclid.regress({"p": p1}, "r", covariance=False)),
         one(lambda: ref.predict(idx, p1[None]))),
        (f"6-D: {fmt_n(M)} queries, means only vs gmr predict", batch(
            lambda: euclid.regress({"p": P}, "r", covariance=False)),
         batch(lambda: ref.predict(idx, P))),
        ("6-D: one query, conditional mixture vs gmr condition", one(
            lambda: euclid.condition({"p": p1}, "r")), one(lambda: ref.condition(idx, p1))),
        ("pose: one query, conditional mixture", one(
            lambda: pose.condition({"position": p1}, "orientation")), None),
    ]
    rows = []
    for what, ours, peer in cases:
        t = on_backends(names, ours)
        g = peer() if peer else float("nan")
        rows.append([what, *(fmt_time(t[b]) for b in names), fmt_time(g),
                     *(ratio(t[b], g) if peer else "" for b in names), f"{load1():.1f}"])
        print(rows[-1], file=sys.stderr, flush=True)
    agree = np.abs(euclid.regress({"p": P[:2000]}, "r").mean - ref.predict(idx, P[:2000])).max()
    return (f"### GMR, K = {K}, position -> orientation (models fitted on {fmt_n(args.train)} "
            "samples)\n\n" + markdown_table(
                ["what", *(f"qgmm {b}" for b in names), "gmr",
                 *(f"{b} / gmr" for b in names), "load"], rows)
            + f"\nqgmm's 6-D means and gmr's agree to {agree:.1e} (max abs, 2000 queries). One "
            f"query: median of {calls} calls; batches: median of {reps}.\n")


def _pose_model(K: int, angle_sd_deg: float, pos_sd: float, seed: int) -> QGMM:
    rng = np.random.default_rng(seed)
    sd = np.r_[[pos_sd] * 3, [np.radians(angle_sd_deg)] * 3]
    covs = []
    for _ in range(K):
        A = rng.normal(size=(6, 6))
        S = A @ A.T / 6 + np.eye(6)
        d = np.sqrt(np.diag(S))
        covs.append(S / np.outer(d, d) * np.outer(sd, sd))
    means = np.column_stack([rng.normal(scale=0.3, size=(K, 3)), Q.random(K, rng)])
    return QGMM.from_parameters(POSE, rng.dirichlet(np.ones(K)), means, np.array(covs))


def _euclidean_model(K: int, seed: int) -> QGMM:
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(K, 6, 6))
    covs = A @ A.transpose(0, 2, 1) / 6 + 0.1 * np.eye(6)
    return QGMM.from_parameters(Space(x=6), rng.dirichlet(np.ones(K)), rng.normal(size=(K, 6)),
                                covs)


def section_product(args, names) -> str:
    reps = args.repeats or (3 if args.quick else 20)
    cases = [("pose, reach 20° x grasp 5°", _pose_model(16, 20, 0.15, 1),
              _pose_model(8, 5, 0.01, 2)),
             ("pose, 40° x 40°", _pose_model(16, 40, 0.15, 1), _pose_model(8, 40, 0.15, 2)),
             ("Euclidean (6-D)", _euclidean_model(16, 1), _euclidean_model(8, 2))]
    rows = []
    for what, a, b in cases:
        covs = np.asarray(product(a, b)[0].covariances_)
        t = on_backends(names, lambda a=a, b=b: median_time(lambda: product(a, b), reps).median)
        peer = median_time(lambda c=covs: gaussian.precision_cholesky(c, "full"), reps).median
        rows.append([what, *(fmt_time(t[n]) for n in names), fmt_time(peer),
                     *(ratio(t[n], peer) for n in names), f"{load1():.1f}"])
    return ("### `product` of 16 x 8 components, median of "
            f"{reps}; peer: `precision_cholesky` of the 128 pair covariances\n\n"
            + markdown_table(["case", *names, "peer", *(f"{n} / peer" for n in names),
                              "load"], rows))


def section_tp(args, names) -> str:
    from qgmm.experiments import task_frames as tf
    from qgmm.tp import TaskParameterizedQGMM

    n_demos, steps = (20, 50) if args.quick else (200, 200)
    reps = args.repeats or (2 if args.quick else 5)
    demos = tf.make_demonstrations(n_demos, np.random.default_rng(0), steps=steps)
    rng = np.random.default_rng(1)
    sp, sq = tf.start_poses(1, rng)
    op, oq = tf.object_poses(1, rng, "yaw beyond")
    fp, fq = np.stack([sp[0], op[0]]), np.stack([sq[0], oq[0]])
    times = np.linspace(0.0, tf.DURATION, 200)

    def measure():
        tp = TaskParameterizedQGMM(10, tf.FRAMES)
        tp.fit(demos)  # warm-up (kernels, caches)
        t0 = time.perf_counter()
        tp.fit(demos)
        fit = time.perf_counter() - t0
        samples, _ = tp.samples(demos)
        score = median_time(lambda: tp.model_.score_samples(samples), reps).median
        rep = median_time(lambda: tp.reproduce(fp, fq, times), 20 * reps, warmup=5).median
        peer = median_time(lambda: tp.model_.regress({"time": times[:, None]},
                                                     ["position_0", "orientation_0"]),
                           20 * reps, warmup=5).median
        return fit, score, rep, peer

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t = on_backends(names, measure)
    rows = [[f"fit {n_demos} demos x {steps} steps", *(fmt_time(t[n][0]) for n in names),
             "score_samples of its samples", *(fmt_time(t[n][1]) for n in names),
             *(ratio(t[n][0], t[n][1]) for n in names)],
            ["reproduce 200 steps", *(fmt_time(t[n][2]) for n in names),
             "regress of one frame, 200 steps", *(fmt_time(t[n][3]) for n in names),
             *(ratio(t[n][2], t[n][3]) for n in names)]]
    return (f"### Task-parameterised QGMM, P = 2, K = 10 (load {load1():.1f})\n\n"
            + markdown_table(["what", *names, "peer", *(f"peer {n}" for n in names),
                              *(f"{n} / peer" for n in names)], rows))


def main() -> None:
    parser = base_parser(__doc__.splitlines()[0], backends=True, sections=SECTIONS)
    parser.add_argument("--queries", type=int, default=100_000)
    parser.add_argument("--calls", type=int, default=2000, help="single queries timed")
    parser.add_argument("--train", type=int, default=50_000, help="samples to fit the models")
    args = parser.parse_args()
    if args.quick:
        args.queries, args.calls, args.train = 2000, 100, 3000
    notes = ("\nRatios < 1: qgmm is faster than the peer measured in the same process. "
             "'load' = 1-minute load average after the row (2 cores).\n")
    run_sections(args, "Regression: GMR vs gmr, products, task-parameterised GMR",
                 {s: globals()[f"section_{s}"] for s in SECTIONS}, notes)


if __name__ == "__main__":
    main()
