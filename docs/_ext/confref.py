"""The CLI reference generated from ``conf/``: every config group, its options and each
option's opening comment, and the named experiments with the sweeps marked.

``docs/conf.py`` calls :func:`write_reference` when the build starts, so the pages
always list what ``conf/`` holds (``cli.md`` and ``studies.md`` include the files it
writes to ``docs/_generated/``, which git ignores). The functions are plain Python
(no Sphinx) so that a test can check their output.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml

from pipeline.config.searchpath import CONF_DIR, group_names, option_files

#: Groups that are not a user's choice of study part (experiments have their own list).
_NOT_LISTED = ("experiment", "hydra")


def opening_comment(path: Path) -> list[str]:
    """The lines of the comment that opens a YAML file, without ``#``, without Hydra's
    ``# @package`` line and without the example commands it shows (``python -m ...``; the
    pages give the command themselves); empty when the file opens without one."""
    lines: list[str] = []
    for line in path.read_text().splitlines():
        text = line.strip()
        if text.startswith("# @package"):
            continue
        if not text.startswith("#"):
            if lines:
                break
            continue
        body = text[1:].strip()
        if not body.startswith("python -m"):
            lines.append(body)
    while lines and not lines[-1].strip():
        lines.pop()
    return lines


def first_sentence(path: Path) -> str:
    """The opening comment's first sentence, as one line (a summary for a table): up to
    the first full stop followed by a capital, or the whole comment."""
    text = " ".join(line.strip() for line in opening_comment(path) if line.strip())
    match = re.search(r"\.\s+(?=[A-Z])", text)
    return text[: match.start() + 1] if match else text


def swept_params(path: Path) -> dict[str, str]:
    """The sweeper's parameters of an experiment (``hydra.sweeper.params``): key to its
    values as written, empty for an experiment that is one run."""
    data: Any = yaml.safe_load(path.read_text()) or {}
    params = ((data.get("hydra") or {}).get("sweeper") or {}).get("params") or {}
    return {str(key): str(value) for key, value in params.items()}


def experiment_prefix(dirs: Sequence[Path] = (CONF_DIR,)) -> str:
    """``experiment=`` when ``config.yaml``'s defaults list names an (optional)
    experiment group, else ``+experiment=`` (Hydra's way to add a group it does not)."""
    data: Any = yaml.safe_load((dirs[0] / "config.yaml").read_text()) or {}
    for entry in data.get("defaults") or []:
        if isinstance(entry, dict) and any(str(key).split()[-1] == "experiment" for key in entry):
            return "experiment="
    return "+experiment="


def _escape(text: str) -> str:
    return text.replace("|", "\\|")


def _values(value: str, *, width: int = 60) -> str:
    return value if len(value) <= width else value[: width - 3].rsplit(",", 1)[0] + ",..."


def _command(name: str, path: Path, prefix: str) -> str:
    sweep = "-m " if swept_params(path) else ""
    return f"python -m pipeline {sweep}{prefix}{name}"


def config_groups_markdown(dirs: Sequence[Path] = (CONF_DIR,)) -> str:
    """A section per config group (``system``, ``system/opamp``, ...): a table of its
    options (``group=option``) and each option's opening comment line."""
    out: list[str] = []
    for group in group_names(dirs):
        if Path(group).parts[0] in _NOT_LISTED:
            continue
        out += [f"### `{group}`", "", "| option | what it is |", "| --- | --- |"]
        for name, path in option_files(group, dirs).items():
            out.append(f"| `{group}={name}` | {_escape(first_sentence(path))} |")
        out.append("")
    return "\n".join(out)


def experiments_table_markdown(dirs: Sequence[Path] = (CONF_DIR,)) -> str:
    """One row per named experiment: its command (with ``-m`` for a sweep), whether it
    is a sweep (and over which keys) and its opening comment line."""
    prefix = experiment_prefix(dirs)
    out = ["| experiment | command | sweep | what it is |", "| --- | --- | --- | --- |"]
    for name, path in option_files("experiment", dirs).items():
        params = swept_params(path)
        sweep = "sweep over " + ", ".join(f"`{key}`" for key in params) if params else "one run"
        out.append(f"| `{name}` | `{_command(name, path, prefix)}` | {sweep} | {_escape(first_sentence(path))} |")
    return "\n".join(out) + "\n"


def experiments_sections_markdown(dirs: Sequence[Path] = (CONF_DIR,),
                                  figures: Mapping[str, Sequence[tuple[str, str]]] | None = None) -> str:
    """A section per named experiment: its whole opening comment (what it shows and the
    question it answers), its command, for a sweep the swept keys and values, and the
    figures drawn from its runs: ``figures`` maps an experiment to (image path relative
    to the including page, caption) pairs (the gallery's, :func:`gallery.study_figures`)."""
    prefix = experiment_prefix(dirs)
    figures = figures or {}
    out: list[str] = []
    for name, path in option_files("experiment", dirs).items():
        params = swept_params(path)
        kind = " (sweep)" if params else ""
        # The label is what other pages (the gallery) link to: {ref}`study-NAME`.
        out += [f"(study-{name})=", f"### `{name}`{kind}", ""]
        out += [" ".join(line for line in opening_comment(path) if line), ""]
        out += ["```sh", _command(name, path, prefix), "```", ""]
        if params:
            out += ["Swept (`hydra.sweeper.params`, one run per combination):", ""]
            out += [f"- `{key}`: `{_values(value)}`" for key, value in params.items()]
            out.append("")
        out += [f"Config: `conf/experiment/{path.name}`.", ""]
        for image, caption in figures.get(name, ()):
            out += [f"```{{figure}} {image}", ":width: 100%", "", caption, "```", ""]
    return "\n".join(out)


def write_reference(out_dir: Path, dirs: Sequence[Path] = (CONF_DIR,),
                    figures: Mapping[str, Sequence[tuple[str, str]]] | None = None) -> list[Path]:
    """Write the generated pages' parts to ``out_dir`` (``figures``: as for
    :func:`experiments_sections_markdown`); a file whose text is unchanged is left alone
    (Sphinx then keeps the pages that include it)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    parts = {
        "config-groups.md": config_groups_markdown(dirs),
        "experiments-table.md": experiments_table_markdown(dirs),
        "experiments.md": experiments_sections_markdown(dirs, figures),
    }
    written = []
    for name, text in parts.items():
        path = out_dir / name
        if not path.is_file() or path.read_text() != text:
            path.write_text(text)
        written.append(path)
    return written
