# The README's first two commands: `make run` and `make test`. Both create .venv with
# the project installed (editable, so conf/ is found beside the package) when missing:
# `make run` only what a run imports, `make test` the test extra on top.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
RUN_STAMP := $(VENV)/.installed-run
TEST_STAMP := $(VENV)/.installed-test
STORE ?= outputs/store
TEST_WORKERS ?= 2
export OMP_NUM_THREADS ?= 1

.PHONY: run test bench figures clean-outputs venv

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

clean-outputs:
	rm -rf outputs/store outputs/hydra outputs/figures
