#!/usr/bin/env bash
# Installs every Debian package that the build, the tests and the examples need, then builds into build/.
# Idempotent: apt-get skips what is installed, and CMake rebuilds only what changed.
set -euo pipefail
cd "$(dirname "$0")/.."

packages=(
  build-essential cmake pkg-config
  libeigen3-dev libsuitesparse-dev libmetis-dev libopenblas-dev liblapack-dev libceres-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  libnanoflann-dev libcli11-dev nlohmann-json3-dev
  python3-numpy python3-sklearn python3-matplotlib
  python3-dev pybind11-dev python3-pybind11 python3-pytest doxygen
  python3-venv python3-pip python3-setuptools python3-wheel python3-build
  clang clang-format libclang-rt-14-dev libomp-dev
  libmumps-dev libmumps-ptscotch-dev libopenmpi-dev openmpi-bin
)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  sudo_cmd=""
  [ "$(id -u)" -eq 0 ] || sudo_cmd="sudo"
  export DEBIAN_FRONTEND=noninteractive
  $sudo_cmd apt-get update -qq
  $sudo_cmd apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

jobs="${LEVGP_JOBS:-$(nproc)}"
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release
cmake --build build -j "$jobs"
