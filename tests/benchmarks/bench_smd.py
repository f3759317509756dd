"""SMD study: the exact ledger against the thesis' method on the same run (make bench).

Printed: the time ratio (thesis method / exact ledger, both in this process) and each
method's energy error against the exact figure. Absolute times are labelled as such.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from pipeline.control.base import discretize_zoh
from pipeline.energy.thesis_method import thesis_smd_energy
from pipeline.study.build import build_study
from pipeline.study.result import execute_study
from tests.conftest import smd_config
from tests.benchmarks.timing import best_of




@pytest.mark.parametrize("samples", [51, 501, 6001])
def test_smd_exact_ledger_vs_thesis_method(benchmark, samples):
    study = build_study(smd_config(sim__samples=samples))
    model, law = study.model, study.law
    phi, gamma = discretize_zoh(a=model.a, b=model.b, period=study.loop.period)
    c = model.parameters["damping_N_s_per_m"]

    def exact():
        return execute_study(study)

    def thesis():
        return thesis_smd_energy(phi=phi, gamma=gamma, gain=law.gain, damping=c, x0=study.x0,
                                 samples=samples, period=study.loop.period)

    result = benchmark(exact)
    t_exact, _ = best_of(exact, repeat=7)
    t_thesis, ref = best_of(thesis, repeat=7)
    led = result.ledger
    e_damper = led.energy_J[-1, led.index("damper")]
    e_source = led.energy_J[-1, led.index("force")]
    err_damper = abs(ref.damper_energy_J - e_damper)
    err_source = abs(ref.source_energy_J - e_source)
    print(
        f"\n[SMD, {samples} samples, {os.cpu_count()} cores] thesis method / exact ledger time ratio "
        f"{t_thesis / t_exact:.2f} (absolute: exact {t_exact * 1e3:.2f} ms incl. every channel, "
        f"thesis {t_thesis * 1e3:.2f} ms for two channels)\n"
        f"  energy error of the thesis' Simpson: damper {err_damper:.3e} J, source {err_source:.3e} J; "
        f"exact ledger residual {led.max_relative_residual:.2e} of W0"
    )
    assert np.allclose(ref.states, result.trajectory.z[:, :2], rtol=1e-10, atol=1e-14)
