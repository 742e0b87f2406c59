#!/usr/bin/env bash
# Installs a configured levgp build into a temporary prefix and uses it the way a user would:
# builds both example projects (examples/fit_predict, examples/policy) against the installed CMake
# package, runs them, checks the pkg-config file, and imports the installed Python module.
#   scripts/test_install.sh [BUILD_DIR]      (default: build)
# Registered as the ctest test install_consumer.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="$(cd "${1:-$root/build}" && pwd)"
jobs="${LEVGP_JOBS:-2}"
work="$(mktemp -d "${TMPDIR:-/tmp}/levgp-install.XXXXXX")"
trap 'rm -rf "$work"' EXIT
prefix="$work/prefix"

echo "== install into $prefix"
cmake --install "$build" --prefix "$prefix" > "$work/install.log"
for f in include/levgp/levgp.h include/levgp/version.h include/levgp/export.h \
         lib/liblevgp.so lib/liblevgp.a lib/pkgconfig/levgp.pc \
         lib/cmake/levgp/levgpConfig.cmake lib/cmake/levgp/levgpConfigVersion.cmake \
         lib/cmake/levgp/levgpTargets.cmake lib/cmake/levgp/levgpStaticTargets.cmake; do
  [ -e "$prefix/$f" ] || { echo "missing after install: $f"; exit 1; }
done
# No private dependency leaks into the installed headers.
if grep -rnE '^\s*#\s*include\s*[<"](cholmod|ceres/|omp\.h|nanoflann|nlohmann)' "$prefix/include/levgp"; then
  echo "installed headers mention a private dependency"; exit 1
fi

build_example() {  # example name, build directory name, extra cmake args...
  local name="$1" dir="$work/$2"; shift 2
  cmake -S "$root/examples/$name" -B "$dir" -DCMAKE_BUILD_TYPE=Release \
        -DCMAKE_PREFIX_PATH="$prefix" "$@" > "$dir.configure.log" || { cat "$dir.configure.log"; exit 1; }
  cmake --build "$dir" -j "$jobs" > "$dir.build.log" || { cat "$dir.build.log"; exit 1; }
}

echo "== examples/fit_predict (shared library)"
build_example fit_predict fit_predict
# The program must run from the prefix's library, not the build tree's.
# ldd's output is captured first: `ldd | grep -q` under pipefail fails when grep stops reading early
# and ldd dies of SIGPIPE, which the MPI build's long list of libraries made likely.
libs="$(ldd "$work/fit_predict/fit_predict")"
grep -q "$prefix/lib/liblevgp.so" <<< "$libs" ||
  { echo "$libs"; echo "fit_predict does not use the installed liblevgp.so"; exit 1; }
# A smooth 2-D field with every tenth reading replaced by an outlier (awk: no other tool needed).
awk 'BEGIN { srand(1); print "x1,x2,y"
  for (i = 0; i < 150; i++) { x = rand(); z = rand(); y = sin(6 * x) * cos(4 * z) + 0.05 * (rand() - 0.5)
    if (i % 10 == 3) y = 3 + rand(); printf "%.17g,%.17g,%.17g\n", x, z, y } }' > "$work/field.csv"
"$work/fit_predict/fit_predict" "$work/field.csv" x1,x2 y

echo "== examples/policy (static library)"
build_example policy policy
"$work/policy/policy"
echo "== examples/policy (shared library)"
build_example policy policy_shared -DLEVGP_EXAMPLE_SHARED=ON
"$work/policy_shared/policy" > /dev/null

echo "== find_package version checks"
mkdir -p "$work/version"
cat > "$work/version/CMakeLists.txt" <<'CMAKE'
cmake_minimum_required(VERSION 3.18)
project(version_check NONE)
find_package(levgp 0.1 REQUIRED)
find_package(levgp 1.0 QUIET)
if(levgp_FOUND)
  message(FATAL_ERROR "levgp 0.x must not satisfy a request for 1.0 (SameMajorVersion)")
endif()
CMAKE
cmake -S "$work/version" -B "$work/version/build" -DCMAKE_PREFIX_PATH="$prefix" > "$work/version.log" ||
  { cat "$work/version.log"; exit 1; }

echo "== pkg-config"
if command -v pkg-config > /dev/null; then
  export PKG_CONFIG_PATH="$prefix/lib/pkgconfig"
  [ "$(pkg-config --modversion levgp)" = "$(sed -n 's/^#define LEVGP_VERSION_STRING "\(.*\)"/\1/p' "$prefix/include/levgp/version.h")" ]
  cat > "$work/pc.cc" <<'CC'
#include <cstdio>
#include "levgp/levgp.h"
int main() { std::printf("%s\n", levgp::Version()); return 0; }
CC
  # shellcheck disable=SC2046
  c++ -std=c++17 "$work/pc.cc" -o "$work/pc" $(pkg-config --cflags --libs levgp) -Wl,-rpath,"$prefix/lib"
  "$work/pc"
fi

echo "== Python module from the prefix"
# The package directory levgp/ (the extension levgp/_levgp*.so and the pure-Python modules); its
# parent goes on PYTHONPATH.
pydir="$(find "$prefix" -path '*-packages/levgp/__init__.py' -printf '%h\n' | head -1)"
pydir="${pydir%/levgp}"
if [ -n "$pydir" ]; then
  (cd "$work" && PYTHONPATH="$pydir" /usr/bin/python3 -c "
import levgp, numpy as np
assert levgp.__file__.startswith('$prefix'), levgp.__file__
x = np.linspace(0, 1, 30)[:, None]; y = np.sin(6 * x[:, 0]); y[3] += 5
gp = levgp.LeveragedGP(levgp.Kernel.se(1.0, 0.02, 0.01))
gp.fit(x, y)
assert gp.leverage[3] < 0.5
from levgp.sklearn import LeveragedGPRegressor
est = LeveragedGPRegressor(kernel='se').fit(x, y)
assert est.outlier_mask_[3] and levgp.sklearn.__file__.startswith('$prefix')
import levgp.plotting
assert levgp.plotting.__file__.startswith('$prefix')
print('python ok:', levgp.__version__, levgp.__file__)
")
  # The installed CLI finds the installed plotting module (no build tree on its path).
  mkdir -p "$work/plot"
  "$prefix/bin/levgp" fit --data "$work/field.csv" --inputs x1,x2 --outputs y --quiet \
      --model "$work/plot/model.json" --plot "$work/plot/field.png"
  [ -s "$work/plot/field.png" ] || { echo "levgp fit --plot wrote no PNG"; exit 1; }
else
  echo "(no Python module in the prefix: built without pybind11)"
fi
echo "install_consumer: all good"
