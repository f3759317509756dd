"""Composing the configuration with Hydra, and saying in one line what is wrong with it.

Both front ends compose here: :mod:`pipeline.api` through :func:`compose_config`, the
command line (:mod:`pipeline.cli.app`) through its own Hydra app over the same folders,
schemas and config name, with :func:`describe_hydra_error` and :func:`one_line` for its
messages. Hydra is imported when a configuration is composed, not when this module is.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

from pipeline.config.searchpath import CONF_DIR, option_files

#: The primary configuration's name (``conf/config.yaml``).
CONFIG_NAME = "config"


def one_line(exc: BaseException) -> str:
    """An exception and the chain of its causes as one line: each first line once, joined
    by ``": "``, with OmegaConf's ``full_key`` named and its templated copies left out.

    Parameters
    ----------
    exc : BaseException
        The error raised (its ``__cause__`` / ``__context__`` are followed).

    Returns
    -------
    str
        The message, without a line break.
    """
    parts = []
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        text = str(exc).strip().splitlines()
        if not text and parts:
            # A cause without a message (OmegaConf chains a bare ValueError) adds nothing.
            exc = exc.__cause__ or exc.__context__
            continue
        first = text[0].strip() if text else type(exc).__name__
        if "full_key:" in str(exc):
            key = [ln.split(":", 1)[1].strip() for ln in text if ln.strip().startswith("full_key:")]
            if key and key[0] and key[0] not in first:
                first = f"{first} (key {key[0]})"
        first = first.rstrip(".")
        # OmegaConf chains a templated copy of its message ("Value '$VALUE' ...") and
        # parse errors end in ": None"; neither helps a reader.
        if first and first != "None" and "$VALUE" not in first and first not in parts:
            parts.append(first)
        exc = exc.__cause__ or exc.__context__
    return ": ".join(parts)


def available_options(group: str, dirs: Sequence[Path] = (CONF_DIR,)) -> list[str]:
    """The YAML options of config group ``group`` in the configuration folders ``dirs``
    (ours, then the user's ``--config-dir``), by name."""
    return list(option_files(group, dirs))


def describe_hydra_error(exc: BaseException, dirs: Sequence[Path] = (CONF_DIR,)) -> str:
    """What a Hydra or OmegaConf error says is wrong with the overrides, in one line: a
    malformed override, an unknown option of a group (naming the group's options in
    ``dirs``), a misspelt key or a bad value.

    Parameters
    ----------
    exc : BaseException
        Raised by Hydra's compose (``HydraException``, ``OmegaConfBaseException``).
    dirs : sequence of Path
        The configuration folders the composition searched (:func:`pipeline.config.searchpath.config_dirs`).
    """
    from hydra.errors import MissingConfigException, OverrideParseException

    from pipeline.config.hints import describe_key_error, unknown_option

    if isinstance(exc, OverrideParseException):
        return f"malformed override: {one_line(exc)}"
    unknown = describe_key_error(exc, dirs=dirs)
    if unknown:
        return unknown
    if isinstance(exc, MissingConfigException):
        text = str(exc).splitlines()[0]
        for line in str(exc).splitlines():
            if "Could not find" in line:
                text = line.split("In '", 1)[-1] if "In '" in line else line
                # "config': Could not find 'controller/foo'" -> name the group's options
                missing = line.split("Could not find", 1)[1].strip().strip("'")
                group, _, option = missing.rpartition("/")
                options = available_options(group, dirs) if group else []
                if options:
                    return unknown_option(option, group, options)
                return f"unknown option '{option}' for config group '{group or missing}'"
        return text
    return one_line(exc)


def compose_config(overrides: Sequence[str] = (), *, job_name: str = "notebook") -> Any:
    """The resolved configuration the command line would run for ``overrides``, composed
    outside any Hydra job (a notebook, a script).

    Hydra's global state is cleared first: a notebook may compose many times, or after
    another Hydra user.

    Parameters
    ----------
    overrides : sequence of str
        Command-line overrides (``["system=smd", "system.zeta=0.5"]``).
    job_name : str
        Hydra's ``hydra.job.name`` of the composition.

    Returns
    -------
    DictConfig
        The composed configuration (no ``hydra`` node).

    Raises
    ------
    ValueError
        One line naming what is wrong (an unknown option, a misspelt key, a bad value).
    """
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    from pipeline.config.experiments import normalise_overrides
    from pipeline.config.schemas import register_configs

    register_configs()
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3", job_name=job_name):
        try:
            return compose(config_name=CONFIG_NAME, overrides=normalise_overrides(overrides))
        except (HydraException, OmegaConfBaseException) as exc:
            raise ValueError(describe_hydra_error(exc)) from None


__all__ = ["CONFIG_NAME", "available_options", "compose_config", "describe_hydra_error", "one_line"]
