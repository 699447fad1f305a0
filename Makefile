# rheodem developer entry points. `make demo` and `make test` set up everything they
# need (a virtual environment in .venv with the package installed editable).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# One Numba thread by default: on 2 shared cores threads cost more than they give.
export NUMBA_NUM_THREADS ?= 1

.PHONY: setup demo test test-slurm slurm bench cholmod clean

$(BIN)/rheodem: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	@touch $@

setup: $(BIN)/rheodem

demo: setup
	rm -rf runs/quick
	$(BIN)/rheodem run examples/quick.toml --out runs/quick

test: setup
	$(BIN)/python -m pytest -q

# a single-node SLURM on this Debian machine (root: apt-get install slurm-wlm munge, daemons started)
slurm:
	bash scripts/slurm_up.sh

# the end-to-end sweep on the real SLURM (not part of `make test`): needs `make slurm` first
test-slurm: setup
	$(BIN)/python -m pip install --quiet -e '.[test,cluster]'
	nice -n 10 $(BIN)/python -m pytest -q --run-slurm -s tests/test_slurm_e2e.py

bench: setup
	$(BIN)/python benchmarks/bench_engine.py
	$(BIN)/python benchmarks/bench_overdamped.py

# optional: CHOLMOD for the solver comparison (system package + scikit-sparse 0.4.16)
cholmod: setup
	apt-get install -y libsuitesparse-dev
	$(BIN)/python -m pip install --quiet -e '.[cholmod]'

clean:
	rm -rf runs .pytest_cache
	find src -name '__pycache__' -prune -exec rm -rf {} +
