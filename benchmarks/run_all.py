"""Regenerate every results file: each benchmark script at its full default size, in turn.

Writes ``benchmarks/results/<name>.md`` for each script (``bench_<name>.py``) and prints
the wall time of each and the total. The browser script needs Chromium and a free port;
``--skip browser`` leaves it out (its results file is then kept).

    python benchmarks/run_all.py
    python benchmarks/run_all.py --only em regress
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
SCRIPTS = ("em", "regress", "kinematics", "reach", "io", "dask", "browser")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", choices=SCRIPTS, default=SCRIPTS)
    parser.add_argument("--skip", nargs="+", choices=SCRIPTS, default=[])
    args = parser.parse_args()
    total = time.perf_counter()
    failed = []
    for name in (s for s in args.only if s not in args.skip):
        script = HERE / f"bench_{name}.py"
        if not script.is_file():
            print(f"[run_all] {script.name}: not found, skipped", flush=True)
            continue
        out = Path("benchmarks", "results", f"{name}.md")  # relative: it is in the header
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, str(script.relative_to(HERE.parent)), "--out",
                               str(out)], cwd=HERE.parent, stdout=subprocess.DEVNULL)
        status = "ok" if proc.returncode == 0 else f"FAILED (exit {proc.returncode})"
        if proc.returncode:
            failed.append(name)
        print(f"[run_all] {script.name}: {time.perf_counter() - t0:.0f} s, {status}",
              flush=True)
    print(f"[run_all] total {time.perf_counter() - total:.0f} s", flush=True)
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
