#!/usr/bin/env bash
# Run the paper's study (quick or full), collect it, and write the tables and figures
# to examples/paper/results/ (quick) or examples/paper/results_full/ (full).
#
#   bash examples/paper/make_results.sh              # quick variant, local cluster on all cores
#   bash examples/paper/make_results.sh quick --workers 2
#   bash examples/paper/make_results.sh full --scheduler tcp://login1:8786 --workers 32
#
# Re-running is cheap: finished cases are skipped, interrupted ones resumed.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
variant="${1:-quick}"
shift || true
case "$variant" in
  quick) out="$here/results" ;;
  full) out="$here/results_full" ;;
  *) echo "usage: $0 [quick|full] [rheodem sweep options]" >&2; exit 2 ;;
esac
rheodem="${RHEODEM:-rheodem}"
export NUMBA_NUM_THREADS="${NUMBA_NUM_THREADS:-1}"
mkdir -p "$out"
status=0
for name in ss_repulsive ss_adhesive os_repulsive os_adhesive; do
  sweep="$here/${variant}_${name}.toml"
  "$rheodem" sweep "$sweep" "$@" || status=1        # a failed case does not stop the study
  "$rheodem" collect "$here/${variant}_${name}" --quiet
  cp "$here/${variant}_${name}/results.csv" "$out/${variant}_${name}.csv"
  if [ -f "$here/${variant}_${name}/cycles.csv" ]; then   # per-cycle eta', eta'' (OS)
    cp "$here/${variant}_${name}/cycles.csv" "$out/${variant}_${name}_cycles.csv"
  fi
done
dirs=()
for name in ss_repulsive ss_adhesive os_repulsive os_adhesive; do dirs+=("$here/${variant}_${name}"); done
"$rheodem" figure viscosity "${dirs[@]}" --out "$out/fig2_viscosity.png"
"$rheodem" figure budget "${dirs[@]}" --out "$out/fig3_budget.png"
"$rheodem" figure gaps "${dirs[@]}" --out "$out/fig4_gaps.png"
"$rheodem" figure median-gap "${dirs[@]}" --out "$out/fig5_median_gap.png"
"$rheodem" figure clusters "$here/${variant}_os_adhesive" --gap-threshold 0.01 --out "$out/fig4c_clusters.png"  # hydroclusters (h < 0.01 a)
"$rheodem" figure viscosity-n "${dirs[@]}" --out "$out/fig2n_viscosity_at_n.png"   # Fig. 2 at fixed n and at steady state
"$rheodem" figure slope-n "${dirs[@]}" --out "$out/fig2s_slope_vs_n.png"          # fitted slope against n
os_dirs=("$here/${variant}_os_repulsive" "$here/${variant}_os_adhesive")
"$rheodem" figure transient "${os_dirs[@]}" --out "$out/fig6_transient.png"         # eta*(n) and its collapse
echo "tables and figures in $out"
exit $status
