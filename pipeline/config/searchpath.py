"""Where the configuration is: the project's ``conf/`` and the user's own folders.

The top-level ``conf/`` of the repository is the configuration's source. The wheel carries
it as the package ``pipeline.conf`` (``package-dir`` in ``pyproject.toml``), so an
installed package finds it beside its modules (``pipeline/conf``), a checkout (or an
editable install) in the repository's ``conf/``; either way Hydra reads it as a folder
through a path relative to this module, wherever the command is started.

A user's own configs go beside ours, the way Hydra applications are extended: a folder of
the same groups (``experiment/``, ``system/``, ``controller/``, ...) named with
``--config-dir`` (``-cd``) or ``hydra.searchpath=[file://FOLDER]``. Its options compose
with the packaged ones; an option of the same name as a packaged one is the package's
(Hydra's order: the primary folder first, then the added ones).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable, Sequence

_PACKAGE = Path(__file__).resolve().parents[1]


def packaged_conf_dir() -> Path:
    """The project's configuration folder: ``pipeline/conf`` of an installed package, else
    the checkout's top-level ``conf/`` (a source tree or an editable install)."""
    installed = _PACKAGE / "conf"
    return installed if installed.is_dir() else _PACKAGE.parent / "conf"


#: The folder of ``config.yaml`` and the project's config groups.
CONF_DIR = packaged_conf_dir()


#: The flags that name the user's folder (Hydra's ``--config-dir``).
CONFIG_DIR_FLAGS = ("--config-dir", "-cd")


class ConfigDirError(ValueError):
    """A ``--config-dir`` that is not a folder; the message is one line."""


def config_dir_argument(args: Sequence[str]) -> str | None:
    """The folder ``--config-dir`` / ``-cd`` names in ``args`` (as given), None without one.

    Hydra takes the last one given (its argument parser stores one value), and so does
    this; ``--config-dir=FOLDER`` is the same flag.
    """
    found = None
    it = iter(args)
    for arg in it:
        if arg in CONFIG_DIR_FLAGS:
            found = next(it, None)
        elif arg.startswith("--config-dir="):
            found = arg.split("=", 1)[1]
    return found


def searchpath_dirs(overrides: Iterable[str]) -> list[Path]:
    """The folders a ``hydra.searchpath=[...]`` override adds (its ``file://`` entries and
    plain paths; a ``pkg://`` entry is a package's, resolved where it is a folder)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    lines = [ov for ov in overrides if ov.lstrip("+").split("=", 1)[0] == "hydra.searchpath"]
    if not lines:
        return []
    try:
        parsed = OverridesParser.create().parse_overrides(lines)
    except Exception:  # a malformed override: Hydra says what is wrong when it composes
        return []
    found = []
    for override in parsed:
        value = override.value()
        for entry in value if isinstance(value, list) else [value]:
            folder = _entry_folder(str(entry))
            if folder is not None:
                found.append(folder)
    return found


def _entry_folder(entry: str) -> Path | None:
    if entry.startswith("pkg://"):
        import importlib.resources

        try:
            resource = importlib.resources.files(entry[len("pkg://"):].replace("/", "."))
        except (ImportError, TypeError, ValueError):
            return None
        return Path(str(resource)) if resource.is_dir() else None
    folder = Path(entry[len("file://"):] if entry.startswith("file://") else entry).expanduser()
    return folder.resolve() if folder.is_dir() else None


def user_config_dir(config_dir: str | Path | None) -> Path | None:
    """``config_dir`` as an absolute folder (as Hydra takes it: from the working
    directory), None for None.

    Raises
    ------
    ConfigDirError
        When it is not a folder.
    """
    if config_dir is None:
        return None
    folder = Path(config_dir).expanduser().absolute()
    if not folder.is_dir():
        raise ConfigDirError(f"--config-dir: no folder '{folder}'")
    return folder


def config_search_path(config_dir: Path | None = None) -> Any:
    """Hydra's search path as ``@hydra.main`` builds it over :data:`CONF_DIR`, with the
    user's folder where Hydra puts a ``--config-dir`` (after the primary folder and the
    plugins' entries, before the structured configs)."""
    from hydra._internal.utils import create_config_search_path
    from hydra.core.config_search_path import SearchPathQuery

    search_path = create_config_search_path(str(CONF_DIR))
    if config_dir is not None:
        search_path.prepend(provider="command-line", path=f"file://{config_dir}",
                            anchor=SearchPathQuery(provider="schema"))
    return search_path


def config_dirs(config_dir: Path | None = None, *, overrides: Iterable[str] = ()) -> tuple[Path, ...]:
    """The configuration folders in Hydra's order: :data:`CONF_DIR`, the user's
    ``--config-dir``, then the folders of a ``hydra.searchpath`` override."""
    dirs = [CONF_DIR, *([config_dir] if config_dir is not None else []), *searchpath_dirs(overrides)]
    unique: list[Path] = []
    for folder in dirs:
        if folder not in unique:
            unique.append(folder)
    return tuple(unique)


def option_files(group: str, dirs: Sequence[Path] = (CONF_DIR,)) -> dict[str, Path]:
    """The YAML options of config group ``group`` (``system``, ``system/opamp``) by name,
    each from the first folder of ``dirs`` that has it (the one Hydra composes)."""
    found: dict[str, Path] = {}
    for folder in dirs:
        for path in sorted((folder / group).glob("*.yaml")) if (folder / group).is_dir() else ():
            found.setdefault(path.stem, path)
    return dict(sorted(found.items()))


def group_names(dirs: Sequence[Path] = (CONF_DIR,)) -> list[str]:
    """Every config group with a YAML option in any of ``dirs`` (``system/opamp`` for a
    nested one)."""
    groups = set()
    for folder in dirs:
        groups.update(str(p.relative_to(folder)) for p in folder.rglob("*")
                      if p.is_dir() and any(p.glob("*.yaml")))
    return sorted(groups)


__all__ = ["CONF_DIR", "ConfigDirError", "config_dir_argument", "config_dirs", "config_search_path",
           "group_names", "option_files", "packaged_conf_dir", "searchpath_dirs", "user_config_dir"]
