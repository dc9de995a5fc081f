"""Files: pose-file loading (CSV, TUM, NPZ) and model files, time per file.

Issue 3 asks that a 10^6-row CSV loads "in a few seconds" (numpy's fast
paths, no Python loop per cell). Each figure is the median over ``--repeats``
loads of a file written once by ``qgmm.data.save_poses`` (CSV with
``t x y z qw qx qy qz demo`` columns, TUM, NPZ), and of a K = 16 model file
through ``QGMM.save`` / ``qgmm.load``.

    python benchmarks/bench_io.py                 # 10^6 rows
    python benchmarks/bench_io.py --quick         # seconds
    python benchmarks/bench_io.py --out benchmarks/results/io.md
"""

from __future__ import annotations

import tempfile
import warnings
from pathlib import Path

import numpy as np
from common import (
    apply_thread_limit,
    base_parser,
    emit,
    environment_report,
    fmt_time,
    make_pose_data,
    markdown_table,
    median_time,
)

from qgmm import QGMM, Space, load
from qgmm.data import PoseData, load_poses, save_poses


def main() -> None:
    parser = base_parser(__doc__.splitlines()[0])
    parser.add_argument("--rows", type=float, default=1e6)
    args = parser.parse_args()
    rows_n = 20_000 if args.quick else int(args.rows)
    repeats = args.repeats or (2 if args.quick else 3)
    apply_thread_limit(args.blas_threads)
    header = environment_report("Pose files and model files: load times")
    print(header, flush=True)

    X = make_pose_data(rows_n, seed=5)
    data = PoseData(X[:, :3], X[:, 3:], time=np.arange(rows_n) * 0.01,
                    demo=np.arange(rows_n) // 1000)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for suffix in ("csv", "tum", "npz"):
            path = Path(tmp) / f"poses.{suffix}"
            if suffix == "tum":  # TUM has no demo column
                save_poses(path, PoseData(data.positions, data.quaternions, time=data.time))
            else:
                save_poses(path, data)
            size = path.stat().st_size
            timing = median_time(lambda p=path: load_poses(p), repeats=repeats)
            rows.append([f"load {suffix.upper()}", f"{rows_n:,}", f"{size / 1e6:.1f} MB",
                         fmt_time(timing.median), fmt_time(timing.median / rows_n),
                         timing.spread, f"{max(timing.loads):.1f}"])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = QGMM(Space(position=3, orientation="quaternion"), 16, max_iter=5,
                         random_state=0).fit(X[:20_000])
        path = Path(tmp) / "model.json"
        save = median_time(lambda: model.save(path), repeats=repeats)
        back = median_time(lambda: load(path), repeats=repeats)
        size = path.stat().st_size
        for what, timing in (("save model (K=16)", save), ("load model (K=16)", back)):
            rows.append([what, "1", f"{size / 1e3:.0f} kB", fmt_time(timing.median), "",
                         timing.spread, f"{max(timing.loads):.1f}"])
    table = markdown_table(["what", "rows", "file", "time (median)", "per row",
                            "spread (s)", "load"], rows)
    emit(header + "\n" + table + "\n", args.out)


if __name__ == "__main__":
    main()
