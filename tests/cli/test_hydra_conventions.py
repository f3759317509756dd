"""Hydra's conventions on the command line (issue 29, item 2): ``experiment=NAME``
without ``+`` (and with it), sweeps that need ``-m``, ``--help`` marking them, "did you
mean" for unknown keys, groups and options, and shell completion through
``python -m pipeline`` that never offers the internal schemas."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest

from pipeline.cli.app import CONF_DIR, main
from pipeline.config.experiments import declared_sweep
from tests.conftest import ROOT, snapshot


def _refused(args, *, tmp_path, capsys) -> str:
    before = snapshot(tmp_path)
    with pytest.raises(SystemExit) as info:
        main([*args, f"store.root={tmp_path / 'store'}"])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert snapshot(tmp_path) == before  # nothing written
    return err


@pytest.mark.parametrize("form", ["experiment=fig4_1", "+experiment=fig4_1"])
def test_an_experiment_runs_with_and_without_plus(form, tmp_path, capsys, monkeypatch):
    from analysis.loaders import load_runs

    monkeypatch.chdir(tmp_path)
    main([form, "sim.samples=51", "recording=off", f"store.root={tmp_path / 'store'}",
          f"hydra.run.dir={tmp_path / 'h'}"])
    runs = load_runs(tmp_path / "store")
    assert list(runs["experiment"]) == ["fig4_1"]
    assert runs["zeta"].iloc[0] == pytest.approx(0.15)  # the experiment's own value, not the default's
    assert "system=smd" in capsys.readouterr().out


def test_both_forms_compose_the_same_configuration_through_the_api():
    from omegaconf import OmegaConf

    from pipeline.api import compose_config

    for name in ("zeta_sweep", "design_bpe", "chain_modes"):
        plain, plus = compose_config([f"experiment={name}"]), compose_config([f"+experiment={name}"])
        assert OmegaConf.to_yaml(plain) == OmegaConf.to_yaml(plus) and plain.experiment == name


def test_a_sweep_experiment_without_m_is_refused_naming_m(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    err = _refused(["experiment=zeta_sweep"], tmp_path=tmp_path, capsys=capsys)
    assert err.startswith("error: experiment zeta_sweep is a sweep over system.zeta") and "-m" in err
    assert "31 runs" in err
    # Only the keys still open are the sweep's: chain_mode_sweep with its controller given.
    err = _refused(["+experiment=chain_mode_sweep", "controller=dlqr"], tmp_path=tmp_path, capsys=capsys)
    assert "over ic.mode " in err and "3 runs" in err and "controller" not in err.split("over")[1]


def test_one_point_of_a_sweep_experiment_runs_without_m(tmp_path, monkeypatch):
    from analysis.loaders import load_runs

    monkeypatch.chdir(tmp_path)
    main(["experiment=zeta_sweep", "system.zeta=0.35", "sim.samples=51", "recording=off",
          f"store.root={tmp_path / 'store'}", f"hydra.run.dir={tmp_path / 'h'}"])
    runs = load_runs(tmp_path / "store")
    assert len(runs) == 1 and runs["zeta"].iloc[0] == pytest.approx(0.35)


def test_help_marks_every_sweep_and_only_sweeps(capsys):
    main(["--help"])
    text = capsys.readouterr().out
    assert "experiment=NAME" in text
    for path in sorted((CONF_DIR / "experiment").glob("*.yaml")):
        line = next(ln for ln in text.splitlines() if ln.startswith(f"  {path.stem} "))
        assert ("[sweep, -m" in line) == bool(declared_sweep(path)), line
    zeta = next(ln for ln in text.splitlines() if ln.startswith("  zeta_sweep "))
    assert "[sweep, -m: 31 runs]" in zeta
    assert all(len(line) <= 120 for line in text.splitlines())


@pytest.mark.parametrize("args, expected", [
    (["system=smd", "system.zetta=0.5"],
     "error: unknown key system.zetta (did you mean system.zeta? valid keys under system: "
     "name, mass, stiffness, zeta, damping)"),
    (["system=smd", "+system.zetta=0.5"], "error: unknown key system.zetta (did you mean system.zeta? "),
    (["system.beam.lenght=0.3"], "error: unknown key system.beam.lenght (did you mean system.beam.length? "),
    (["sytem=smd"], "error: unknown config group or key sytem (did you mean system"),
    (["system=smdd"], "error: unknown option 'smdd' for config group 'system' (did you mean smd? "
                      f"available: {', '.join(sorted(p.stem for p in (CONF_DIR / 'system').glob('*.yaml')))})"),
    (["experiment=fig4_l"], "error: unknown option 'fig4_l' for config group 'experiment' (did you mean "),
    (["-m", "system=smd", "controller=dlqr,plac"], "(did you mean place? available: "),
])
def test_unknown_names_get_the_valid_ones_and_a_suggestion(args, expected, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    err = _refused(args, tmp_path=tmp_path, capsys=capsys)
    assert err.startswith(expected) or expected in err, err
    assert "SMDSystemConfig" not in err and "_schema" not in err


def test_an_unknown_group_lists_the_groups():
    from pipeline.cli.app import BadInput, validate

    with pytest.raises(BadInput) as info:
        validate(["contoller=dlqr"])
    text = str(info.value)
    assert "did you mean controller?" in text
    assert "config groups: controller, disturbance, experiment, ic, recording, sim, store, system;" in text


def _complete(line: str, env: dict) -> list[str]:
    script = ('eval "$(python -m pipeline -sc install=bash)"\n'
              'read -a COMP_WORDS <<< "$COMP_LINE"; COMP_CWORD=$((${#COMP_WORDS[@]}-1)); '
              'COMP_POINT=${#COMP_LINE}\n'
              '[[ "$COMP_LINE" == *" " ]] && COMP_CWORD=${#COMP_WORDS[@]}\n'
              '_energyflow_completion; printf "%s\\n" "${COMPREPLY[@]}"')
    proc = subprocess.run(["bash", "-c", script], cwd=ROOT, env={**env, "COMP_LINE": line},
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.split()


@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
def test_completion_through_python_m_pipeline_offers_no_internal_schema():
    # `python` on the PATH is this interpreter's, as in the project's activated venv.
    folder = os.path.dirname(sys.executable)
    if not os.path.isfile(os.path.join(folder, "python")):
        pytest.skip("no `python` beside this interpreter")
    env = {**os.environ, "PATH": f"{folder}{os.pathsep}{os.environ['PATH']}", "PYTHONPATH": str(ROOT)}
    assert _complete("python -m pipeline system=", env) == sorted(
        f"system={p.stem}" for p in (CONF_DIR / "system").glob("*.yaml"))
    assert _complete("python -m pipeline controller=", env) == sorted(
        f"controller={p.stem}" for p in (CONF_DIR / "controller").glob("*.yaml"))
    assert "system.zeta=" in _complete("python -m pipeline system=smd system.ze", env)
    assert "experiment=zeta_sweep" in _complete("python -m pipeline experiment=z", env)
    # Another python command is left to the shell's default.
    assert _complete("python -m http.server ", env) == []


def test_uninstall_names_the_function():
    proc = subprocess.run([sys.executable, "-m", "pipeline", "-sc", "uninstall=bash"], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "unset -f _energyflow_completion" in proc.stdout
