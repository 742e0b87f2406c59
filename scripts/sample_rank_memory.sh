#!/usr/bin/env bash
# Samples the resident memory of every rank of a running `levgp fit` under Open MPI every 2 s
# until no such process is left, as lines "seconds rank kB" (docs/scale_out.md's memory plot):
#   scripts/sample_rank_memory.sh OUT.txt &      # started just after mpirun
set -euo pipefail
out="$1"
start=$(date +%s%N)
: > "$out"
sleep 1
while pgrep -f 'levgp fit' > /dev/null; do
  ms=$(( ($(date +%s%N) - start) / 1000000 ))
  for pid in $(pgrep -f 'levgp fit'); do
    rank=$( { tr '\0' '\n' < "/proc/$pid/environ"; } 2>/dev/null | sed -n 's/^OMPI_COMM_WORLD_RANK=//p' || true)
    kb=$(sed -n 's/^VmRSS:[[:space:]]*\([0-9]*\).*/\1/p' "/proc/$pid/status" 2>/dev/null || true)
    # mpirun and /usr/bin/time match the pattern too; only the ranks have VmRSS and a rank.
    if [ -n "$rank" ] && [ -n "$kb" ] && [ "$(cat "/proc/$pid/comm" 2>/dev/null)" = levgp ]; then
      printf "%d.%03d %s %s\n" $((ms / 1000)) $((ms % 1000)) "$rank" "$kb" >> "$out"
    fi
  done
  sleep 2
done
