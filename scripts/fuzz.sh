#!/usr/bin/env bash
# Builds the libFuzzer targets with clang (ASan + UBSan, in the sanitizer build build-asan/ that
# scripts/test_sanitize.sh shares) and runs each for SECONDS
# (default 60) on a scratch copy of its checked-in seed corpus (tests/fuzz/corpus/<target>/), after
# replaying the regression inputs (tests/fuzz/regressions/<target>/). Any crash, leak, sanitizer
# report or timeout fails the script; the reproducer is left in build-asan/artifacts/ (copy it to
# tests/fuzz/regressions/<target>/ once fixed, so it becomes a regression test).
#   scripts/fuzz.sh [SECONDS]      environment: LEVGP_JOBS (build jobs), LEVGP_FUZZ_DIR (build dir)
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-60}"
jobs="${LEVGP_JOBS:-$(nproc)}"
build="${LEVGP_FUZZ_DIR:-build-asan}"
targets=(csv model hyper)

scripts/configure_sanitize.sh "$build"
cmake --build "$build" -j "$jobs" --target "${targets[@]/#/levgp_fuzz_}"

export ASAN_OPTIONS="${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1:symbolize=1}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-halt_on_error=1:print_stacktrace=1}"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
mkdir -p "$build/artifacts"
status=0
for target in "${targets[@]}"; do
  binary="$build/tests/fuzz/levgp_fuzz_$target"
  regressions="tests/fuzz/regressions/$target"
  if [ -d "$regressions" ] && [ -n "$(ls -A "$regressions")" ]; then
    echo "== $target: regression inputs"
    "$binary" -timeout=10 "$regressions"/* || status=1
  fi
  work="$(mktemp -d)"
  echo "== $target: fuzzing for $seconds s"
  if ! "$binary" "$work" "tests/fuzz/corpus/$target" -max_total_time="$seconds" -max_len=4096 \
      -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
      -artifact_prefix="$build/artifacts/$target-" 2> "$build/fuzz-$target.log"; then
    echo "levgp fuzz: $target FAILED (log: $build/fuzz-$target.log, reproducer in $build/artifacts/)"
    tail -40 "$build/fuzz-$target.log"
    status=1
  else
    grep -E "^stat::number_of_executed_units|^stat::new_units_added" "$build/fuzz-$target.log" || true
  fi
  rm -rf "$work"
done
exit $status
