"""Named experiments on the command line: Hydra's conventions and the project's older form.

``conf/config.yaml`` ends its defaults list with ``experiment: null`` (as
lightning-hydra-template does), so ``experiment=NAME`` chooses a named study the way
``system=smd`` chooses a system. The older ``+experiment=NAME`` (an append, which Hydra
now refuses because the group is already in the list) is still taken: the command line
and :func:`pipeline.api.compose_config` rewrite it to ``experiment=NAME`` before Hydra
sees it, and the two compose the same configuration (the entry is last, where the
append put it).

An experiment that declares a sweep (``hydra.sweeper.params``) is a multirun: run without
``-m`` it is refused, naming ``-m``, unless every swept key is given on the command line
(one point of the sweep).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Iterable, Mapping

#: The config group of the named studies (``conf/experiment/``).
GROUP = "experiment"


def normalise_overrides(overrides: Iterable[str]) -> list[str]:
    """``overrides`` with ``+experiment=NAME`` written ``experiment=NAME`` (every other
    override as given)."""
    return [ov[1:] if ov.startswith(f"+{GROUP}=") else ov for ov in overrides]


def declared_sweep(path: Path) -> dict[str, str]:
    """The sweep an experiment file declares (``hydra.sweeper.params``: key -> values),
    empty when it declares none or cannot be read."""
    import yaml

    try:
        node = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError):
        return {}
    params = ((node.get("hydra") or {}).get("sweeper") or {}).get("params") or {}
    return {str(key): str(value) for key, value in params.items()} if isinstance(params, Mapping) else {}


def sweep_size(params: Mapping[str, Any]) -> int | None:
    """How many runs the sweep ``params`` makes (the product of each key's values), None
    when a value is not a plain list (a range or a sweeper plugin's interval)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parser = OverridesParser.create()
    counts = []
    for key, value in params.items():
        try:
            override = parser.parse_override(f"{key}={value}")
            counts.append(len(list(override.sweep_string_iterator())) if override.is_sweep_override() else 1)
        except Exception:  # a sweeper plugin's own syntax
            return None
    return math.prod(counts)


def sweep_label(path: Path) -> str:
    """``[sweep, -m: 31 runs]`` for an experiment file that declares a sweep, else ``""``."""
    params = declared_sweep(path)
    if not params:
        return ""
    size = sweep_size(params)
    return f"[sweep, -m: {size} runs]" if size is not None else "[sweep, -m]"


def refuse_sweep_without_multirun(composed: Any, *, given: Iterable[str]) -> str | None:
    """Why a single run of ``composed`` (a composition with its hydra node) is refused:
    its configuration declares a sweep over keys the command line (``given``) leaves
    open. None when it declares none, or every swept key is given (one point)."""
    params = composed.hydra.sweeper.get("params") or {}
    keys = {ov.split("=", 1)[0].lstrip("+~") for ov in given}
    open_keys = [str(key) for key in params if str(key) not in keys]
    if not open_keys:
        return None
    name = composed.get(GROUP)
    size = sweep_size({key: params[key] for key in open_keys})
    runs = f", {size} runs" if size is not None else ""
    example = " ".join(f"{key}=VALUE" for key in open_keys)
    what, command = ((f"experiment {name}", f" (python -m pipeline -m experiment={name})") if name
                     else ("the configuration", ""))
    return (f"{what} is a sweep over {', '.join(open_keys)} (hydra.sweeper.params{runs}): run it with -m"
            f"{command}, or give {example} for one point")


__all__ = ["GROUP", "declared_sweep", "normalise_overrides", "refuse_sweep_without_multirun", "sweep_label",
           "sweep_size"]
