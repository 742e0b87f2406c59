#!/usr/bin/env bash
# `levgp fit --solver vecchia` and `levgp predict` under mpirun: each rank evaluates a share of the
# nearest-neighbour conditionals and predicts a share of the points, and the model and the
# predictions are those of one process (with two OpenMP threads) byte for byte.
#   tests/mpi/fit_vecchia_test.sh MPIRUN LEVGP_CLI
set -euo pipefail
mpirun="$1"
cli="$2"
work="$(mktemp -d "${TMPDIR:-/tmp}/levgp-mpi-vecchia.XXXXXX")"
trap 'rm -rf "$work"' EXIT
# A smooth 2-D field with every tenth reading replaced by an outlier.
awk 'BEGIN { srand(7); print "x1,x2,y"
  for (i = 0; i < 6000; i++) { x = rand(); z = rand(); y = sin(6 * x) * cos(4 * z) + 0.05 * (rand() - 0.5)
    if (i % 10 == 3) y = 3 + rand(); printf "%.17g,%.17g,%.17g\n", x, z, y } }' > "$work/field.csv"
awk 'BEGIN { srand(8); print "x1,x2"
  for (i = 0; i < 3000; i++) printf "%.17g,%.17g\n", rand(), rand() }' > "$work/test.csv"
flags=(--data "$work/field.csv" --inputs x1,x2 --outputs y --solver vecchia --quiet)
OMP_NUM_THREADS=2 "$cli" fit "${flags[@]}" --model "$work/one.json" --report "$work/one_report.json"
"$mpirun" --allow-run-as-root --oversubscribe -np 2 \
  "$cli" fit "${flags[@]}" --model "$work/two.json" --report "$work/two_report.json"
cmp "$work/one.json" "$work/two.json" || { echo "the model of two ranks differs"; exit 1; }
OMP_NUM_THREADS=2 "$cli" predict --model "$work/one.json" --data "$work/test.csv" --out "$work/one.csv"
"$mpirun" --allow-run-as-root --oversubscribe -np 2 \
  "$cli" predict --model "$work/two.json" --data "$work/test.csv" --out "$work/two.csv"
cmp "$work/one.csv" "$work/two.csv" || { echo "the predictions of two ranks differ"; exit 1; }
python3 - "$work/two.json" "$work/two_report.json" <<'PY'
import json, sys
model, report = (json.load(open(p)) for p in sys.argv[1:])
leverage = model["training"]["leverage"]
flagged = [i for i, g in enumerate(leverage) if g < 0.5]
planted = set(range(3, 6000, 10))
hits = len(planted.intersection(flagged))
print(f"two ranks: {len(flagged)} flagged, {hits} of {len(planted)} outliers")
assert report["solver"] == "vecchia", report["solver"]
assert hits >= 0.99 * len(planted) and len(flagged) <= 1.05 * len(planted), (hits, len(flagged))
PY
