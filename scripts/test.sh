#!/usr/bin/env bash
# Builds (incrementally) and runs the whole test suite. Run scripts/setup.sh once before, on a new
# machine, to install the packages.
set -euo pipefail
cd "$(dirname "$0")/.."
jobs="${LEVGP_JOBS:-$(nproc)}"
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build build -j "$jobs"
# Passive OpenMP waiting: on a shared or loaded machine spinning threads cost more than they save.
export OMP_WAIT_POLICY="${OMP_WAIT_POLICY:-passive}"
ctest --test-dir build --output-on-failure -j "$jobs" --timeout 900
