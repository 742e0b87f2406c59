#!/usr/bin/env bash
# `levgp fit --solver mumps` on two ranks gives the leverages of the single-process CHOLMOD fit with
# the same seed, and rank 1 writes nothing (no output files, no progress).
#   tests/mpi/fit_mumps_test.sh MPIRUN LEVGP_CLI
set -euo pipefail
mpirun="$1"
cli="$2"
work="$(mktemp -d "${TMPDIR:-/tmp}/levgp-mpi-fit.XXXXXX")"
trap 'rm -rf "$work"' EXIT
# A smooth 2-D field with every tenth reading replaced by an outlier: field SEED N DIGITS.
field() {
  awk -v seed="$1" -v n="$2" -v digits="$3" 'BEGIN { srand(seed); print "x1,x2,y"
    f = "%." digits "g,%." digits "g,%." digits "g\n"
    for (i = 0; i < n; i++) { x = rand(); z = rand(); y = sin(6 * x) * cos(4 * z) + 0.05 * (rand() - 0.5)
      if (i % 10 == 3) y = 3 + rand(); printf f, x, z, y } }'
}
# The pid of rank 0 among mpirun's children (Open MPI puts the rank in each one's environment);
# empty when there is none (the job has ended).
rank0_of() {
  local child
  for child in $(pgrep -P "$1"); do
    if tr '\0' '\n' < "/proc/$child/environ" 2>/dev/null | grep -qx "OMPI_COMM_WORLD_RANK=0"; then
      echo "$child"
    fi
  done
}
field 3 400 17 > "$work/field.csv"
# Fixed hyperparameters: the leverage search alone. (With --fit-hyper the robust start's many small
# factorisations take about 30 s on two ranks at n = 600, all latency; docs/scale_out.md.)
flags=(--data "$work/field.csv" --inputs x1,x2 --outputs y --hyper g2=1,radius=0.15,w2=0.01 --seed 5)
"$cli" fit "${flags[@]}" --solver cholmod --model "$work/cholmod.json" --report "$work/cholmod_report.json" \
  2> "$work/cholmod.err"
mkdir "$work/ranks"
(cd "$work/ranks" && "$mpirun" --allow-run-as-root --oversubscribe -np 2 --output-filename "$work/ranks/out" \
  "$cli" fit "${flags[@]}" --solver mumps --mumps-min-samples 0 --model "$work/mumps.json" \
    --report "$work/mumps_report.json")
# Rank 1 printed nothing and wrote nothing (its working directory stays empty but for mpirun's logs).
for stream in stdout stderr; do
  f="$(find "$work/ranks/out" -path '*rank.1*' -name "$stream" | head -1)"
  if [ -n "$f" ] && [ -s "$f" ]; then echo "rank 1 wrote to $stream:"; cat "$f"; exit 1; fi
done
f="$(find "$work/ranks/out" -path '*rank.0*' -name stderr | head -1)"
[ -n "$f" ] && [ -s "$f" ] || { echo "rank 0 printed no progress"; exit 1; }
if [ -n "$(ls "$work/ranks" | grep -v '^out$')" ]; then echo "stray files:"; ls "$work/ranks"; exit 1; fi
python3 - "$work/cholmod.json" "$work/mumps.json" "$work/mumps_report.json" <<'PY'
import json, sys
a, b, report = (json.load(open(p)) for p in sys.argv[1:])
la, lb = a["training"]["leverage"], b["training"]["leverage"]
assert len(la) == len(lb) == 400, (len(la), len(lb))
worst = max(abs(x - y) for x, y in zip(la, lb))
flagged = sum(1 for x in lb if x < 0.5)
print(f"max |leverage difference| = {worst:.3g}, samples flagged by the mumps fit: {flagged}")
assert worst <= 1e-8, worst
assert flagged > 0
assert '"mumps"' in json.dumps(report), "the report does not name the mumps solver"
# 400 samples, up to the flip search's ball sweeps (max_ball_samples): rank 0 reads the data.
assert report["data_on_ranks"] is False
PY

# Below --mumps-min-samples (default 20,000) --solver mumps factorises with CHOLMOD on rank 0: the
# same leverages, and the report says which solver ran.
"$mpirun" --allow-run-as-root --oversubscribe -np 2 \
  "$cli" fit "${flags[@]}" --solver mumps --model "$work/small.json" --report "$work/small_report.json" \
  --quiet
