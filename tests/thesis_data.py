"""The thesis' BPE data for the tests, read from ``conf/`` as a run reads them.

``conf/system/`` (``beam/aluminium.yaml``, ``patches/thesis.yaml``,
``material/g1195.yaml``, ``circuit/charge_amp.yaml``, ``opamp/*.yaml``, ``bpe.yaml``)
and ``conf/ic/bpe*.yaml`` are the one source of the thesis' numbers; nothing here
types one in. Every function composes the default configuration with Hydra, plus
command-line overrides (``"ic=bpe_beam2"``, ``"system.loop=open"``,
``"system.n_modes=6"``), and builds what a run builds: the patches, circuit,
structure, model and initial state come from
:func:`pipeline.systems.bpe.study.build_bpe_parts`, the code a run uses; the beam and
material specs (which it does not return) from the same configuration entries
(``tests/systems/test_bpe_model.py`` checks that they assemble the run's matrices bit for bit).

>>> from pipeline.systems.bpe import beam as bm
>>> from tests import thesis_data as thesis
>>> loop = thesis.parts().model                       # the default run's closed loop
>>> x0 = thesis.initial_state("ic=bpe_beam2")         # BEAM2.M's r1 = 0.025 m
>>> structure = bm.assemble_piezostructure(beam=thesis.beam(), patches=thesis.patches(),
...                                        material=thesis.material(), **thesis.structure_settings())
"""

from __future__ import annotations

import copy
import functools

import numpy as np

from pipeline.systems.bpe.beam import BeamSpec, Piezostructure
from pipeline.systems.bpe.circuit import CircuitSpec
from pipeline.systems.bpe.piezo import PatchSpec, PiezoMaterial
from pipeline.systems.bpe.study import BPEParts, build_bpe_parts


@functools.lru_cache(maxsize=None)
def _composed(overrides: tuple[str, ...]) -> dict:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from pipeline.cli.app import CONF_DIR
    from pipeline.config.schemas import register_configs

    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=list(overrides))
    return OmegaConf.to_container(cfg, resolve=True)


def config(*overrides: str) -> dict:
    """The resolved configuration ``python -m pipeline`` would run, as a plain dict.

    Parameters
    ----------
    *overrides : str
        Command-line overrides; none for the default study (the thesis' closed loop,
        section 4.2's initial condition).

    Returns
    -------
    dict
        A fresh copy: callers may change it.
    """
    # composing costs ~0.1 s; the copy keeps one test's edits out of the next one's
    return copy.deepcopy(_composed(tuple(overrides)))


def parts(*overrides: str) -> BPEParts:
    """Model, initial state, structure, circuit and patches of the run ``overrides`` name."""
    from pipeline.study.spec import spec_from_config

    spec = spec_from_config(config(*overrides))
    return build_bpe_parts(system=spec.system_config, ic=spec.ic_config)


def beam(*overrides: str) -> BeamSpec:
    """The configured beam (``conf/system/beam/``), dimensions [m], density [kg/m^3], modulus [Pa]."""
    return BeamSpec(**config(*overrides)["system"]["beam"])


def material(*overrides: str) -> PiezoMaterial:
    """The configured piezoceramic (``conf/system/material/``), without its voltage limit."""
    values = config(*overrides)["system"]["material"]
    # the limit is a rating the run checks, not a constant of the model
    values.pop("voltage_limit_per_thickness")
    return PiezoMaterial(**values)


def patches(*overrides: str) -> tuple[PatchSpec, ...]:
    """The configured patches in the model's order (thesis: pair #1 actuator, #2 sensor)."""
    return parts(*overrides).patches


def circuit(*overrides: str) -> CircuitSpec:
    """The configured charge-amplifier circuit (``conf/system/circuit/``) with patch indices."""
    spec = parts(*overrides).circuit
    if spec is None:
        raise ValueError("an open-loop configuration (system.loop=open) has no circuit")
    return spec


def structure(*overrides: str) -> Piezostructure:
    """The Rayleigh-Ritz matrices the run assembles."""
    return parts(*overrides).structure


def structure_settings(*overrides: str) -> dict:
    """The configured ``n_modes``, ``stiffness_form`` and ``zeta`` [-], as keyword arguments
    of :func:`pipeline.systems.bpe.beam.assemble_piezostructure`."""
    system = config(*overrides)["system"]
    return {"n_modes": system["n_modes"], "stiffness_form": system["stiffness_form"], "zeta": system["zeta"]}


def initial_state(*overrides: str) -> np.ndarray:
    """The configured initial state [m, m/s, V] (``"ic=bpe_beam2"``: BEAM2.M's; default:
    section 4.2's), sized for the model the same overrides build."""
    return parts(*overrides).x0.copy()

