# The README's first two commands: `make run` and `make test`. Both create .venv with
# the project installed (editable: the checkout's code and conf/ run as they are edited) when missing:
# `make run` only what a run imports, `make test` the test extra on top. Every install is
# held to .ci/constraints.txt (the versions the golden stores were made with: another
# numpy, scipy or OpenBLAS moves the last bits of the numbers).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
CONSTRAINTS := .ci/constraints.txt
RUN_STAMP := $(VENV)/.installed-run
TEST_STAMP := $(VENV)/.installed-test
STORE ?= outputs/store
TEST_WORKERS ?= 2
export OMP_NUM_THREADS ?= 1

.PHONY: run test test-fast lint docs bench figures viewer-shots notebook dist clean-outputs venv constraints

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(RUN_STAMP): pyproject.toml $(CONSTRAINTS) | $(BIN)/python
	$(BIN)/python -m pip install --quiet -c $(CONSTRAINTS) -e .
	touch $(RUN_STAMP)

$(TEST_STAMP): pyproject.toml $(RUN_STAMP)
	$(BIN)/python -m pip install --quiet -c $(CONSTRAINTS) -e '.[test]'
	touch $(TEST_STAMP)

venv: $(RUN_STAMP)

run: $(RUN_STAMP)
	$(BIN)/python -m pipeline $(ARGS)

# The suite's modules spread over TEST_WORKERS processes (pytest-xdist), each module whole;
# the 25 slowest tests listed at the end.
test: $(TEST_STAMP)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile --durations=25 $(PYTEST_ARGS)

# A maintainer's inner loop: every layer's in-process tests, without the slow ones and
# without what starts processes, the S3 server, notebooks, Ray or the installed package
# (the markers of pyproject.toml; tests/conftest.py sets processes and s3 itself).
FAST := not slow and not processes and not s3 and not notebooks and not ray and not installed

test-fast: $(TEST_STAMP)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile -m "$(FAST)" $(PYTEST_ARGS)

# ruff over the tree, the rules of pyproject.toml's [tool.ruff] (no formatting); CI runs
# it before make test. It needs ruff alone (the lint extra), not the project, so it
# installs only ruff, at the version .ci/constraints.txt pins.
LINT_STAMP := $(VENV)/.installed-lint

$(LINT_STAMP): pyproject.toml $(CONSTRAINTS) | $(BIN)/python
	$(BIN)/python -m pip install --quiet -c $(CONSTRAINTS) ruff
	touch $(LINT_STAMP)

lint: $(LINT_STAMP)
	$(BIN)/python -m ruff check .

# The documentation site (Sphinx, MyST pages, numpydoc docstrings, furo) in outputs/docs,
# every warning an error; the docs extra on top of the runtime install (autodoc imports
# the modules). The CLI reference is generated from conf/ at build time (docs/_ext); the
# gallery's figures too (docs/_ext/gallery.py: the studies run into a temporary store on two
# processes, a few minutes; drawn again only when pipeline/, analysis/ or conf/ changed); the
# API pages' stubs are made afresh each time (a module no longer listed leaves none behind).
DOCS_STAMP := $(VENV)/.installed-docs

$(DOCS_STAMP): pyproject.toml $(RUN_STAMP)
	$(BIN)/python -m pip install --quiet -c $(CONSTRAINTS) -e '.[docs]'
	touch $(DOCS_STAMP)

docs: $(DOCS_STAMP)
	rm -rf docs/_autosummary
	$(BIN)/python -m sphinx -W --keep-going -q -b html docs outputs/docs

bench: $(TEST_STAMP)
	$(BIN)/python -m pytest tests/benchmarks -q -s -o python_files='bench_*.py' --benchmark-enable --benchmark-columns=min,mean,rounds $(PYTEST_ARGS)

# The thesis' figures from the runs in the store (make the runs first: see the README).
figures: $(RUN_STAMP)
	$(BIN)/python -m analysis.figures --store $(STORE) --out outputs/figures

# JupyterLab on the notebooks (the notebook extra on top of the runtime install), opened in
# analysis/notebooks; they read the store of ENERGYFLOW_STORE (default outputs/store, from the
# checkout). NOTEBOOK_ARGS passes options to JupyterLab (--no-browser --port=8899 ...).
NOTEBOOK_STAMP := $(VENV)/.installed-notebook

$(NOTEBOOK_STAMP): pyproject.toml $(RUN_STAMP)
	$(BIN)/python -m pip install --quiet -c $(CONSTRAINTS) -e '.[notebook]'
	touch $(NOTEBOOK_STAMP)

notebook: $(NOTEBOOK_STAMP)
	ENERGYFLOW_STORE=$${ENERGYFLOW_STORE:-$(abspath $(STORE))} $(BIN)/python -m jupyterlab --notebook-dir=analysis/notebooks $(NOTEBOOK_ARGS)

# Screenshots of a sweep's and a single run's recording in rerun's web viewer under
# headless Chromium, in outputs/viewer-shots (docs/store.md, "Opening the recording"). Needs Chromium
# (apt-get install chromium, or CHROMIUM=/path/to/chrome): without it, one line and exit 2.
viewer-shots: $(RUN_STAMP)
	$(BIN)/python -m analysis.viewer_shots --out outputs/viewer-shots

# The sdist and the wheel in dist/ (python -m build, in an isolated build environment as
# the PyPA recommends), checked by twine; build and twine come from the dist extra.
DIST_STAMP := $(VENV)/.installed-dist

$(DIST_STAMP): pyproject.toml $(RUN_STAMP)
	$(BIN)/python -m pip install --quiet -c $(CONSTRAINTS) -e '.[dist]'
	touch $(DIST_STAMP)

dist: $(DIST_STAMP)
	rm -rf dist
	$(BIN)/python -m build --outdir dist .
	$(BIN)/python -m twine check --strict dist/*

clean-outputs:
	rm -rf outputs/store outputs/hydra outputs/figures

# After a deliberate upgrade of .venv: pin what is installed now (then remake the golden
# fingerprints, python -m tests.golden.cases tests/golden/fingerprint, in the same commit).
# Every extra is installed first, so that no extra's pins are dropped by the freeze.
constraints: $(TEST_STAMP) $(LINT_STAMP) $(DOCS_STAMP) $(NOTEBOOK_STAMP) $(DIST_STAMP)
	{ sed -n '1,3p' $(CONSTRAINTS); $(BIN)/python -m pip freeze --exclude-editable; } > $(CONSTRAINTS).new
	mv $(CONSTRAINTS).new $(CONSTRAINTS)
