"""Files: pose files (CSV, EuRoC-style CSV, TUM, KITTI, NPZ) written and loaded, and model files.

``--rows`` rows (default 2 x 10^5; the times grow linearly with the rows). Each
figure is the median over ``--repeats`` runs on one data set. The machine is
shared, so every row also gives a **ratio against a peer run in the same
process on the same file**:

- load peer: ``numpy.loadtxt`` of the whole file (the plain numpy parser);
- write peer: a row-by-row ``",".join(map(repr, row))`` writer (the classic
  exact text writer).

Loads are measured with pandas' C reader (the optional accelerator) and with
the pure numpy fallback (pandas switched off).

    python benchmarks/bench_io.py --rows 1e6      # 10^6 rows
    python benchmarks/bench_io.py --quick         # seconds
    python benchmarks/bench_io.py --out benchmarks/results/io.md
"""

from __future__ import annotations

import tempfile
import warnings
from contextlib import contextmanager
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

from qgmm import QGMM, load
from qgmm.data import PoseData, load_poses, pose_space, save_poses
from qgmm.data import text as text_module


@contextmanager
def numpy_only():
    """Load without the pandas accelerator (the pure-numpy fallback)."""
    saved = text_module._read_pandas
    text_module._read_pandas = lambda *args, **kwargs: None
    try:
        yield
    finally:
        text_module._read_pandas = saved


def peer_write(path: Path, header: str | None, table: np.ndarray, sep: str) -> None:
    with open(path, "w", encoding="utf-8") as fh:
        if header:
            fh.write(header + "\n")
        fh.write("\n".join(sep.join(map(repr, row)) for row in table.tolist()) + "\n")


def peer_load(path: Path, sep: str | None, skip: int) -> np.ndarray:
    return np.loadtxt(path, delimiter=sep, skiprows=skip, comments="#", ndmin=2)


def main() -> None:
    parser = base_parser(__doc__.splitlines()[0])
    parser.add_argument("--rows", type=float, default=2e5)
    args = parser.parse_args()
    n = 20_000 if args.quick else int(args.rows)
    repeats = args.repeats or 2
    apply_thread_limit(args.blas_threads)
    header = environment_report("Pose files and model files: write and load times")
    print(header, flush=True)

    X = make_pose_data(n, seed=5)
    full = PoseData(X[:, :3], X[:, 3:], time=np.arange(n) * 0.01, demo=np.arange(n) // 1000)
    tum = PoseData(X[:, :3], X[:, 3:], time=1305031102.175304 + np.arange(n) * 0.01)
    kitti = PoseData(X[:, :3], X[:, 3:])
    cases = [  # label, file name, data, format, peer separator, header lines to skip
        ("CSV t,x,y,z,qw..qz,demo", "poses.csv", full, "csv", ",", 1),
        ("TUM", "poses.tum", tum, "tum", None, 1),
        ("KITTI", "poses.kitti", kitti, "kitti", None, 0),
        ("NPZ", "poses.npz", full, "npz", None, 0),
    ]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for label, fname, data, fmt, sep, skip in cases:
            path = tmp / fname
            write = median_time(lambda p=path, d=data, f=fmt: save_poses(p, d, format=f),
                                repeats=repeats)
            size = path.stat().st_size
            loaded = median_time(lambda p=path: load_poses(p), repeats=repeats)
            row = [f"{label}", f"{n:,}", f"{size / 1e6:.1f} MB", fmt_time(write.median)]
            if fmt == "npz":
                rows.append([*row, "", fmt_time(loaded.median), "", "", "", "",
                             f"{max(loaded.loads):.1f}"])
                continue
            table = peer_load(path, sep, skip)
            peer_w = median_time(lambda t=table, s=sep or " ", h=skip: peer_write(
                tmp / "peer.txt", "#" if h else None, t, s), repeats=repeats)
            with numpy_only():
                fallback = median_time(lambda p=path: load_poses(p), repeats=repeats)
            peer_l = median_time(lambda p=path, s=sep, k=skip: peer_load(p, s, k),
                                 repeats=repeats)
            rows.append([*row, f"{write.median / peer_w.median:.2f}", fmt_time(loaded.median),
                         f"{loaded.median / peer_l.median:.2f}", fmt_time(fallback.median),
                         f"{fallback.median / peer_l.median:.2f}", fmt_time(peer_l.median),
                         f"{max(loaded.loads + fallback.loads):.1f}"])
        # EuRoC ground truth: 17 columns, nanosecond stamps read exactly as int64
        path = tmp / "euroc.csv"
        stamps = 1403636580838555648 + 5_000_000 * np.arange(n, dtype=np.int64)
        extra = np.zeros((n, 9))
        with open(path, "w") as fh:
            fh.write("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], "
                     "q_RS_x [], q_RS_y [], q_RS_z []" + "".join(f", v{i} []" for i in range(9))
                     + "\n")
            body = np.column_stack([X, extra])
            fmt_row = "%d," + ",".join(["%r"] * 16) + "\n"
            for start in range(0, n, 65536):
                stop = min(n, start + 65536)
                values = np.empty((stop - start, 17), dtype=object)
                values[:, 0] = stamps[start:stop].tolist()
                values[:, 1:] = body[start:stop].tolist()
                fh.write((fmt_row * (stop - start)) % tuple(values.ravel().tolist()))
        size = path.stat().st_size
        loaded = median_time(lambda: load_poses(path), repeats=repeats)
        with numpy_only():
            fallback = median_time(lambda: load_poses(path), repeats=repeats)
        peer_l = median_time(lambda: peer_load(path, ",", 1), repeats=repeats)
        rows.append(["EuRoC CSV (17 columns, ns)", f"{n:,}", f"{size / 1e6:.1f} MB", "", "",
                     fmt_time(loaded.median), f"{loaded.median / peer_l.median:.2f}",
                     fmt_time(fallback.median), f"{fallback.median / peer_l.median:.2f}",
                     fmt_time(peer_l.median), f"{max(loaded.loads + fallback.loads):.1f}"])

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = QGMM(pose_space(["position", "orientation"]), 16, max_iter=5,
                         random_state=0).fit(X[:20_000])
        path = tmp / "model.json"
        save = median_time(lambda: model.save(path), repeats=repeats)
        back = median_time(lambda: load(path), repeats=repeats)
        size = path.stat().st_size
        rows.append(["model file (K=16)", "1", f"{size / 1e3:.0f} kB", fmt_time(save.median),
                     "", fmt_time(back.median), "", "", "", "", f"{max(back.loads):.1f}"])
    table = markdown_table(["file", "rows", "size", "write", "write / peer", "load (pandas)",
                            "load / loadtxt", "load (numpy only)", "numpy-only / loadtxt",
                            "loadtxt peer", "load avg"], rows)
    emit(header + "\n" + table + "\n", args.out)


if __name__ == "__main__":
    main()