python3 - "$work/cholmod.json" "$work/small.json" "$work/small_report.json" <<'PY'
import json, sys
a, b, report = (json.load(open(p)) for p in sys.argv[1:])
assert a["training"]["leverage"] == b["training"]["leverage"]
text = json.dumps(report)
assert '"cholmod"' in text and '"mumps"' not in text, "the fallback's report does not say cholmod"
PY

# Without a radius (--kernel auto: the likeliest of SE and the Materns), --solver mumps is the
# full-scale model with its sparse part on the ranks: the leverages and kernel of the
# single-process full-scale fit (CHOLMOD), and the report says which ran. With the default robust
# start (hyperparameters fitted): the flip search is not on the full-scale model.
fs_flags=(--data "$work/field.csv" --inputs x1,x2 --outputs y
  --inducing 40 --taper-neighbours 25 --seed 5 --quiet)
"$cli" fit "${fs_flags[@]}" --solver full-scale --model "$work/fs.json" --report "$work/fs_report.json"
"$mpirun" --allow-run-as-root --oversubscribe -np 2 \
  "$cli" fit "${fs_flags[@]}" --solver mumps --mumps-min-samples 0 --model "$work/fs_mumps.json" \
  --report "$work/fs_mumps_report.json"
python3 - "$work/fs.json" "$work/fs_mumps.json" "$work/fs_mumps_report.json" "$work/fs_report.json" <<'PY'
import json, sys
a, b, report, reference = (json.load(open(p)) for p in sys.argv[1:])
assert report["kernel"] == reference["kernel"], (report["kernel"], reference["kernel"])
la, lb = a["training"]["leverage"], b["training"]["leverage"]
worst = max(abs(x - y) for x, y in zip(la, lb))
flagged = sum(1 for x in lb if x < 0.5)
print(f"full-scale on mumps: max |leverage difference| = {worst:.3g}, flagged {flagged}")
assert len(la) == len(lb) == 400 and worst <= 1e-8 and flagged > 0, (worst, flagged)
assert report["solver"] == "full-scale-mumps", report["solver"]
PY

# SIGTERM to rank 0 during a MUMPS fit's flip search: it stops at its next poll, leaves no model
# and no temporary file, ends the session (so the worker returns too) and exits 130, which mpirun
# passes on. (A SIGTERM to mpirun itself reaches every rank, but mpirun then kills the job after a
# grace period of about 2 s whatever the ranks do, and exits 1: docs/scale_out.md. The workers
# ignore the signal so that rank 0 is never left inside a MUMPS step with its peer gone.)
field 4 30000 9 > "$work/large.csv"
"$mpirun" --allow-run-as-root --oversubscribe -np 2 \
  "$cli" fit --data "$work/large.csv" --inputs x1,x2 --outputs y --hyper g2=1,radius=0.017,w2=0.01 \
  --solver mumps --model "$work/large.json" 2> "$work/large.err" &
pid=$!
for _ in $(seq 1 1200); do grep -q "stage 0 round" "$work/large.err" 2>/dev/null && break; sleep 0.1; done
grep -q "stage 0 round" "$work/large.err" || { echo "the large fit never reached its flip search"; cat "$work/large.err"; exit 1; }
rank0="$(rank0_of "$pid")"
[ -n "$rank0" ] || { echo "rank 0 not found among mpirun's children: $(pgrep -P "$pid" | tr '\n' ' ')"; exit 1; }
start=$(date +%s%N)
kill -TERM "$rank0"
status=0
wait "$pid" || status=$?
echo "SIGTERM to rank 0: mpirun exit $status after $((($(date +%s%N) - start) / 1000000)) ms"
grep -q "interrupted: no model or report written" "$work/large.err" ||
  { echo "rank 0 did not report a clean stop:"; cat "$work/large.err"; exit 1; }
[ "$status" -eq 130 ] || { echo "expected mpirun to pass on rank 0's exit 130"; cat "$work/large.err"; exit 1; }
[ ! -e "$work/large.json" ] || { echo "a cancelled fit left its model"; exit 1; }
if ls "$work" | grep -q '\.tmp'; then echo "temporary files left:"; ls "$work"; exit 1; fi

# A checkpoint written under mpirun resumes under mpirun: rank 0 is killed (SIGKILL, so nothing can
# tidy up and mpirun ends the job) inside the flip search after a checkpoint of a later noise stage;
# the resumed fit ends with the leverages of the uninterrupted one, every one.
field 5 5000 17 > "$work/resume.csv"
rflags=(--data "$work/resume.csv" --inputs x1,x2 --outputs y --hyper g2=1,radius=0.04,w2=0.01
  --solver mumps --mumps-min-samples 0 --quiet)
