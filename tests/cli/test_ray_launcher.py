"""The same sweep through the Ray launcher, on a local Ray instance (2 CPUs, loopback)."""

from __future__ import annotations

import pytest

from tests.conftest import run_cli
from tests.cli.test_sweeps import check_store_whole


@pytest.mark.slow
@pytest.mark.ray
def test_small_sweep_through_the_ray_launcher_into_one_store(tmp_path):
    store = tmp_path / "store"
    proc = run_cli(
        ["-m", "system=smd", "system.zeta=0.1,0.5,0.9", "sim.samples=51", "recording=off",
         f"store.root={store}", "hydra/launcher=ray",
         # A local instance: two CPUs, bound to the loopback address, no dashboard.
         "+hydra.launcher.ray.init.num_cpus=2", "+hydra.launcher.ray.init.include_dashboard=false",
         "+hydra.launcher.ray.init._node_ip_address=127.0.0.1"],
        cwd=tmp_path, env={"RAY_DEDUP_LOGS": "0", "RAY_USAGE_STATS_ENABLED": "0"}, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Ray Launcher is launching 3 jobs" in proc.stdout + proc.stderr
    runs = check_store_whole(store)
    assert len(runs) == 3 and runs["sweep_id"].nunique() == 1
    assert sorted(runs["zeta"].round(6)) == [0.1, 0.5, 0.9]
