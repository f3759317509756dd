"""Start-up cost of ``python -m pipeline`` (make bench): wall time of a short SMD run and
its import time by top-level package, from ``python -X importtime`` (absolute times)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from collections import Counter


def test_startup_import_profile(tmp_path):
    args = [sys.executable, "-X", "importtime", "-m", "pipeline", "system=smd", "recording=off",
            f"store.root={tmp_path / 'store'}"]
    t0 = time.perf_counter()
    proc = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "OMP_NUM_THREADS": "1"})
    wall = time.perf_counter() - t0
    assert proc.returncode == 0, proc.stderr[-2000:]
    per_package: Counter = Counter()
    for line in proc.stderr.splitlines():
        m = re.match(r"import time:\s+(\d+) \|\s+(\d+) \| (\s*)(\S+)", line)
        if m:
            per_package[m.group(4).split(".")[0]] += int(m.group(1))  # self time, us
    total = sum(per_package.values())
    top = ", ".join(f"{name} {us / 1e3:.0f} ms" for name, us in per_package.most_common(8))
    print(f"\n[start-up, {os.cpu_count()} cores] SMD run wall {wall:.2f} s (absolute, with -X importtime); "
          f"imports {total / 1e6:.2f} s: {top}")
    assert "rerun" not in per_package  # recording off: the rerun SDK is never imported
    assert "control" not in per_package  # python-control is for benchmarks only
