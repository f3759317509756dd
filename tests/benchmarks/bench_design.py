"""Design studies at the user's scale (make bench; issue 28, goal 2): an SMD design study
of ``BENCH_DESIGN_CANDIDATES`` candidates (default 10,000, the goal's size) through the
command line, against 60 s, and its cost per candidate against a batch's per point,
side by side in this process. Nothing here asserts a wall time.

The study is ``experiment=design_smd_lqr`` (the dlqr weight R of the SMD, Q = I, zeta =
0.15, Fig. 4.4's initial state: the least external energy whose 1 % settling time is at
most 3 s) searched on a grid (``design.method=grid``, ``design.grid_points=N``) of R
from 0.01 to 100, evenly spaced, plus its reference design: every candidate a full run,
written as a run of one sweep. The batch it is compared with evaluates the same N values
of R (``batch.parameter=controller.r``, ``batch.linspace=[0.01,100,N]``: the grid's
points). Each cost per point is taken from an N-point and a 2-point process (start-up
and the first composition taken off).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

ENV = {**os.environ, "OMP_NUM_THREADS": "1", "RERUN": "off"}
CORES = os.cpu_count()


def _cli(overrides: list[str], cwd) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "pipeline", *overrides], cwd=cwd, capture_output=True, text=True,
                          timeout=3600, env=ENV)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return time.perf_counter() - t0


def test_design_study_of_many_candidates(tmp_path):
    n = int(os.environ.get("BENCH_DESIGN_CANDIDATES", "10000"))
    counter = iter(range(1000))

    def design(points: int) -> float:
        i = next(counter)
        return _cli(["experiment=design_smd_lqr", "design.method=grid", f"design.grid_points={points}",
                     "design.parameters=[{key: controller.r, lower: 0.01, upper: 100.0}]",
                     f"store.root={tmp_path / f'd{i}'}", f"hydra.run.dir={tmp_path / f'h{i}'}"], tmp_path)

    def batch(points: int) -> float:
        # The same runs as a batch: the grid's values of R.
        i = next(counter)
        return _cli(["system=smd", "controller=dlqr", "ic=smd_fig4_4", "sim=smd", "system.zeta=0.15",
                     "recording=off", "batch.parameter=controller.r", f"batch.linspace=[0.01,100,{points}]",
                     "batch.progress=false", f"store.root={tmp_path / f'b{i}'}",
                     f"hydra.run.dir={tmp_path / f'h{i}'}"], tmp_path)

    small = 2
    whole = design(n)
    start_design, start_batch = design(small), batch(small)
    many_batch = batch(n)
    per_design = (whole - start_design) / (n - small)
    per_batch = (many_batch - start_batch) / (n - small)
    print(f"\n[design, {CORES} cores] SMD design study of {n} candidates (+ its reference): {whole:.1f} s wall "
          f"(goal <= 60 s at 10,000; this machine's); {per_design * 1e3:.2f} ms per candidate against "
          f"{per_batch * 1e3:.2f} ms per point of a {n}-point batch of the same key: ratio "
          f"{per_design / per_batch:.2f} (the batch's cost per point: about 1)")
