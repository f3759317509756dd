"""The documentation's CLI reference, generated from conf/ (docs/_ext/confref.py): every
config group, every option and every named experiment is listed, and the sweeps are
marked and given with -m. No Sphinx needed (CI builds the site itself with make docs)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from pipeline.config.searchpath import group_names, option_files

DOCS = Path(__file__).resolve().parents[2] / "docs"


@pytest.fixture(scope="module")
def confref():
    spec = importlib.util.spec_from_file_location("confref", DOCS / "_ext" / "confref.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("confref", module)
    spec.loader.exec_module(module)
    return module


def _write_conf(root: Path) -> Path:
    (root / "system").mkdir(parents=True)
    (root / "system" / "toy.yaml").write_text("# A toy system. Second sentence.\nmass: 1.0\n")
    (root / "experiment").mkdir()
    (root / "experiment" / "one.yaml").write_text("# @package _global_\n# One run of the toy.\nexperiment: one\n")
    (root / "experiment" / "many.yaml").write_text(
        "# @package _global_\n# A sweep of the toy's mass.\n#   python -m pipeline -m +experiment=many\n"
        "hydra:\n  sweeper:\n    params:\n      system.mass: 1,2,3\n")
    (root / "config.yaml").write_text("defaults:\n  - system: toy\n")
    return root


def test_every_group_option_and_experiment_is_listed(confref):
    groups = confref.config_groups_markdown()
    for group in group_names():
        if group.split("/")[0] in ("experiment", "hydra"):
            continue
        assert f"### `{group}`" in groups
        for option in option_files(group):
            assert f"| `{group}={option}` |" in groups
    table = confref.experiments_table_markdown()
    sections = confref.experiments_sections_markdown()
    experiments = option_files("experiment")
    assert experiments
    for name, path in experiments.items():
        sweep = bool(confref.swept_params(path))
        # conf/config.yaml lists the experiment group, so the plain form (experiment=NAME).
        assert (f"python -m pipeline -m experiment={name}`" in table) == sweep
        assert f"### `{name}`{' (sweep)' if sweep else ''}\n" in sections
    assert any(confref.swept_params(path) for path in experiments.values())


def test_a_users_conf_is_read_as_well(confref, tmp_path):
    root = _write_conf(tmp_path / "conf")
    groups = confref.config_groups_markdown((root,))
    assert "| `system=toy` | A toy system. |" in groups
    assert "experiment" not in groups
    table = confref.experiments_table_markdown((root,))
    assert "`python -m pipeline -m +experiment=many` | sweep over `system.mass` | A sweep of the toy's mass. |" in table
    assert "`python -m pipeline +experiment=one` | one run | One run of the toy. |" in table
    sections = confref.experiments_sections_markdown((root,))
    assert "- `system.mass`: `1,2,3`" in sections
    assert "-m +experiment=many\n```" in sections and "python -m pipeline -m +experiment=many\n" in sections
    assert sections.count("python -m pipeline -m +experiment=many") == 1  # the comment's own command is left out


def test_an_optional_experiment_in_the_defaults_drops_the_plus(confref, tmp_path):
    root = _write_conf(tmp_path / "conf")
    (root / "config.yaml").write_text("defaults:\n  - system: toy\n  - optional experiment: null\n")
    assert "`python -m pipeline -m experiment=many`" in confref.experiments_table_markdown((root,))


def test_write_reference_writes_the_parts_and_keeps_unchanged_files(confref, tmp_path):
    root = _write_conf(tmp_path / "conf")
    out = tmp_path / "generated"
    written = confref.write_reference(out, (root,))
    assert sorted(p.name for p in written) == ["config-groups.md", "experiments-table.md", "experiments.md"]
    before = {p: p.stat().st_mtime_ns for p in written}
    confref.write_reference(out, (root,))
    assert {p: p.stat().st_mtime_ns for p in written} == before
    for page in ("cli.md", "studies.md"):
        text = (DOCS / page).read_text()
        assert "_generated/" in text
