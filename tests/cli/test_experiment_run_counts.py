"""Every sweep experiment's header says how many runs it makes: the count it states is
the product of its sweeper's value lists (issue 29, item 6: ``ic_sweep_bpe`` said 6
and had 4)."""

from __future__ import annotations

import math
import re

import pytest
import yaml

from pipeline.cli.app import CONF_DIR

EXPERIMENTS = sorted((CONF_DIR / "experiment").glob("*.yaml"))


def _sweep_sizes(params: dict) -> list[int]:
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parser = OverridesParser.create()
    return [len(list(parser.parse_override(f"{key}={value}").sweep_string_iterator()))
            for key, value in params.items()]


def _stated_runs(text: str) -> int | None:
    """The ``N runs`` of the header comment (``(3 x 4 = 12 runs)``, ``(8 runs)``)."""
    header = " ".join(line.lstrip("# ") for line in text.splitlines() if line.startswith("#"))
    found = re.search(r"\((?:[^()]*?=\s*)?(\d+) runs\b", header)
    return int(found.group(1)) if found else None


@pytest.mark.parametrize("path", EXPERIMENTS, ids=[p.stem for p in EXPERIMENTS])
def test_a_sweeps_stated_run_count_is_its_sweepers(path):
    text = path.read_text()
    params = (((yaml.safe_load(text) or {}).get("hydra") or {}).get("sweeper") or {}).get("params")
    if not params:
        return
    stated = _stated_runs(text)
    assert stated is not None, f"{path.name}: the header comment does not say how many runs the sweep makes"
    assert stated == math.prod(_sweep_sizes(params)), f"{path.name}: says {stated} runs"


def test_the_count_is_read_from_the_header():
    assert _stated_runs("# designs (3 x 4 = 12 runs). Answers") == 12
    assert _stated_runs("# a grid\n# of positions (8 runs).\nexperiment: x") == 8
    assert _sweep_sizes({"ic.x0": "[-1.0,-0.5],[0.1,0.0],[1.0,0.0]", "controller": "dlqr,place"}) == [3, 2]
