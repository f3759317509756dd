"""Stability decided eigenvalue by eigenvalue (issue 13, part 1).

The BPE loop has a -1e10 1/s electrical pole beside structural poles near -1 1/s; a
margin proportional to the largest eigenvalue (``-1e-10 max|lambda|``) called the loop
at N = +-2 unstable although every pole has Re <= -0.68 1/s. Each eigenvalue now has its
own margin (its rounding bound from its condition number, and a damping-ratio floor),
and a run's verdict agrees with the root locus and the stability limits of the same loop.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hydra import compose, initialize_config_dir

from analysis.loaders import load_allocation, load_root_locus, load_runs, load_totals
from pipeline.cli.app import CONF_DIR, run
from pipeline.config.schemas import register_configs
from pipeline.energy.loop_energy import DAMPING_FLOOR, loop_stability
from pipeline.study.build import build_study


def compose_cfg(*overrides: str):
    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


# Both sides of both limits (N = -248.7 and +24.65), and N = +-2 (the old false alarm).
SWEEP_N = [-300.0, -249.0, -248.0, -100.0, -5.0, -2.0, -1.0, 1.0, 2.0, 10.0, 24.0, 25.0, 30.0]


NOT_QUADRATIC = ["opamp_rails", "opamp_constant_source"]


def _bpe_run(root, n_ratio: float) -> dict:
    """One short BPE run at ``n_ratio`` into its own store; its tables as frames (the
    allocation None when the run wrote none)."""
    run(compose_cfg(f"system.circuit.n_ratio={n_ratio}", f"store.root={root}", "recording=off",
                    "sim.samples=401", "sim.horizon=1.0", "system.stages.root_locus=true"))
    allocation = load_allocation(root)
    return {"runs": load_runs(root), "totals": load_totals(root), "root_locus": load_root_locus(root),
            "allocation": None if allocation.empty else allocation}


@pytest.mark.parametrize("n_ratio", SWEEP_N)
def test_bpe_verdict_agrees_with_locus_and_limits(tmp_path, n_ratio):
    tables = _bpe_run(tmp_path / "store", n_ratio)
    row = tables["runs"].iloc[0]
    locus = tables["root_locus"]
    # The locus' largest real part at this N, over every pole (the -1e10 one included).
    locus_max = float(locus.loc[locus["n_ratio"] == n_ratio, "real_per_s"].max())
    within_limits = row["stability_limit_negative"] < n_ratio < row["stability_limit_positive"]
    # None of the sweep's points is near a limit: the locus is clearly on one side.
    assert abs(locus_max) > 1e-3
    locus_stable = locus_max < 0
    assert locus_stable == within_limits, (locus_max, row["stability_limit_negative"], row["stability_limit_positive"])
    assert bool(row["stable"]) == locus_stable, row["status_detail"]
    assert (row["status"] in ("unstable", "overflow")) == (not locus_stable), (row["status"], row["status_detail"])
    frame = tables["totals"]
    totals = frame["energy_total_J"]
    # The constant-source op-amp's aggregates (Vcc |i| terms) are no quadratic forms of
    # the state: no closed form in any run. Every other primitive has one iff stable.
    quadratic = ~frame["primitive"].isin(NOT_QUADRATIC)
    if locus_stable:
        assert totals[quadratic].notna().all() and np.isfinite(totals[quadratic]).all()
        assert totals[~quadratic].isna().all()
        assert np.isfinite(row["source_energy_total_J"])
        assert tables["allocation"] is not None and len(tables["allocation"]) > 0
        assert "unstable" not in row["status_detail"]
    else:
        assert totals.isna().all()
        assert pd.isna(row["source_energy_total_J"])
        assert tables["allocation"] is None
        assert "energy grows without bound" in row["status_detail"]
        assert "largest real part of a pole +" in row["status_detail"]


@pytest.mark.parametrize("n_ratio", [-2.0, 2.0])
def test_fast_pole_does_not_fool_the_verdict(n_ratio):
    """The -1e10 1/s pole sets max|lambda|; the old margin (-1e-10 max|lambda|, about -1
    1/s) is below the slowest structural pole (about -0.7 1/s). Per eigenvalue, the
    structural poles' rounding bound is under 1e-3 1/s."""
    study = build_study(compose_cfg(f"system.circuit.n_ratio={n_ratio}"))
    eig = np.linalg.eigvals(study.loop.generator)
    assert np.max(np.abs(eig)) > 1e9 and -1.0 < np.max(eig.real) < -0.5
    assert not np.max(eig.real) < -1e-10 * np.max(np.abs(eig))  # the old rule's verdict
    stability = study.loop_energy.stability
    assert study.loop_energy.stable and stability.stable and not stability.growing
    slow = np.abs(stability.rate) < 10.0
    assert np.all(stability.upper[slow] - stability.rate[slow] < 1e-3)


