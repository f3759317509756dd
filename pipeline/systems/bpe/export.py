"""The BPE's structure as a model file for ``system=matrices``: its Rayleigh-Ritz ``M``,
``K``, ``C`` and its patches' ``Theta`` and ``Cp`` (docs "Analyse your own structure",
"The BPE as matrices").

>>> from pipeline.api import compose_config
>>> from pipeline.study.spec import spec_from_config
>>> from pipeline.systems.bpe.export import bpe_model_arrays
>>> from pipeline.systems.matrices import write_model_file
>>> spec = spec_from_config(compose_config(["system=bpe", "system.loop=open"]))
>>> write_model_file("bpe.mat", bpe_model_arrays(system=spec.system_config, ic=spec.ic_config))

The file read by ``system=matrices`` (no inputs, every patch shorted: the default
connection) is the BPE's open loop, ``system=bpe system.loop=open``: the same state
matrix, and the same totals from the same initial state (tests/systems/test_matrices.py).
"""

from __future__ import annotations

import numpy as np

from pipeline.systems.bpe.config import BPEInitialConfig, BPESystemConfig
from pipeline.systems.bpe.study import build_bpe_parts


def bpe_model_arrays(*, system: BPESystemConfig, ic: BPEInitialConfig) -> dict[str, np.ndarray]:
    """The arrays of the BPE structure its typed blocks build.

    Parameters
    ----------
    system : BPESystemConfig
    ic : BPEInitialConfig
        The ``system`` and ``ic`` blocks of a ``system=bpe`` study
        (:attr:`~pipeline.study.spec.StudySpec.system_config` and ``ic_config`` of
        :func:`~pipeline.study.spec.spec_from_config` of a composed configuration).

    Returns
    -------
    dict
        ``M`` [kg], ``K`` [N/m], ``C`` [N s/m] (BEAM1.M's, not symmetric: its skew part
        does no work), each n_modes x n_modes in the Ritz coordinates; ``B`` (n_modes x 0:
        no force inputs); ``Theta`` (n_modes x n_patches) [N/V]; ``Cp`` (n_patches) [F];
        ``patch_names``.

    Raises
    ------
    ModelError
        A configuration the BPE refuses (one line).
    """
    parts = build_bpe_parts(system=system, ic=ic)
    structure = parts.structure
    n = structure.n_modes
    return {"M": structure.mass, "K": structure.stiffness, "C": structure.damping, "B": np.zeros((n, 0)),
            "Theta": structure.coupling, "Cp": np.diag(structure.capacitance).copy(),
            "patch_names": np.array(parts.patch_names)}
