#!/usr/bin/env bash
# Configures the one sanitizer build that scripts/test_sanitize.sh and scripts/fuzz.sh share
# (build-asan/, or DIR): clang with ASan + UBSan (LeakSanitizer is part of ASan on Linux) and the
# libFuzzer targets. The library's objects carry libFuzzer's coverage instrumentation, so the
# fuzzers and the test suite link the same objects and the library is compiled once, not twice.
# -O1: a third of the compile time of -O2 and fast enough under ASan. -g1: line tables only,
# enough for file:line in every sanitizer report, and a third less compile time than -g.
# Without MPI (LEVGP_WITH_MPI=OFF): OpenMPI's own start-up allocations would be reported by
# LeakSanitizer, and this way CI builds and tests the configuration without MPI as well.
#   scripts/configure_sanitize.sh [DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
build="${1:-build-asan}"
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=None -DCMAKE_CXX_COMPILER=clang++ \
  -DCMAKE_CXX_FLAGS="-O1 -g1" -DLEVGP_SANITIZE=ON -DLEVGP_BUILD_FUZZERS=ON \
  -DLEVGP_BUILD_BENCHMARKS=OFF -DLEVGP_BUILD_PYTHON=OFF -DLEVGP_WITH_MPI=OFF > /dev/null
