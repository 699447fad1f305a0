#!/usr/bin/env bash
# The relaxation-law study: run the two law sweeps (three random packings per point, and the
# paper's bidisperse file as a separate series), collect them, and write the law, its tables
# and figures to examples/paper/results/ (law.json, law_cases.csv, law_cycles.csv -- the
# per-cycle series, every cycle to 200 then 100 per decade --, the sweeps' results tables,
# fig7_relaxation_law.png, fig2l_viscosity_law.png).
#
#   bash examples/paper/make_law.sh --workers 2                       # this machine (see README: cost)
#   bash examples/paper/make_law.sh --scheduler tls://login1:8786     # a cluster
#
# Re-running is cheap: finished cases are skipped, interrupted ones resumed.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
rheodem="${RHEODEM:-rheodem}"
python="${PYTHON:-python}"
export NUMBA_NUM_THREADS="${NUMBA_NUM_THREADS:-1}"
out="$here/results"
mkdir -p "$out"
status=0
for name in law_os_repulsive law_os_repulsive_paper; do
  "$rheodem" sweep "$here/$name.toml" "$@" || status=1     # a failed case does not stop the study
  "$rheodem" collect "$here/$name" --quiet
  cp "$here/$name/results.csv" "$out/${name}.csv"
done
"$python" "$here/law.py" "$here/law_os_repulsive" "$here/law_os_repulsive_paper" --out "$out" --no-collect
exit $status
