"""The benchmark scripts run (``--quick``) and print a Markdown table.

Timings are never asserted: this only checks that each script works end to end
(exit status 0, a table header and at least one data row on stdout, the machine
header, the file written with ``--out``).
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"
SCRIPTS = ["bench_em.py", "bench_regress.py", "bench_kinematics.py", "bench_reach.py",
           "bench_io.py", "bench_dask.py", "bench_browser.py"]


@pytest.mark.parametrize("script", SCRIPTS)
def test_benchmark_script_runs_quick(script, tmp_path):
    out = tmp_path / "table.md"
    proc = subprocess.run([sys.executable, str(BENCH / script), "--quick", "--out", str(out)],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path,
                          env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    separators = [i for i, line in enumerate(lines) if line.startswith("| ---")]
    assert separators, proc.stdout[-2000:]
    first = separators[0]
    assert lines[first - 1].startswith("| ") and lines[first + 1].startswith("| ")
    assert "threadpool:" in proc.stdout and "git commit:" in proc.stdout
    written = out.read_text()
    assert "| ---" in written and written.strip() in proc.stdout
    if script == "bench_kinematics.py":
        # the FK table reports a speed-up over yourdfpy per backend; its size is measured
        # in benchmarks/, not asserted here
        header = next(line for line in lines if line.startswith("| robot | joints"))
        row = next(line for line in lines if line.startswith("| bundled Panda | 7"))
        cells = dict(zip(header.split("|"), row.split("|"), strict=True))
        speedups = [float(v.strip().rstrip("x").replace(",", ""))
                    for k, v in cells.items() if k.strip().startswith("speed-up")]
        assert speedups and all(s > 0 for s in speedups), row
