"""What made a run: the code's version and the versions of the packages it ran on.

Every runs row records both (``code_version``, ``package_versions_json``;
:func:`pipeline.io.writer.run_metadata`), and a rerun compares them with its own
(``python -m pipeline.rerun``). Looked up once per process, on first use.
"""

from __future__ import annotations

import functools
import importlib.metadata
import subprocess
import sys
from pathlib import Path

#: Packages whose versions every run records.
RECORDED_PACKAGES = ("numpy", "scipy", "control", "pandas", "pyarrow", "rerun-sdk",
                     "hydra-core", "omegaconf")


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """The package version, with ``git describe`` of the checkout when the code runs
    from one (``0.1.0 (git ccf7b5b5f3a1-dirty)``); the version alone when installed."""
    import pipeline

    commit = _checkout_commit()
    return f"{pipeline.__version__} (git {commit})" if commit else pipeline.__version__


def _checkout_commit() -> str | None:
    """``git describe`` of the repository the package runs from, None when it runs from
    anywhere else (an installed package, even in a virtual environment inside some
    other git repository)."""
    root = Path(__file__).resolve().parents[2]
    if not (root / "pyproject.toml").is_file() or not (root / "conf").is_dir():
        return None
    try:
        top = subprocess.run(["git", "-C", str(root), "rev-parse", "--show-toplevel"],
                             capture_output=True, text=True, timeout=5, check=True).stdout.strip()
        if Path(top).resolve() != root:
            return None
        out = subprocess.run(
            ["git", "-C", str(root), "describe", "--always", "--dirty", "--abbrev=12"],
            capture_output=True, text=True, timeout=5, check=True,
        )
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


@functools.lru_cache(maxsize=1)
def package_versions() -> dict[str, str]:
    """The Python version and each of :data:`RECORDED_PACKAGES`' installed versions
    (``"missing"`` for one that is not installed), by name."""
    versions = {"python": sys.version.split()[0]}
    for name in RECORDED_PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "missing"
    return versions


__all__ = ["RECORDED_PACKAGES", "code_version", "package_versions"]