"$mpirun" --allow-run-as-root --oversubscribe -np 2 \
  "$cli" fit "${rflags[@]}" --model "$work/whole.json" --report "$work/whole_report.json"
grep -q '"data_on_ranks": true' "$work/whole_report.json" ||
  { echo "the 5,000-sample fit did not read on the ranks"; cat "$work/whole_report.json" | head -c 600; exit 1; }
# The same fit in one process (CHOLMOD): the same leverages, every one.
"$cli" fit "${rflags[@]/#mumps/cholmod}" --model "$work/whole_here.json"
python3 - "$work/whole.json" "$work/whole_here.json" <<'PY'
import json, sys
a, b = (json.load(open(p))["training"] for p in sys.argv[1:])
assert a["inputs"] == b["inputs"] and a["outputs"] == b["outputs"], "the data written from the ranks differs"
differ = sum(1 for x, y in zip(a["leverage"], b["leverage"]) if x != y)
print(f"5,000 samples read on the ranks: leverages differing from the one-process fit: {differ}")
assert differ == 0
PY
# The default robust fit (no --hyper: the data-driven start, the robust start's steps on a
# subsample, its flags) reads on the ranks too: the start's statistics, the subsample and the local
# spread come from there, and the fit is the one-process fit's, flag for flag.
dflags=(--data "$work/resume.csv" --inputs x1,x2 --outputs y --kernel wendland --solver mumps
  --mumps-min-samples 0 --seed 2 --quiet)
"$mpirun" --allow-run-as-root --oversubscribe -np 2 \
  "$cli" fit "${dflags[@]}" --model "$work/robust.json" --report "$work/robust_report.json"
"$cli" fit "${dflags[@]/#mumps/cholmod}" --model "$work/robust_here.json" \
  --report "$work/robust_here_report.json"
python3 - "$work/robust.json" "$work/robust_here.json" "$work/robust_report.json" <<'PY'
import json, sys
a, b, report = (json.load(open(p)) for p in sys.argv[1:])
assert report["data_on_ranks"] is True, "the default robust fit did not read on the ranks"
la, lb = a["training"]["leverage"], b["training"]["leverage"]
differ = sum(1 for x, y in zip(la, lb) if x != y)
flagged = sum(1 for x in la if x < 0.5)
ka, kb = a["kernel"]["hyperparameters"], b["kernel"]["hyperparameters"]
worst = max(abs(ka[k] - kb[k]) / abs(kb[k]) for k in ("g2", "radius", "w2"))
print(f"default robust fit on the ranks: {flagged} flagged, {differ} differing, kernel {worst:.2g} relative")
assert len(la) == 5000 and differ == 0 and flagged > 300 and worst < 1e-8, (differ, flagged, worst)
PY
# The memory check runs on the ranks' samples too: each rank's share against the limit.
status=0
"$mpirun" --allow-run-as-root --oversubscribe -np 2 "$cli" fit "${dflags[@]}" --max-memory 1M \
  --model "$work/refused.json" 2> "$work/refused.err" || status=$?
grep -q "refusing a problem of n = 5000 samples: the sparse path needs an estimated .* on each of 2 ranks" \
  "$work/refused.err" || { echo "expected the memory refusal:"; cat "$work/refused.err"; exit 1; }
[ "$status" -ne 0 ] && [ ! -e "$work/refused.json" ] || { echo "a refused fit wrote its model"; exit 1; }
# PLM with the hyperparameters given and stochastic gradients reads on the ranks as well.
pflags=("${rflags[@]}" --method proximal --gradient stochastic --probes 8 --max-iterations 5)
"$mpirun" --allow-run-as-root --oversubscribe -np 2 \
  "$cli" fit "${pflags[@]}" --model "$work/plm.json" --report "$work/plm_report.json"
"$cli" fit "${pflags[@]/#mumps/cholmod}" --model "$work/plm_here.json"
python3 - "$work/plm.json" "$work/plm_here.json" "$work/plm_report.json" <<'PY'
import json, sys
a, b, report = (json.load(open(p)) for p in sys.argv[1:])
assert report["data_on_ranks"] is True, "PLM did not read on the ranks"
la, lb = a["training"]["leverage"], b["training"]["leverage"]
worst = max(abs(x - y) for x, y in zip(la, lb))
moved = max(abs(1 - x) for x in lb)
print(f"PLM on the ranks: max |leverage difference| {worst:.2g}, largest move {moved:.2g}")
assert len(la) == 5000 and worst < 1e-8 and moved > 0.1, (worst, moved)
PY
"$mpirun" --allow-run-as-root --oversubscribe -np 2 \
  "$cli" fit "${rflags[@]}" --model "$work/cut.json" --checkpoint "$work/ck.json" \
  --checkpoint-interval 0 2> "$work/cut.err" &
