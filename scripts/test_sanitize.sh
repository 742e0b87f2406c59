#!/usr/bin/env bash
# Builds the test suite with AddressSanitizer + UndefinedBehaviorSanitizer (clang, LEVGP_SANITIZE=ON;
# LeakSanitizer is part of ASan on Linux) in build-asan/ (scripts/configure_sanitize.sh) and runs
# it. The slowest tests (the
# experiments, the installed-package and Python tests, the sklearn oracle, the long robust-fit
# comparisons, and the whole-fit determinism reruns: 439 of the 911 test-seconds under the
# sanitizers last measured) are left out to keep CI short; they exercise no code that the others do not.
# So are two signal tests on a 4,000-sample dense fit (under ASan it does not reach its third robust
# step in 90 s, and the resume takes 115 s; the same code runs in the release suite) and the
# allocation-failure test (ASan's shadow memory cannot live under the address-space limit it sets).
#   scripts/test_sanitize.sh       environment: LEVGP_JOBS, LEVGP_ASAN_DIR, LEVGP_ASAN_EXCLUDE
set -euo pipefail
cd "$(dirname "$0")/.."
jobs="${LEVGP_JOBS:-$(nproc)}"
build="${LEVGP_ASAN_DIR:-build-asan}"
exclude="${LEVGP_ASAN_EXCLUDE:-install_consumer|python_module|doxygen|Sklearn|FieldExperiment|Navigation|Experiment|Learner|Determinism.SameInput|Determinism.OneAndTwo|FullScaleFitFollowsTheDenseFit|CliStop.SigtermInTheRobustStart|CliStop.FitKilledInItsRobustStart|AllocationFailureBelowTheEstimate}"
scripts/configure_sanitize.sh "$build"
cmake --build "$build" -j "$jobs" --target levgp_tests levgp_cli
export ASAN_OPTIONS="${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1:strict_string_checks=1}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-halt_on_error=1:print_stacktrace=1}"
# Known leak-free-but-reported: none. Suppressions would go in tests/sanitizer/lsan.supp.
export OMP_WAIT_POLICY="${OMP_WAIT_POLICY:-passive}"
ctest --test-dir "$build" --output-on-failure -j "$jobs" --timeout 900 -E "$exclude"
