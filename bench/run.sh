#!/usr/bin/env bash
# Reruns every benchmark and keeps the JSON under bench/results/ with the machine named.
# Each robust-fit size runs in its own process, so that its peak memory is its own.
set -euo pipefail
cd "$(dirname "$0")/.."
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release -DLEVGP_BUILD_BENCHMARKS=ON > /dev/null
cmake --build build -j "$(nproc)" --target likelihood_benchmark
export OMP_WAIT_POLICY="${OMP_WAIT_POLICY:-passive}"
host="$(hostname)-$(nproc)cores"
out="bench/results/$host"
mkdir -p "$out"
bench=build/bench/likelihood_benchmark
"$bench" --benchmark_filter='BM_ObjectiveGradient' --benchmark_out="$out/objective_gradient.json" \
  --benchmark_out_format=json
for filter in 'n:10000/method:0/' 'n:100000/method:0/' 'n:10000/method:3/' 'n:100000/method:3/' \
              'n:10000/method:1/' 'n:100000/method:1/' \
              'n:10000/method:2/probes:16/' 'n:10000/method:2/probes:64/' \
              'n:10000/method:2/probes:256/'; do
  name=$(echo "$filter" | tr -c 'a-z0-9' '_')
  "$bench" --benchmark_filter="BM_RobustFit/$filter" --benchmark_out="$out/robust_fit_$name.json" \
    --benchmark_out_format=json
done
lscpu | grep -E 'Model name|^CPU\(s\)' > "$out/machine.txt"
