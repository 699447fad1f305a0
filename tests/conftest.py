"""Shared test set-up: one Numba thread (2 shared cores; see DEPENDENCIES.md)."""

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
