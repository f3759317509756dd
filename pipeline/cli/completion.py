"""Shell completion for ``python -m pipeline`` as for ``energyflow``.

Hydra's bash script completes ``python FILE.py`` and an installed command; for
``python -m pipeline`` it looks for a file named ``-m`` and gives up. :func:`install_script`
is the same script taught the module form, and a query (``-sc query=bash``) from either
form is answered by Hydra's own completion on the project's app, with ``COMP_LINE``
written as the installed command's and the internal schemas (``smd_schema``,
``controller_schema``) never offered.
"""

from __future__ import annotations

import os
import re
from typing import Any, List, Optional

from hydra.core.config_loader import ConfigLoader
from hydra.core.object_type import ObjectType

from pipeline.config.hints import public

#: The shells whose completion this module writes (zsh runs the bash script under
#: ``bashcompinit``, as Hydra's own zsh completion does).
BASH_LIKE = ("bash", "zsh")

_MODULE_FORM = re.compile(r"^\s*\S*python[0-9.]*\s+-m\s+pipeline(?=\s|$)")

_SCRIPT = r"""_energyflow_completion()
{
    local words=($COMP_LINE) helper choices word
    if [[ "${words[0]##*/}" == python* ]]; then
        # python -m pipeline ...; any other python command: the shell's default
        [[ "${words[1]}" == "-m" && "${words[2]}" == "pipeline" ]] || return
        helper="${words[0]} -m pipeline"
    else
        helper="${words[0]}"
    fi
    choices=$(COMP_POINT=$COMP_POINT COMP_LINE=$COMP_LINE $helper -sc query=bash 2>/dev/null)
    word=${words[$COMP_CWORD]}
    COMPREPLY=($(compgen -o nospace -o default -W "$choices" -- "$word"))
}
export _ENERGYFLOW_OLD_COMP="$(complete -p python 2>/dev/null)"
COMP_WORDBREAKS=${COMP_WORDBREAKS//=}
complete -o nospace -o default -F _energyflow_completion energyflow python python3"""


def completion_request(args: list[str]) -> Optional[str]:
    """The value of ``-sc``/``--shell-completion`` in ``args`` (``install=bash``), None
    without one."""
    it = iter(args)
    for arg in it:
        if arg in ("-sc", "--shell-completion"):
            return next(it, "")
        if arg.startswith("--shell-completion="):
            return arg.split("=", 1)[1]
    return None


def install_script() -> str:
    """The bash (and zsh) script that completes ``energyflow`` and ``python -m pipeline``."""
    return _SCRIPT


def uninstall_script() -> str:
    return ("complete -r energyflow python python3 2>/dev/null\n"
            "unset -f _energyflow_completion\n"
            'eval "$_ENERGYFLOW_OLD_COMP"\n'
            "unset _ENERGYFLOW_OLD_COMP")


def as_installed_command(line: str) -> str:
    """A completion line of ``python -m pipeline ...`` written ``energyflow ...`` (Hydra's
    query strips one command word; it would take ``-m`` for an override)."""
    return _MODULE_FORM.sub("energyflow", line, count=1)


class PublicOptions(ConfigLoader):
    """A config loader (``inner``) whose group options leave out the internal schemas:
    what completion offers."""

    def __init__(self, inner: ConfigLoader):
        self._inner = inner

    def get_group_options(self, group_name: str, results_filter: Optional[ObjectType] = ObjectType.CONFIG,
                          config_name: Optional[str] = None, overrides: Optional[List[str]] = None) -> List[str]:
        return public(self._inner.get_group_options(group_name, results_filter, config_name=config_name,
                                                    overrides=overrides))

    def load_configuration(self, *args: Any, **kwargs: Any) -> Any:
        return self._inner.load_configuration(*args, **kwargs)

    def load_sweep_config(self, *args: Any, **kwargs: Any) -> Any:
        return self._inner.load_sweep_config(*args, **kwargs)

    def get_search_path(self) -> Any:
        return self._inner.get_search_path()

    def get_sources(self) -> Any:
        return self._inner.get_sources()

    def list_groups(self, parent_name: str) -> List[str]:
        return self._inner.list_groups(parent_name)

    def compute_defaults_list(self, *args: Any, **kwargs: Any) -> Any:
        return self._inner.compute_defaults_list(*args, **kwargs)


def complete(app: Any, request: str, *, config_name: str) -> bool:
    """Answer ``-sc REQUEST`` on ``app`` (a Hydra app over ``conf/``); False for a request
    this module leaves to Hydra (another shell's install)."""
    command, _, shell = request.partition("=")
    if command == "install" and shell in BASH_LIKE:
        print(install_script())
        return True
    if command == "uninstall" and shell in BASH_LIKE:
        print(uninstall_script())
        return True
    if command != "query":
        return False
    if "COMP_LINE" in os.environ:
        os.environ["COMP_LINE"] = as_installed_command(os.environ["COMP_LINE"])
    app.config_loader = PublicOptions(app.config_loader)
    app.shell_completion(config_name=config_name, overrides=[request])
    return True


__all__ = ["PublicOptions", "as_installed_command", "complete", "completion_request", "install_script",
           "uninstall_script"]
