"""Shared fixtures: small configurations and a store in a temporary folder."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

# Keep BLAS to one thread: the suite runs beside other jobs on 2 cores.
os.environ.setdefault("OMP_NUM_THREADS", "1")


def smd_config(**over):
    """A plain-dict configuration of the SMD study (what Hydra would compose)."""
    cfg = {
        "system": {"name": "smd", "mass": 1.0, "stiffness": 1.0, "zeta": 0.15, "damping": None},
        "controller": {"design": "dlqr", "q": None, "r": 1.0, "poles": None, "discrete": True,
                       "force_limit": None},
        "ic": {"name": "smd_fig4_1", "x0": [0.1, 0.0]},
        "sim": {"horizon": 4.0, "samples": 501},
        "store": {"root": "outputs/store"},
        "recording": {"enabled": False, "spawn": False, "application_id": "energyflow"},
        "experiment": None,
        "sweep_id": None,
    }
    for dotted, value in over.items():
        group, key = dotted.split("__")
        cfg[group][key] = value
    return cfg


@pytest.fixture
def store_root(tmp_path: Path) -> Path:
    return tmp_path / "store"


def snapshot(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` with its bytes (empty when root is missing)."""
    if not root.exists():
        return {}
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def run_cli(args: list[str], *, cwd: Path, env: dict | None = None, timeout: float = 240):
    """Run ``python -m pipeline`` in a subprocess; returns CompletedProcess."""
    import subprocess

    full_env = {**os.environ, "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "0", **(env or {})}
    return subprocess.run([sys.executable, "-m", "pipeline", *args], cwd=cwd, env=full_env,
                          capture_output=True, text=True, timeout=timeout)


def pytest_collection_modifyitems(session, config, items):
    """Modules with the most ``slow`` tests first, each module's order kept.

    ``make test`` spreads whole modules over the cores (pytest-xdist, ``--dist
    loadfile``, so a module's fixtures are built once); starting the longest first keeps
    one long module from running alone at the end.
    """
    slow: dict[str, int] = {}
    for item in items:
        slow[item.module.__name__] = slow.get(item.module.__name__, 0) + (item.get_closest_marker("slow") is not None)
    items.sort(key=lambda item: -slow[item.module.__name__])