pid=$!
for _ in $(seq 1 3000); do
  grep -qE '"search_stage": *[2-9]' "$work/ck.json" 2>/dev/null && break
  kill -0 "$pid" 2>/dev/null || break
  sleep 0.02
done
rank0="$(rank0_of "$pid")"
[ -n "$rank0" ] || { echo "the fit ended before a checkpoint of stage 2 was seen"; cat "$work/cut.err"; exit 1; }
kill -KILL "$rank0"
wait "$pid" && { echo "mpirun reported success for a killed rank 0"; exit 1; }
[ ! -e "$work/cut.json" ] || { echo "the killed fit left its model"; exit 1; }
cp "$work/ck.json" "$work/ck_at_kill.json"
"$mpirun" --allow-run-as-root --oversubscribe -np 2 \
  "$cli" fit "${rflags[@]}" --model "$work/resumed.json" --resume "$work/ck.json"
python3 - "$work/whole.json" "$work/resumed.json" "$work/ck_at_kill.json" <<'PY'
import json, sys
whole, resumed, checkpoint = (json.load(open(p)) for p in sys.argv[1:])
a, b = whole["training"]["leverage"], resumed["training"]["leverage"]
stage = checkpoint["search_stage"]
differ = sum(1 for x, y in zip(a, b) if x != y)
print(f"killed after a checkpoint of stage {stage}; resumed leverages differing: {differ} of {len(a)}")
assert len(a) == len(b) == 5000
assert stage >= 2
assert sum(1 for x in a if x < 0.5) > 0
assert differ == 0
assert whole["kernel"] == resumed["kernel"], (whole["kernel"], resumed["kernel"])
PY
# `levgp evaluate --solver mumps --gradient stochastic`: each rank reads its part of the file (no
# process holds the data) and the evaluation equals the single-process CHOLMOD one with the same
# probes; a bad field in the last rank's part is reported at its line, as a single process does.
eflags=(evaluate --data "$work/resume.csv" --inputs x1,x2 --outputs y --kernel wendland
  --hyper g2=1,radius=0.04,w2=0.01 --gradient stochastic --probes 8 --leverage-column x2
  --mumps-min-samples 0)
"$cli" "${eflags[@]}" --solver cholmod --report "$work/eval_cholmod.json"
"$mpirun" --allow-run-as-root --oversubscribe -np 2 "$cli" "${eflags[@]}" --solver mumps \
  --report "$work/eval_mumps.json"
python3 - "$work/eval_cholmod.json" "$work/eval_mumps.json" <<'PY'
import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:])
assert b["solver"] == "mumps", b["solver"]
rel = abs(a["log_marginal_likelihood"] - b["log_marginal_likelihood"]) / abs(a["log_marginal_likelihood"])
ga, gb = a["gradient"]["leverage"], b["gradient"]["leverage"]
scale = max(abs(x) for x in ga)
worst = max(abs(x - y) for x, y in zip(ga, gb)) / scale
hyper = max(abs(a["gradient"]["log_hyper"][k] - b["gradient"]["log_hyper"][k]) /
            abs(a["gradient"]["log_hyper"][k]) for k in a["gradient"]["log_hyper"])
print(f"evaluate on the ranks: LML {rel:.2g}, leverage gradient {worst:.2g}, hyper {hyper:.2g} relative")
assert len(gb) == 5000 and rel < 1e-10 and worst < 1e-10 and hyper < 1e-10
assert b["data_on_ranks"] is True and a["data_on_ranks"] is False
PY
{ head -4000 "$work/resume.csv"; echo "0.5,zz,1"; tail -1000 "$work/resume.csv"; } > "$work/bad.csv"
status=0
"$mpirun" --allow-run-as-root --oversubscribe -np 2 "$cli" "${eflags[@]/$work\/resume.csv/$work/bad.csv}" \
  --solver mumps --report "$work/eval_bad.json" 2> "$work/eval_bad.err" || status=$?
grep -q "bad.csv:4001:2: not a number: 'zz' in column 'x2'" "$work/eval_bad.err" ||
  { echo "expected the bad field's place:"; cat "$work/eval_bad.err"; exit 1; }
[ "$status" -ne 0 ] && [ ! -e "$work/eval_bad.json" ] || { echo "a refused file gave a report"; exit 1; }
echo "ok"
