"""A structure of the user's size from a file (issue 28, goal 1; make bench): a 100-DOF
chain of unequal masses and springs (``tests.golden.compare.write_large_model``) read as
``system=matrices`` with modal damping (zeta = 0.02 on every mode), two force inputs and
dlqr, 2001 samples, through the Python entry point (``build_study`` + ``execute_study``
+ the tables), against python-control's ``initial_response`` for the states alone on the
same closed loop and time grid (goal <= 10). ``BENCH_MATRICES_DOF`` sets the size
(default 100). Nothing here asserts a wall time.
"""

from __future__ import annotations

import os
import time

import numpy as np

from tests.benchmarks.timing import best_of

CORES = os.cpu_count()


def test_matrices_structure_against_initial_response(tmp_path):
    import control as ct

    from pipeline.api import compose_config
    from pipeline.io.tables import result_tables
    from pipeline.study.build import build_study
    from pipeline.study.result import execute_study
    from tests.golden.compare import LARGE_CASES, write_large_model

    n_dof = int(os.environ.get("BENCH_MATRICES_DOF", "100"))
    model = write_large_model(tmp_path / "structure.npz", n_dof=n_dof)
    cfg = compose_config([o.format(model=model) for o in LARGE_CASES["matrices_100"]] + ["recording=off"])

    t0 = time.perf_counter()
    result = execute_study(build_study(cfg))
    result_tables(result, run_id="bench", meta={})
    seconds = time.perf_counter() - t0

    # The same closed loop as python-control sees it: the sampled loop's one-step map
    # (hold over a period, then the law's reset; states and held inputs) as a discrete
    # system on the run's grid.
    study = build_study(cfg)
    loop = study.loop
    n = loop.transition.shape[0]
    step = loop.reset_matrix @ loop.transition
    sys_ = ct.ss(step, np.zeros((n, 1)), np.eye(n), np.zeros((n, 1)), study.horizon / (study.samples - 1))
    z0 = loop.reset(study.x0)
    time_s = np.arange(study.samples) * sys_.dt
    t_ct, _ = best_of(lambda: ct.initial_response(sys_, T=time_s, X0=z0).states, repeat=5)
    print(f"\n[goal 1, {CORES} cores] {n_dof}-DOF structure from a file (modal damping, 2 inputs, dlqr, "
          f"{study.samples} samples): build + execute + tables {seconds:.2f} s, initial_response on its "
          f"{n} states {t_ct * 1e3:.1f} ms (this machine's): ratio {seconds / t_ct:.0f} (goal <= 10)")
