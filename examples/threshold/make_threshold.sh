#!/usr/bin/env bash
# The reversibility-threshold study: the threshold sweeps (Sr_repl 1e-2 and no repulsion,
# gamma0 0.1 .. 3, three random packings), the adhesive long runs, then the analysis
# (threshold.py: tables, gamma_c, phase map, figures into examples/threshold/results/).
#
#   bash examples/threshold/make_threshold.sh --workers 2                 # this machine (README: cost)
#   bash examples/threshold/make_threshold.sh --slurm --walltime 04:00:00 --cores 32 --workers 48
#
# Re-running is cheap: finished cases are skipped, interrupted ones resumed. STUDY="..." runs
# a subset, e.g. the threshold alone:
# STUDY="threshold_repulsive threshold_none" bash examples/threshold/make_threshold.sh --workers 2
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
rheodem="${RHEODEM:-rheodem}"
python="${PYTHON:-python}"
export NUMBA_NUM_THREADS="${NUMBA_NUM_THREADS:-1}"
study="${STUDY:-threshold_repulsive threshold_none threshold_repulsive_long threshold_none_long adhesive_long steady_os_repulsive steady_os_adhesive steady_ss_repulsive steady_ss_adhesive}"
status=0
for name in $study; do
  "$rheodem" sweep "$here/$name.toml" "$@" || status=1     # a failed case does not stop the study
done
"$python" "$here/threshold.py" "$here/threshold_repulsive" "$here/threshold_none" \
  "$here/threshold_repulsive_long" "$here/threshold_none_long" \
  --steady "$here"/steady_os_repulsive "$here"/steady_os_adhesive "$here"/steady_ss_repulsive "$here"/steady_ss_adhesive \
  --adhesive "$here/adhesive_long" --out "$here/results"
exit $status
