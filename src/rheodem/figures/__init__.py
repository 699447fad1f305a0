"""Everything that draws (matplotlib, Agg): run figures (:mod:`~rheodem.figures.run`), the run
report (:mod:`~rheodem.figures.report`), the generic sweep figures
(:mod:`~rheodem.figures.sweep`), the paper's figure recipes (:mod:`~rheodem.figures.paper`),
the hydrocluster figure of a sweep (:mod:`~rheodem.figures.clusters`) and the experiment's
figures (:mod:`~rheodem.figures.experiment`).

Figures import the analyses and the sweep tables and never the reverse: what selects, fits
and tabulates lives in :mod:`rheodem.analysis` and :mod:`rheodem.sweep`.
"""
