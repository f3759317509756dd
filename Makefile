# The README's first two commands: `make run` and `make test`. Both create .venv with
# the project installed (editable: the checkout's code and conf/ run as they are edited) when missing:
# `make run` only what a run imports, `make test` the test extra on top.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
RUN_STAMP := $(VENV)/.installed-run
TEST_STAMP := $(VENV)/.installed-test
STORE ?= outputs/store
TEST_WORKERS ?= 2
export OMP_NUM_THREADS ?= 1

.PHONY: run test bench figures dist clean-outputs venv

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(RUN_STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .
	touch $(RUN_STAMP)

$(TEST_STAMP): pyproject.toml $(RUN_STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(TEST_STAMP)

venv: $(RUN_STAMP)

run: $(RUN_STAMP)
	$(BIN)/python -m pipeline $(ARGS)

# The suite's modules spread over TEST_WORKERS processes (pytest-xdist), each module whole.
test: $(TEST_STAMP)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile $(PYTEST_ARGS)

bench: $(TEST_STAMP)
	$(BIN)/python -m pytest tests/benchmarks -q -s -o python_files='bench_*.py' --benchmark-enable --benchmark-columns=min,mean,rounds $(PYTEST_ARGS)

# The thesis' figures from the runs in the store (make the runs first: see the README).
figures: $(RUN_STAMP)
	$(BIN)/python -m analysis.figures --store $(STORE) --out outputs/figures

# The sdist and the wheel in dist/ (python -m build, in an isolated build environment as
# the PyPA recommends), checked by twine; build and twine come from the dist extra.
DIST_STAMP := $(VENV)/.installed-dist

$(DIST_STAMP): pyproject.toml $(RUN_STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dist]'
	touch $(DIST_STAMP)

dist: $(DIST_STAMP)
	rm -rf dist
	$(BIN)/python -m build --outdir dist .
	$(BIN)/python -m twine check --strict dist/*

clean-outputs:
	rm -rf outputs/store outputs/hydra outputs/figures
