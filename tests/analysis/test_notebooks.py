"""The notebooks in ``analysis/notebooks/``: committed without outputs, and each runs end to end.

Every notebook reads its store from ``$ENERGYFLOW_STORE`` (first code cell). The
execution tests build a small store in-process with :func:`pipeline.cli.app.run` (the
helpers of ``tests/analysis/test_analysis_support.py``): two ``fig4_1`` runs (the notebook must
pick the later), one ``fig4_4`` run, a seven-point zeta sweep tagged ``zeta_sweep``,
the small sweeps of the other studies (``tests/analysis/test_sweep_figures.py``'s store: four
turns ratios, eight design runs, three SMD and two BPE initial conditions; and four
chain runs, two designs by two modes) for the sections of ``sweeps``, and one
closed-loop BPE run (``fig4_10``) at 801 samples. Each notebook is then
executed by nbclient in a ``python3`` kernel of this interpreter, with the store in
the kernel's environment; a failing cell fails the test with its traceback.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

import tests.analysis.test_analysis_support as support
from tests.conftest import ROOT
from tests.analysis.test_sweep_figures import SWEEP_IDS, build_sweep_store, composed_run

NOTEBOOKS = ROOT / "analysis" / "notebooks"

#: Notebook -> fewest images its run must produce (one per figure it draws).
EXPECTED = {"smd_study": 5, "bpe_study": 6, "sweeps": 9}

#: The small chain_mode_sweep of the sweeps notebook's last section.
CHAIN_SWEEP_ID = "test-notebook-chain-mode-sweep"

#: Damping ratios of the small sweep (0 .. 1.5; the crossover lies between 0.5 and 0.75).
SWEEP_ZETAS = (0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5)
SWEEP_ID = "test-notebook-zeta-sweep"
NOISE_SWEEP_ID = "test-notebook-zeta-sweep-noise"
SMD_SAMPLES = 201
CELL_TIMEOUT_S = 120


def _notebook_path(name: str) -> Path:
    return NOTEBOOKS / f"{name}.ipynb"


# --------------------------------------------------------------------- committed files
def test_every_notebook_is_listed():
    assert {p.stem for p in NOTEBOOKS.glob("*.ipynb")} == set(EXPECTED)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_notebook_is_committed_without_outputs(name):
    nb = json.loads(_notebook_path(name).read_text(encoding="utf-8"))
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert code, "a notebook without code cells"
    dirty = [i for i, c in enumerate(code) if c.get("outputs") or c.get("execution_count") is not None]
    assert not dirty, (f"{name}.ipynb has outputs or execution counts in code cells {dirty}; clear them "
                       "(e.g. `jupyter nbconvert --clear-output --inplace`) before committing")
    assert "execution" not in json.dumps([c.get("metadata", {}) for c in code]), "timing metadata left in"
    first = "".join(code[0]["source"])
    assert 'os.environ.get("ENERGYFLOW_STORE"' in first, "the first code cell must read ENERGYFLOW_STORE"
    assert nb["metadata"]["kernelspec"]["name"] == "python3"


# --------------------------------------------------------------------- execution
@pytest.fixture(scope="module")
def notebook_store(tmp_path_factory) -> tuple[Path, dict]:
    """A small store for the notebooks: (root, run ids by role)."""
    # Builds matplotlib's font cache here, if it is missing, rather than in a kernel
    # (whose "building the font cache" warning would count as stderr output).
    import matplotlib.font_manager  # noqa: F401

    root = tmp_path_factory.mktemp("notebooks") / "store"
    ids = {
        "fig4_1_old": support.smd_run(root, experiment="fig4_1", system__zeta=0.5, sim__samples=SMD_SAMPLES),
        "fig4_1": support.smd_run(root, experiment="fig4_1", sim__samples=SMD_SAMPLES),
        "fig4_4": support.smd_run(root, experiment="fig4_4", ic__name="smd_fig4_4", ic__x0=[-1.0, -0.5],
                                  sim__samples=SMD_SAMPLES),
        "sweep": [support.smd_run(root, experiment="zeta_sweep", sweep_id=SWEEP_ID, system__zeta=z,
                                  sim__samples=SMD_SAMPLES) for z in SWEEP_ZETAS],
        **build_sweep_store(root),
        "chain_mode_sweep": [composed_run(root, ["experiment=chain_mode_sweep", f"controller={design}",
                                                 f"ic.mode={mode}", "sim.samples=601", f"sweep_id={CHAIN_SWEEP_ID}"])
                             for design in ("dlqr", "lqr") for mode in (1, 2)],
        "fig4_10": support.bpe_run(root, experiment="fig4_10", samples=801, extra=("system.stages.root_locus=true",)),
        # Sections 7 and 8 of sweeps: a small sweep under white noise, a run with a buffer.
        "zeta_sweep_noise": [composed_run(root, ["experiment=zeta_sweep_noise", f"system.zeta={z}", "sim.samples=201",
                                                 f"sweep_id={NOISE_SWEEP_ID}"]) for z in (0.0, 0.7, 1.5)],
        "supply": composed_run(root, ["system=smd", "ic=smd_fig4_4", "sim.samples=201", "supply.enabled=true",
                                      "supply.efficiency=0.81"]),
    }
    return root, ids


def execute_notebook(name: str, store: Path):
    """Run every cell of a notebook (in its own folder) against ``store``; the executed notebook."""
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    path = _notebook_path(name)
    nb = nbformat.read(path, as_version=4)
    env = {**os.environ, "ENERGYFLOW_STORE": str(store), "OMP_NUM_THREADS": "1",
           # Headless: the notebooks switch to the inline backend themselves.
           "MPLBACKEND": "module://matplotlib_inline.backend_inline", "PYDEVD_DISABLE_FILE_VALIDATION": "1"}
    client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT_S, kernel_name="python3",
                                     resources={"metadata": {"path": str(path.parent)}})
    client.execute(env=env)
    return nb


def _outputs(nb) -> list[dict]:
    return [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]


def _text(nb) -> str:
    parts = []
    for out in _outputs(nb):
        if out["output_type"] == "stream":
            parts.append(out["text"])
        elif "data" in out:
            parts.append(out["data"].get("text/plain", ""))
    return "\n".join(parts)


@pytest.mark.slow
@pytest.mark.notebooks
@pytest.mark.processes  # a Jupyter kernel per notebook
@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_notebook_runs_end_to_end(name, notebook_store):
    root, ids = notebook_store
    nb = execute_notebook(name, root)
    outputs = _outputs(nb)
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(images) >= EXPECTED[name], f"{name}: {len(images)} image(s), expected {EXPECTED[name]}"
    errors = [o["text"] for o in outputs if o["output_type"] == "stream" and o["name"] == "stderr"]
    assert not errors, f"{name} wrote to stderr (a warning?):\n" + "\n".join(errors)
    text = _text(nb)
    if name == "smd_study":
        assert ids["fig4_1"] in text and ids["fig4_4"] in text
        assert "absorbs net energy from EVERY initial condition" in text  # zeta = 0.15
    elif name == "bpe_study":
        assert ids["fig4_10"] in text
        assert "rating_exceeded" in text
        assert "turns ratios N = " in text and "has no root locus" not in text  # its root locus section ran
    else:
        assert SWEEP_ID in text
        assert "largest share crosses zero" in text
        # A section per study, each on its own sweep.
        for sweep_id in (*SWEEP_IDS.values(), CHAIN_SWEEP_ID):
            assert f"sweep {sweep_id}," in text, sweep_id
        assert "stable for -248" in text and "within its 0.57 W rating" in text
        assert "the force absorbs net energy from every initial condition" in text
        assert "do NOT all lie" not in text and text.count("all lie inside") == 2
        assert f"sweep {NOISE_SWEEP_ID}," in text and "the force source absorbs on average" in text
        assert f"run {ids['supply']}: a buffer beside force saves" in text
