# The README's first two commands: `make run` and `make test`. Both create .venv with
# the project installed (editable, so conf/ is found beside the package) when missing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export OMP_NUM_THREADS ?= 1

.PHONY: run test bench figures clean-outputs venv

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

run: $(STAMP)
	$(BIN)/python -m pipeline $(ARGS)

test: $(STAMP)
	$(BIN)/python -m pytest -q $(PYTEST_ARGS)

bench: $(STAMP)
	$(BIN)/python -m pytest tests/benchmarks -q -s -o python_files='bench_*.py' --benchmark-enable --benchmark-columns=min,mean,rounds $(PYTEST_ARGS)

# The thesis' figures from the runs in the store (make the runs first: see the README).
figures: $(STAMP)
	$(BIN)/python -m analysis.figures --store outputs/store --out outputs/figures

clean-outputs:
	rm -rf outputs/store outputs/hydra outputs/figures
