#!/usr/bin/env bash
# Golden outputs for refactoring (issue 34): a fixed set of fits whose models, reports and
# predictions must not change when the code's shape does.
#
#   scripts/golden.sh record DIR    run the set with build/ and keep its outputs in DIR
#   scripts/golden.sh check DIR     run it again and compare with DIR (scripts/golden_compare.py)
#
# The set: dense (auto), CHOLMOD (Wendland), full-scale, nearest-neighbour (Vecchia), PLM
# (proximal, l1 and l2), tied groups (binary flip search), the plain GP, MUMPS on 2 MPI ranks
# (when the build has MPI), predictions of each model, and the Python estimator.
set -euo pipefail
mode=${1:-}
golden=${2:-}
if [[ "$mode" != record && "$mode" != check ]] || [[ -z "$golden" ]]; then
  echo "usage: $0 record|check DIR" >&2
  exit 2
fi
root=$(cd "$(dirname "$0")/.." && pwd)
build=${LEVGP_BUILD:-$root/build}
levgp=$build/levgp
export OMP_WAIT_POLICY=passive OMP_NUM_THREADS=2
out=$(mktemp -d)
exec 3>&2 2> "$out/stderr.log"  # the fits' summary lines; shown if a step fails
trap 'status=$?; [[ $status -ne 0 ]] && cat "$out/stderr.log" >&3; rm -rf "$out"; exit $status' EXIT

data=$out/field.csv
"$levgp" experiment --export-example "$data" > /dev/null
# Tied groups: 40 demonstrations of 5 consecutive samples each.
awk -F, 'NR == 1 { print $0 ",demo"; next } { print $0 "," int((NR - 2) / 5) }' "$data" \
  > "$out/tied.csv"
# Where the models predict: a 12 x 12 grid of the unit square.
awk 'BEGIN { print "x1,x2"; for (i = 0; i < 12; ++i) for (j = 0; j < 12; ++j)
       printf "%.6f,%.6f\n", i / 11, j / 11 }' > "$out/grid.csv"

fit() {  # fit NAME [levgp fit options...]
  local name=$1
  shift
  "$levgp" fit --data "$data" --inputs x1,x2 --outputs y --quiet \
    --model "$out/$name.model.json" --report "$out/$name.report.json" "$@"
  "$levgp" predict --model "$out/$name.model.json" --data "$out/grid.csv" \
    --out "$out/$name.predict.csv"
}
fit dense
fit cholmod --solver cholmod
fit full_scale --solver full-scale --inducing 60 --taper-neighbours 20
fit vecchia --solver vecchia
# lambda 1: PLM's default when these were recorded (one default for every method since; the
# plain GP has no penalty, but its report names the lambda).
fit plm_l1 --method proximal --lambda 1
fit plm_l2 --regularizer l2 --lambda 1
fit plain --method none --lambda 1  # no penalty: only the report names lambda
fit given --kernel se --hyper g2=1,l2=0.05,w2=0.01 --leverage-column is_outlier --start given
data=$out/tied.csv fit tied --tie-leverage-by demo
if grep -q "LEVGP_WITH_MPI:BOOL=ON" "$build/CMakeCache.txt" 2>/dev/null; then
  mpirun --allow-run-as-root -np 2 "$levgp" fit --data "$data" --inputs x1,x2 --outputs y \
    --quiet --solver mumps --mumps-min-samples 0 --kernel wendland \
    --model "$out/mumps.model.json" --report "$out/mumps.report.json"
fi
PYTHONPATH=$build/python /usr/bin/python3 - "$data" "$out/python.csv" <<'EOF'
import sys
import numpy as np
from levgp.sklearn import LeveragedGPRegressor
table = np.genfromtxt(sys.argv[1], delimiter=",", names=True)
X = np.column_stack([table["x1"], table["x2"]])
gp = LeveragedGPRegressor().fit(X, table["y"])
mean, std = gp.predict(X, return_std=True)
np.savetxt(sys.argv[2], np.column_stack([mean, std, gp.leverage_]), fmt="%.17g",
           delimiter=",")
EOF

if [[ "$mode" == record ]]; then
  mkdir -p "$golden"
  cp "$out"/*.json "$out"/*.csv "$golden"/
  rm -f "$golden/field.csv" "$golden/tied.csv" "$golden/grid.csv"
  echo "recorded $(ls "$golden" | wc -l) files in $golden"
else
  /usr/bin/python3 "$root/scripts/golden_compare.py" "$golden" "$out" --loose mumps=1e-9 \
    --renamed center_outputs=centre_outputs
fi
