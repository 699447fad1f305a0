"""Robust files of a run: atomic writes (:mod:`~rheodem.storage.safeio`), checkpoints
(:mod:`~rheodem.storage.checkpoint`), repair of damaged outputs on resume
(:mod:`~rheodem.storage.integrity`), the run lock (:mod:`~rheodem.storage.runlock`) and stop
signals (:mod:`~rheodem.storage.interrupt`).

Knows nothing of the physics: imports only the standard library, numpy and itself.
"""