def test_n_sweep_experiment_flags_no_stable_point():
    """Every N of the n_sweep experiment lies inside the limits: none is called unstable."""
    import yaml

    from pipeline.cli.app import CONF_DIR as conf

    params = yaml.safe_load((conf / "experiment" / "n_sweep.yaml").read_text())
    ratios = [float(v) for v in str(params["hydra"]["sweeper"]["params"]["system.circuit.n_ratio"]).split(",")]
    assert -2.0 in ratios and 2.0 in ratios
    for n_ratio in ratios:
        study = build_study(compose_cfg("experiment=n_sweep", f"system.circuit.n_ratio={n_ratio}"))
        assert study.loop_energy.stable, (n_ratio, study.loop_energy.stability.describe())


def test_undamped_smd_is_marginal_not_stable(tmp_path):
    root = tmp_path / "store"
    run(compose_cfg("system=smd", "system.zeta=0", "controller=none", f"store.root={root}", "recording=off"))
    (row,) = (r for _, r in load_runs(root).iterrows())
    assert row["status"] == "unstable" and not row["stable"]
    assert "marginal, not asymptotically stable" in row["status_detail"]
    assert "grows without bound" not in row["status_detail"]
    totals = load_totals(root)
    # mass, spring, damper: no controller, so no force source (issue 25, item 10c).
    assert len(totals) == 3 and totals["energy_total_J"].isna().all()
    assert load_allocation(root).empty


@pytest.mark.parametrize("overrides", [
    ["system=smd"],
    ["system=smd", "controller=place", "system.zeta=0.5"],
    ["system=smd", "controller=lqr", "system.zeta=0.7"],
    ["system=smd", "controller=energy_lqr", "system.zeta=0.0"],
    ["system=smd", "controller=none"],
    ["system=smd", "controller=none", "system.zeta=1.0"],  # critically damped: a defective pole
])
def test_smd_designs_stay_stable(overrides):
    study = build_study(compose_cfg(*overrides))
    stability = study.loop_energy.stability
    assert study.loop_energy.stable, stability.describe()
    assert np.all(stability.upper < -0.1)


def test_per_eigenvalue_margins_on_small_matrices():
    # A stiff diagonal loop: the slow pole is judged on its own rounding, not the fast one's.
    stiff = np.diag([-1e10, -1e-3])
    assert loop_stability(matrix=stiff).stable
    # An undamped oscillator, a free mass (a zero eigenvalue), a damping ratio below the floor.
    assert not loop_stability(matrix=np.array([[0.0, 1.0], [-1.0, 0.0]])).stable
    assert not loop_stability(matrix=np.array([[0.0, 1.0], [0.0, 0.0]])).stable
    zeta = DAMPING_FLOOR / 10
    weak = np.array([[0.0, 1.0], [-1.0, -2 * zeta]])
    assert not loop_stability(matrix=weak).stable and not loop_stability(matrix=weak).growing
    assert loop_stability(matrix=np.array([[0.0, 1.0], [-1.0, -2e-6]])).stable
    growing = loop_stability(matrix=np.array([[1e-3, 1.0], [-1.0, 1e-3]]))
    assert not growing.stable and growing.growing


def test_sampled_margins_on_the_one_period_map():
    period = 0.01
    # Deadbeat (nilpotent) map: rate -inf, stable; a rotation: marginal; a slight growth.
    assert loop_stability(matrix=np.array([[0.0, 1.0], [0.0, 0.0]]), period=period).stable
    turn = np.array([[np.cos(0.1), -np.sin(0.1)], [np.sin(0.1), np.cos(0.1)]])
    rotation = loop_stability(matrix=turn, period=period)
    assert not rotation.stable and not rotation.growing
    grow = loop_stability(matrix=1.001 * turn, period=period)
    assert not grow.stable and grow.growing
    decay = loop_stability(matrix=0.999 * turn, period=period)
    assert decay.stable
    assert decay.rate == pytest.approx(np.log(0.999) / period)
