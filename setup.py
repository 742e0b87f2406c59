"""The Python package's build: setuptools packages what the project's CMake build installs.

CMake stays the one place that knows how levgp is built and what the package holds (its install
component `python`: the extension and python/levgp/*.py). This file only configures that build
for a wheel, builds its one target and installs the component where setuptools collects a wheel.

    CMAKE_ARGS="-DLEVGP_WITH_MPI=OFF"   extra configure arguments
    CMAKE_BUILD_PARALLEL_LEVEL=2        compile jobs (default: every core)
"""
import os
import re
import shlex
import shutil
import subprocess
import sys

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

ROOT = os.path.dirname(os.path.abspath(__file__))


def cmake_project_version():
    """The version in project(levgp VERSION ...), which version.h and levgp::Version() also use."""
    with open(os.path.join(ROOT, "CMakeLists.txt")) as stream:
        match = re.search(r"project\(\s*levgp\s+VERSION\s+([0-9][0-9.]*)", stream.read())
    if not match:
        raise RuntimeError("CMakeLists.txt: no project(levgp VERSION ...)")
    return match.group(1)


class CMakeBuild(build_ext):
    def build_extension(self, ext):
        if self.inplace or getattr(self, "editable_mode", False):
            # An editable install would need the module beside python/levgp/*.py; the build tree
            # already is that layout.
            raise RuntimeError("levgp has no editable install (pip install -e): "
                               "use PYTHONPATH=build/python after scripts/setup.sh")
        # build_temp persists between builds (build-pip/), so a second `pip install .` only
        # recompiles what changed.
        build_dir = os.path.join(os.path.abspath(self.build_temp), "cmake")
        build_lib = os.path.abspath(self.build_lib)
        configure = [
            "cmake", "-S", ROOT, "-B", build_dir,
            "-DCMAKE_BUILD_TYPE=Release",
            "-DLEVGP_BUILD_TESTS=OFF",
            "-DLEVGP_BUILD_BENCHMARKS=OFF",
            "-DLEVGP_BUILD_PYTHON=ON",
            "-DLEVGP_PYTHON_WHEEL=ON",
            "-DPython_EXECUTABLE=" + sys.executable,
            # Relative to the install prefix, which is build_lib below.
            "-DLEVGP_PYTHON_INSTALL_DIR=.",
        ] + shlex.split(os.environ.get("CMAKE_ARGS", ""))
        build = ["cmake", "--build", build_dir, "--target", "levgp_python"]
        if "CMAKE_BUILD_PARALLEL_LEVEL" not in os.environ:
            build += ["--parallel", str(os.cpu_count() or 1)]
        subprocess.run(configure, check=True)
        subprocess.run(build, check=True)
        # Only what CMake installs now goes into the wheel: nothing left from an earlier build.
        shutil.rmtree(os.path.join(build_lib, "levgp"), ignore_errors=True)
        subprocess.run(["cmake", "--install", build_dir, "--component", "python",
                        "--prefix", build_lib], check=True)
        if not os.path.exists(self.get_ext_fullpath(ext.name)):
            raise RuntimeError("CMake installed no " + self.get_ext_fullpath(ext.name))


# egg_info refuses an egg_base that does not exist yet.
os.makedirs("build-pip", exist_ok=True)
setup(
    version=cmake_project_version(),
    # The extension's sources are CMake's business; listing it marks the wheel as binary.
    ext_modules=[Extension("levgp._levgp", sources=[])],
    cmdclass={"build_ext": CMakeBuild},
    packages=[],
    # Out of build/, which is the CMake build directory of scripts/setup.sh.
    options={"build": {"build_base": "build-pip"}, "egg_info": {"egg_base": "build-pip"}},
    zip_safe=False,
)
