cmake_minimum_required(VERSION 3.18)
project(levgp VERSION 0.1.0 LANGUAGES CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

option(LEVGP_BUILD_TESTS "Build the GoogleTest suite" ON)
option(LEVGP_BUILD_BENCHMARKS "Build the Google Benchmark programs" ON)
option(LEVGP_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(LEVGP_BUILD_PYTHON "Build the levgp Python module (when pybind11 is found)" ON)
# ON: the Python module links the static library, so that it is one self-contained file, as a wheel
# needs (a wheel holds no symlinks and has no lib/ beside site-packages). setup.py sets it for
# `pip install .`; the default build links the shared library, which tests its exported API.
option(LEVGP_PYTHON_WHEEL "Link the Python module to the static library (for a wheel)" OFF)
option(LEVGP_BUILD_FUZZERS "Build the libFuzzer targets (needs clang)" OFF)
# ON: the MUMPS solver (SolverType::kMumps, `mpirun -np R levgp fit --solver mumps`) is built when
# MPI and MUMPS are found (Debian: libmumps-dev libopenmpi-dev openmpi-bin), and its tests run under
# mpirun; without them the build is exactly the one without this option. OFF: never.
option(LEVGP_WITH_MPI "Build the MUMPS solver when MPI and MUMPS are found" ON)

include(GNUInstallDirs)
include(GenerateExportHeader)
include(CMakePackageConfigHelpers)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(Ceres REQUIRED)
find_package(nanoflann REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)

# Debian 12's SuiteSparse 5.12 ships no CMake package: find CHOLMOD by hand, as the imported target
# levgp_deps::cholmod (the installed package uses the same file for the static library's consumers).
include(cmake/levgpCholmod.cmake)
if(NOT levgp_CHOLMOD_FOUND)
  message(FATAL_ERROR "CHOLMOD or LAPACK not found (Debian: apt-get install libsuitesparse-dev liblapack-dev)")
endif()

set(LEVGP_HAVE_MUMPS OFF)
if(LEVGP_WITH_MPI)
  include(cmake/levgpMumps.cmake)
  if(levgp_MUMPS_FOUND)
    set(LEVGP_HAVE_MUMPS ON)
    message(STATUS "levgp: MUMPS and MPI found; building the mumps solver "
                   "(PT-Scotch build: ${levgp_MUMPS_PTSCOTCH})")
  else()
    message(STATUS "levgp: MPI or MUMPS not found; the mumps solver is not built "
                   "(Debian: apt-get install libmumps-dev libopenmpi-dev openmpi-bin)")
  endif()
endif()

set(LEVGP_WARNINGS -Wall -Wextra -Wno-unused-parameter)
set(LEVGP_SANITIZER_FLAGS "")
if(LEVGP_SANITIZE)
  set(LEVGP_SANITIZER_FLAGS -fsanitize=address,undefined -fno-omit-frame-pointer)
endif()
# With the fuzzers the library's objects carry libFuzzer's coverage instrumentation: the fuzzers
# then see inside the parsers, and the sanitizer test suite links the same objects (one build).
set(LEVGP_LIBRARY_FLAGS ${LEVGP_SANITIZER_FLAGS})
if(LEVGP_BUILD_FUZZERS)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "LEVGP_BUILD_FUZZERS needs clang (cmake -DCMAKE_CXX_COMPILER=clang++)")
  endif()
  list(APPEND LEVGP_LIBRARY_FLAGS -fsanitize=fuzzer-no-link)
endif()

# The library: one set of objects (position independent, symbols hidden unless marked LEVGP_EXPORT)
# linked twice, as the shared liblevgp.so and the static liblevgp.a. On ELF the same objects serve
# both: LEVGP_EXPORT is a visibility attribute, harmless in the archive.
file(GLOB LEVGP_SOURCES CONFIGURE_DEPENDS
  src/version.cc
  src/kernels/*.cc src/linalg/*.cc src/linalg/mpi/*.cc src/linalg/mumps/*.cc
  src/likelihood/*.cc src/likelihood/rank_passes/*.cc src/optim/*.cc
  src/model/*.cc src/model/baselines/*.cc src/io/*.cc src/experiments/*.cc)
# The files that include MUMPS's or MPI's headers: src/linalg/mpi/, src/linalg/mumps/ and
# mumps_cholesky.cc. Without MUMPS, mpi_session.cc and rank_tasks.cc are one-process stubs and the
# passes of src/likelihood/rank_passes/ refuse (each under #ifdef LEVGP_HAVE_MUMPS).
if(NOT LEVGP_HAVE_MUMPS)
  list(FILTER LEVGP_SOURCES EXCLUDE REGEX "/src/linalg/(mpi|mumps)/|/src/linalg/mumps_cholesky\\.cc$")
endif()
set(LEVGP_GENERATED_INCLUDE_DIR ${PROJECT_BINARY_DIR}/include)
configure_file(cmake/version.h.in ${LEVGP_GENERATED_INCLUDE_DIR}/levgp/version.h @ONLY)

add_library(levgp_objects OBJECT ${LEVGP_SOURCES})
set_target_properties(levgp_objects PROPERTIES
  CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON POSITION_INDEPENDENT_CODE ON)
# GenerateExportHeader keys "building the library" on levgp_EXPORTS (set by CMake for a shared
# target named levgp, but these objects belong to an OBJECT library).
target_compile_definitions(levgp_objects PRIVATE levgp_EXPORTS)
target_compile_options(levgp_objects PRIVATE ${LEVGP_WARNINGS} ${LEVGP_LIBRARY_FLAGS})

add_library(levgp SHARED $<TARGET_OBJECTS:levgp_objects>)
add_library(levgp_static STATIC $<TARGET_OBJECTS:levgp_objects>)
generate_export_header(levgp BASE_NAME levgp
  EXPORT_FILE_NAME ${LEVGP_GENERATED_INCLUDE_DIR}/levgp/export.h)
set_target_properties(levgp PROPERTIES
  OUTPUT_NAME levgp EXPORT_NAME levgp VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR})
set_target_properties(levgp_static PROPERTIES OUTPUT_NAME levgp EXPORT_NAME levgp_static)
# Dependencies: Eigen is public (the headers use it); the rest stay private. Header-only private
# dependencies are compile-time only, so they never enter the exported link interface.
foreach(target levgp_objects levgp levgp_static)
  target_include_directories(${target}
    PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
           $<BUILD_INTERFACE:${LEVGP_GENERATED_INCLUDE_DIR}>
           $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>
    PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
  target_link_libraries(${target}
    PUBLIC Eigen3::Eigen
    PRIVATE OpenMP::OpenMP_CXX Ceres::ceres levgp_deps::cholmod levgp_deps::lapack
            $<BUILD_INTERFACE:nanoflann::nanoflann> $<BUILD_INTERFACE:nlohmann_json::nlohmann_json>)
  target_link_options(${target} PUBLIC $<BUILD_INTERFACE:${LEVGP_SANITIZER_FLAGS}>)
  if(LEVGP_HAVE_MUMPS)
    target_link_libraries(${target} PRIVATE levgp_deps::mumps)
    target_compile_definitions(${target} PRIVATE LEVGP_HAVE_MUMPS=1)
  endif()
endforeach()
# Inside this build the CLI, the tests and the benchmarks link the static library: tests may reach
# internals, and API that is new and not yet marked LEVGP_EXPORT links before it is. What users get
# (the shared library's exports) is proven by the Python module and by the installed-package test.
add_library(levgp::levgp ALIAS levgp_static)
add_library(levgp::levgp_shared ALIAS levgp)
add_library(levgp::levgp_static ALIAS levgp_static)

file(GLOB LEVGP_CLI_SOURCES CONFIGURE_DEPENDS src/cli/*.cc)
add_executable(levgp_cli ${LEVGP_CLI_SOURCES})
set_target_properties(levgp_cli PROPERTIES OUTPUT_NAME levgp)
target_include_directories(levgp_cli PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(levgp_cli PRIVATE levgp::levgp CLI11::CLI11)
target_compile_options(levgp_cli PRIVATE ${LEVGP_WARNINGS} ${LEVGP_SANITIZER_FLAGS})

# The Python module (python/): built when pybind11 and Python's headers are found. Debian's
# /usr/bin/python3 is preferred (numpy, matplotlib, pytest come from its packages).
set(LEVGP_HAVE_PYTHON OFF)
if(LEVGP_BUILD_PYTHON)
  if(NOT DEFINED Python_EXECUTABLE AND EXISTS /usr/bin/python3)
    set(Python_EXECUTABLE /usr/bin/python3)
  endif()
  find_package(Python 3 COMPONENTS Interpreter Development.Module)
  set(PYBIND11_FINDPYTHON ON)
  find_package(pybind11 2.6 CONFIG QUIET)
  if(Python_FOUND AND pybind11_FOUND)
    set(LEVGP_HAVE_PYTHON ON)
    # Where `cmake --install` puts the module, relative to the prefix (Python's posix_prefix scheme).
    execute_process(COMMAND ${Python_EXECUTABLE} -c
      "import os, sysconfig; print(os.path.normpath(sysconfig.get_path('platlib', 'posix_prefix', vars={'platbase': '.', 'base': '.'})))"
      OUTPUT_VARIABLE LEVGP_DEFAULT_PYTHON_DIR OUTPUT_STRIP_TRAILING_WHITESPACE)
    set(LEVGP_PYTHON_INSTALL_DIR "${LEVGP_DEFAULT_PYTHON_DIR}" CACHE STRING
        "Install directory of the Python module, relative to the prefix")
    add_subdirectory(python)
  else()
    message(STATUS "levgp: pybind11 or Python headers not found; the Python module is not built")
  endif()
endif()
if(NOT LEVGP_PYTHON_INSTALL_DIR)
  set(LEVGP_PYTHON_INSTALL_DIR "lib/python3/site-packages")
endif()
# levgp fit --plot runs the Python package's plotting module (src/cli/plot.cc): with the
# interpreter found here, the package next to the binary in the build tree (<build>/python) or,
# installed, at this path relative to the binary (relative, so `cmake --install --prefix` works).
file(RELATIVE_PATH LEVGP_CLI_PYTHON_DIR_FROM_BIN
  ${CMAKE_INSTALL_PREFIX}/${CMAKE_INSTALL_BINDIR} ${CMAKE_INSTALL_PREFIX}/${LEVGP_PYTHON_INSTALL_DIR})
if(Python_EXECUTABLE)
  set(LEVGP_CLI_PYTHON ${Python_EXECUTABLE})
else()
  set(LEVGP_CLI_PYTHON python3)
endif()
target_compile_definitions(levgp_cli PRIVATE
  LEVGP_CLI_PYTHON="${LEVGP_CLI_PYTHON}"
  LEVGP_CLI_PYTHON_DIR_FROM_BIN="${LEVGP_CLI_PYTHON_DIR_FROM_BIN}")

if(LEVGP_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(LEVGP_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()

# libFuzzer targets (tests/fuzz/, clang only; scripts/fuzz.sh builds and runs them).
if(LEVGP_BUILD_FUZZERS)
  add_subdirectory(tests/fuzz)
endif()

# Installation: headers, both libraries, the CLI, the CMake package and a pkg-config file.
install(TARGETS levgp EXPORT levgpTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(TARGETS levgp_static EXPORT levgpStaticTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(TARGETS levgp_cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY include/levgp DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} FILES_MATCHING PATTERN "*.h")
install(FILES ${LEVGP_GENERATED_INCLUDE_DIR}/levgp/version.h
              ${LEVGP_GENERATED_INCLUDE_DIR}/levgp/export.h
        DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/levgp)
set(LEVGP_CMAKE_INSTALL_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/levgp)
install(EXPORT levgpTargets NAMESPACE levgp:: DESTINATION ${LEVGP_CMAKE_INSTALL_DIR})
install(EXPORT levgpStaticTargets NAMESPACE levgp:: DESTINATION ${LEVGP_CMAKE_INSTALL_DIR})
configure_package_config_file(cmake/levgpConfig.cmake.in
  ${PROJECT_BINARY_DIR}/levgpConfig.cmake
  INSTALL_DESTINATION ${LEVGP_CMAKE_INSTALL_DIR}
  PATH_VARS LEVGP_PYTHON_INSTALL_DIR)
write_basic_package_version_file(${PROJECT_BINARY_DIR}/levgpConfigVersion.cmake
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMajorVersion)
install(FILES ${PROJECT_BINARY_DIR}/levgpConfig.cmake ${PROJECT_BINARY_DIR}/levgpConfigVersion.cmake
              cmake/levgpCholmod.cmake cmake/levgpMumps.cmake
        DESTINATION ${LEVGP_CMAKE_INSTALL_DIR})
file(RELATIVE_PATH LEVGP_PC_TO_PREFIX /prefix/${CMAKE_INSTALL_LIBDIR}/pkgconfig /prefix)
set(LEVGP_PC_MUMPS_LIBS "")
if(LEVGP_HAVE_MUMPS)
  if(levgp_MUMPS_PTSCOTCH)
    set(LEVGP_PC_MUMPS_LIBS "-ldmumps_ptscotch -lmumps_common_ptscotch -lmpi")
  else()
    set(LEVGP_PC_MUMPS_LIBS "-ldmumps -lmumps_common -lmpi")
  endif()
endif()
configure_file(cmake/levgp.pc.in ${PROJECT_BINARY_DIR}/levgp.pc @ONLY)
install(FILES ${PROJECT_BINARY_DIR}/levgp.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)
