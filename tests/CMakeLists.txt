find_package(GTest REQUIRED)
include(GoogleTest)

file(GLOB LEVGP_TEST_SOURCES CONFIGURE_DEPENDS */*_test.cc)
# tests/mpi/ has its own main (rank 0 tests, the other ranks serve) and runs under mpirun, below.
list(FILTER LEVGP_TEST_SOURCES EXCLUDE REGEX "/mpi/[^/]*$")
add_executable(levgp_tests ${LEVGP_TEST_SOURCES})
target_include_directories(levgp_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/src)
# Tests may reach internals (src/) but link only the public target.
target_link_libraries(levgp_tests PRIVATE levgp::levgp GTest::gtest GTest::gtest_main)
target_compile_options(levgp_tests PRIVATE ${LEVGP_WARNINGS} ${LEVGP_SANITIZER_FLAGS})
target_compile_definitions(levgp_tests PRIVATE
  LEVGP_CLI_PATH="$<TARGET_FILE:levgp_cli>"
  LEVGP_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  LEVGP_PYTHON="/usr/bin/python3"
  # Whether the build has the levgp Python package that `fit --plot` runs (not the sanitizer's).
  LEVGP_TEST_HAVE_PYTHON_PACKAGE=$<BOOL:${LEVGP_HAVE_PYTHON}>)
add_dependencies(levgp_tests levgp_cli)
gtest_discover_tests(levgp_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)

# ---- the library as users meet it (issue 5) -------------------------------------------------------
# The installed package: scripts/test_install.sh installs this build into a temporary prefix, builds
# and runs examples/fit_predict and examples/policy against it, checks levgp.pc and imports the
# installed Python module.
add_test(NAME install_consumer
  COMMAND ${PROJECT_SOURCE_DIR}/scripts/test_install.sh ${PROJECT_BINARY_DIR})
set_tests_properties(install_consumer PROPERTIES TIMEOUT 900 ENVIRONMENT "LEVGP_JOBS=2")

# The Python module, by Debian's pytest (python3-pytest), against the CLI's results.
if(LEVGP_HAVE_PYTHON)
  # Every fit setting, `levgp fit` flag and levgp.Options property in docs/options.md (issue 34).
  add_test(NAME option_lists
    COMMAND ${Python_EXECUTABLE} ${PROJECT_SOURCE_DIR}/scripts/check_options.py
            ${PROJECT_SOURCE_DIR} $<TARGET_FILE:levgp_cli> ${PROJECT_BINARY_DIR}/python)
  execute_process(COMMAND ${Python_EXECUTABLE} -c "import pytest, numpy"
    RESULT_VARIABLE LEVGP_NO_PYTEST OUTPUT_QUIET ERROR_QUIET)
  if(LEVGP_NO_PYTEST EQUAL 0)
    # PYTHONPATH is the directory that holds the levgp package (python/CMakeLists.txt).
    set(LEVGP_PYTHON_TEST_ENVIRONMENT
      "PYTHONPATH=${PROJECT_BINARY_DIR}/python;LEVGP_CLI=$<TARGET_FILE:levgp_cli>;LEVGP_SOURCE_DIR=${PROJECT_SOURCE_DIR};LEVGP_EXPECTED_VERSION=${PROJECT_VERSION};MPLBACKEND=Agg;OMP_WAIT_POLICY=passive")
    add_test(NAME python_module
      COMMAND ${Python_EXECUTABLE} -m pytest -q -p no:cacheprovider
              ${CMAKE_CURRENT_SOURCE_DIR}/python/test_levgp.py)
    set_tests_properties(python_module PROPERTIES TIMEOUT 600
      ENVIRONMENT "${LEVGP_PYTHON_TEST_ENVIRONMENT}")
    # levgp.sklearn (issue 13): scikit-learn's check_estimator, the estimator in Pipeline,
    # GridSearchCV and cross_val_score, and its predictions against `levgp fit` bit for bit.
    add_test(NAME python_sklearn
      COMMAND ${Python_EXECUTABLE} -m pytest -q -p no:cacheprovider
              ${CMAKE_CURRENT_SOURCE_DIR}/python/test_sklearn.py)
    set_tests_properties(python_sklearn PROPERTIES TIMEOUT 600
      ENVIRONMENT "${LEVGP_PYTHON_TEST_ENVIRONMENT}")
    # levgp.plot_fit: every kind of picture (1-D, 2-D, trajectories, parity) is drawn.
    add_test(NAME python_plotting
      COMMAND ${Python_EXECUTABLE} -m pytest -q -p no:cacheprovider
              ${CMAKE_CURRENT_SOURCE_DIR}/python/test_plotting.py)
    set_tests_properties(python_plotting PROPERTIES TIMEOUT 600
      ENVIRONMENT "${LEVGP_PYTHON_TEST_ENVIRONMENT}")
    # The package as a Python user installs it (issue 35), from a clean copy of the tree (the
    # fixture): `pip install --no-build-isolation .` into a fresh venv, and the wheel of
    # `python3 -m build`. Each runs the package's own CMake build in the copy's build-pip/; the
    # wheel test waits for the pip test (DEPENDS) and so finds the library compiled. Label
    # python_package: `ctest -LE python_package` leaves out their few minutes of compiling.
    set(LEVGP_PACKAGE_TREE ${PROJECT_BINARY_DIR}/python-package/tree)
    add_test(NAME python_package_tree
      COMMAND ${PROJECT_SOURCE_DIR}/scripts/clean_copy.sh ${PROJECT_SOURCE_DIR} ${LEVGP_PACKAGE_TREE})
    set_tests_properties(python_package_tree PROPERTIES
      FIXTURES_SETUP python_package_tree LABELS python_package)
    foreach(name pip_install wheel)
      add_test(NAME python_${name}
        COMMAND ${Python_EXECUTABLE} -m pytest -q -p no:cacheprovider
                ${CMAKE_CURRENT_SOURCE_DIR}/python/test_packaging.py::test_${name})
    endforeach()
    set_tests_properties(python_pip_install python_wheel PROPERTIES
      FIXTURES_REQUIRED python_package_tree LABELS python_package TIMEOUT 1800
      ENVIRONMENT "LEVGP_PACKAGE_TREE=${LEVGP_PACKAGE_TREE};LEVGP_EXPECTED_VERSION=${PROJECT_VERSION};LEVGP_CLI=$<TARGET_FILE:levgp_cli>;CMAKE_BUILD_PARALLEL_LEVEL=2;OMP_WAIT_POLICY=passive")
    set_tests_properties(python_wheel PROPERTIES DEPENDS python_pip_install)
    # A fresh clone has no timings yet: the high cost starts the long build first, beside the rest
    # of the suite, rather than last and alone.
    set_tests_properties(python_pip_install PROPERTIES COST 10000)
  else()
    message(STATUS "levgp: pytest or numpy missing for ${Python_EXECUTABLE}; no python_module test")
  endif()
endif()

# The API documentation builds without a single Doxygen warning.
find_program(LEVGP_DOXYGEN doxygen)
if(LEVGP_DOXYGEN)
  add_test(NAME doxygen
    COMMAND ${CMAKE_COMMAND} -DDOXYGEN=${LEVGP_DOXYGEN} -DSOURCE_DIR=${PROJECT_SOURCE_DIR}
            -DOUTPUT_DIR=${PROJECT_BINARY_DIR}/doxygen -P ${PROJECT_SOURCE_DIR}/cmake/levgpDoxygenCheck.cmake)
  set_tests_properties(doxygen PROPERTIES TIMEOUT 300)
endif()

# Every C++ source as .clang-format makes it (issue 34); setup.sh installs clang-format, so a
# machine without it fails here rather than skipping the check.
add_test(NAME clang_format COMMAND ${PROJECT_SOURCE_DIR}/scripts/check_format.sh)
set_tests_properties(clang_format PROPERTIES TIMEOUT 300)
# levgp/levgp.h includes every public header (docs/api.md says so).
add_test(NAME umbrella_header COMMAND ${PROJECT_SOURCE_DIR}/scripts/check_umbrella.sh)
# No function of the library or the bindings above 150 lines (issue 34).
find_program(LEVGP_SYSTEM_PYTHON NAMES python3)
if(LEVGP_SYSTEM_PYTHON)
  add_test(NAME function_lengths
    COMMAND ${LEVGP_SYSTEM_PYTHON} ${PROJECT_SOURCE_DIR}/scripts/function_lengths.py
            ${PROJECT_SOURCE_DIR}/src ${PROJECT_SOURCE_DIR}/python)
  # No source file of src/, include/ or python/ above 900 lines (issue 34).
  add_test(NAME file_lengths
    COMMAND ${LEVGP_SYSTEM_PYTHON} ${PROJECT_SOURCE_DIR}/scripts/file_lengths.py
            ${PROJECT_SOURCE_DIR}/src ${PROJECT_SOURCE_DIR}/include ${PROJECT_SOURCE_DIR}/python)
endif()

# ---- MUMPS on MPI (issue 14): two ranks on one machine ---------------------------------------------
# As root Open MPI refuses to start without --allow-run-as-root, and a machine with fewer cores than
# ranks needs --oversubscribe. Each rank uses one OpenMP thread, and waiting ranks yield the core.
if(LEVGP_HAVE_MUMPS)
  find_program(LEVGP_MPIEXEC NAMES mpirun mpiexec HINTS ${MPIEXEC_EXECUTABLE})
  if(LEVGP_MPIEXEC)
    set(LEVGP_MPI_ENVIRONMENT
      "OMP_NUM_THREADS=1;OMP_WAIT_POLICY=passive;OMPI_MCA_mpi_yield_when_idle=1;OMPI_MCA_rmaps_base_oversubscribe=1;OMPI_ALLOW_RUN_AS_ROOT=1;OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1")
    add_executable(levgp_mpi_tests mpi/mumps_cholesky_test.cc mpi/rank_data_test.cc
      mpi/vecchia_ranks_test.cc)
    target_include_directories(levgp_mpi_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/src)
    target_link_libraries(levgp_mpi_tests PRIVATE levgp::levgp GTest::gtest)
    target_compile_options(levgp_mpi_tests PRIVATE ${LEVGP_WARNINGS} ${LEVGP_SANITIZER_FLAGS})
    if(levgp_MUMPS_PTSCOTCH)
      target_compile_definitions(levgp_mpi_tests PRIVATE LEVGP_MUMPS_PTSCOTCH=1)
    endif()
    add_test(NAME mpi_mumps_cholesky
      COMMAND ${LEVGP_MPIEXEC} --allow-run-as-root --oversubscribe -np 2 $<TARGET_FILE:levgp_mpi_tests>)
    add_test(NAME mpi_fit_mumps
      COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/mpi/fit_mumps_test.sh ${LEVGP_MPIEXEC} $<TARGET_FILE:levgp_cli>)
    add_test(NAME mpi_fit_vecchia
      COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/mpi/fit_vecchia_test.sh ${LEVGP_MPIEXEC} $<TARGET_FILE:levgp_cli>)
    # Alone: two ranks fill both cores, and the SIGTERM check must see rank 0 stop inside
    # mpirun's grace period of about 2 s, which a concurrent test could stretch.
    set_tests_properties(mpi_mumps_cholesky mpi_fit_mumps mpi_fit_vecchia PROPERTIES
      TIMEOUT 300 RUN_SERIAL TRUE ENVIRONMENT "${LEVGP_MPI_ENVIRONMENT}")
  else()
    message(STATUS "levgp: no mpirun found; the MPI tests are not registered")
  endif()
endif()
