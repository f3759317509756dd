""""Did you mean": the valid names beside an unknown key, config group or option.

OmegaConf words a misspelt key after its internal schema (``Key 'zetta' not in
'SMDSystemConfig'``); these messages name the key as it was typed, the closest valid
names (:func:`difflib.get_close_matches`) and every valid one.
"""

from __future__ import annotations

import difflib
import re
from pathlib import Path
from typing import Any, Iterable, Sequence

#: Options of the typed schemas Hydra's ConfigStore holds: internal, never offered.
INTERNAL_SUFFIX = "_schema"


def public(options: Iterable[str]) -> list[str]:
    """``options`` without the internal schemas (``smd_schema``, ``controller_schema``)."""
    return [name for name in options if not name.endswith(INTERNAL_SUFFIX)]


def did_you_mean(word: str, candidates: Sequence[str], *, prefix: str = "") -> str:
    """``"did you mean a? "`` (or ``"a or b? "``) for the close matches of ``word``, each
    written after ``prefix``; ``""`` for none."""
    close = difflib.get_close_matches(word, list(candidates), n=3, cutoff=0.6)
    return f"did you mean {' or '.join(prefix + name for name in close)}? " if close else ""


def unknown_option(option: str, group: str, options: Sequence[str]) -> str:
    """``unknown option 'smdd' for config group 'system' (did you mean smd? available: ...)``."""
    options = public(options)
    return (f"unknown option '{option}' for config group '{group}' "
            f"({did_you_mean(option, options)}available: {', '.join(options)})")


def unknown_key(full_key: str, valid: Sequence[str], *, groups: Sequence[str] = ()) -> str:
    """``unknown key system.zetta (did you mean system.zeta? valid keys: ...)``; at the top
    level (no dot), also the config groups (``sytem``: did you mean system?)."""
    parent, _, leaf = full_key.rpartition(".")
    prefix = f"{parent}." if parent else ""
    valid = [key for key in valid if key != "hydra"]
    if parent:
        hint = did_you_mean(leaf, valid, prefix=prefix)
        return f"unknown key {full_key} ({hint}valid keys under {parent}: {', '.join(valid)})"
    names = sorted(set(groups) | set(valid))
    keys = [key for key in valid if key not in groups]
    listed = f"config groups: {', '.join(groups)}; other keys: {', '.join(keys)}" if groups else \
        f"valid keys: {', '.join(valid)}"
    what = "config group or key" if groups else "key"
    return f"unknown {what} {full_key} ({did_you_mean(full_key, names)}{listed})"


def describe_key_error(exc: BaseException, *, dirs: Sequence[Path] = ()) -> str | None:
    """The message for a composition that failed on an unknown key (an OmegaConf
    ``ConfigAttributeError``/``ConfigKeyError`` somewhere in ``exc``'s causes), None for
    any other failure. ``dirs``: the configuration folders (their config groups are
    offered for an unknown top-level name)."""
    from omegaconf import DictConfig
    from omegaconf.errors import ConfigAttributeError, ConfigKeyError

    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, (ConfigAttributeError, ConfigKeyError)) and getattr(exc, "full_key", None):
            parent = getattr(exc, "parent_node", None)
            if not isinstance(parent, DictConfig) or "not in" not in str(exc):
                return None
            valid = [str(key) for key in parent.keys()]
            full_key = str(exc.full_key)
            return unknown_key(full_key, valid, groups=_groups(full_key, dirs))
        exc = exc.__cause__ or exc.__context__
    return None


def describe_unknown_keys(cfg: Any, message: str, *, dirs: Sequence[Path] = ()) -> str:
    """``message`` (``Key 'zetaa' not in 'SMDSystemConfig' (key system.zetaa)``, as
    :func:`pipeline.config.schemas.unknown_keys` words an added key) reworded with the valid
    keys of its node in the composed ``cfg``."""
    from omegaconf import DictConfig, OmegaConf

    found = re.search(r"\(key ([^)]+)\)$", message)
    if not found:
        return message
    full_key = found.group(1)
    parent = full_key.rpartition(".")[0]
    node = OmegaConf.select(cfg, parent) if parent else cfg
    if not isinstance(node, DictConfig):
        return message
    kind = OmegaConf.get_type(node)
    import dataclasses

    declared = [f.name for f in dataclasses.fields(kind)] if dataclasses.is_dataclass(kind) else list(node.keys())
    return unknown_key(full_key, [str(k) for k in declared], groups=_groups(full_key, dirs))


def _groups(full_key: str, dirs: Sequence[Path]) -> list[str]:
    """The config groups offered for an unknown top-level name (``sytem``, ``systm/opamp``)."""
    if "." in full_key or not dirs:
        return []
    from pipeline.config.searchpath import group_names

    names = [g for g in group_names(dirs) if Path(g).name != "hydra" and not g.startswith("hydra")]
    return [g for g in names if "/" in g] if "/" in full_key else [g for g in names if "/" not in g]


__all__ = ["INTERNAL_SUFFIX", "describe_key_error", "describe_unknown_keys", "did_you_mean", "public",
           "unknown_key", "unknown_option"]
