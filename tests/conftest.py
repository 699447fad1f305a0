"""Shared test set-up: one Numba thread (2 shared cores; see DEPENDENCIES.md)."""

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")


def pytest_addoption(parser):
    parser.addoption("--run-slurm", action="store_true", default=False,
                     help="run the tests marked slurm (a real SLURM: `make slurm`, then `make test-slurm`)")


def pytest_configure(config):
    config.addinivalue_line("markers", "slurm: needs a running SLURM (sbatch, slurmctld); only with --run-slurm")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--run-slurm"):
        return
    import pytest

    skip = pytest.mark.skip(reason="needs a real SLURM: `make slurm && make test-slurm` (--run-slurm)")
    for item in items:
        if "slurm" in item.keywords:
            item.add_marker(skip)
