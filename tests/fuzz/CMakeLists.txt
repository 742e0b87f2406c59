# libFuzzer targets (LEVGP_BUILD_FUZZERS, clang only): the CSV reader, the model loader and the
# --hyper parser. scripts/fuzz.sh builds them in build-fuzz/ and runs each on its seed corpus.
#
# The fuzzers link their own static copy of the layers they reach (not the experiments, which are
# the slowest to compile), built with coverage instrumentation so that the fuzzer sees inside the
# parsers, and with the sanitizers of LEVGP_SANITIZE.
file(GLOB LEVGP_FUZZ_CORE_SOURCES CONFIGURE_DEPENDS
  ${PROJECT_SOURCE_DIR}/src/version.cc
  ${PROJECT_SOURCE_DIR}/src/kernels/*.cc ${PROJECT_SOURCE_DIR}/src/linalg/*.cc
  ${PROJECT_SOURCE_DIR}/src/likelihood/*.cc ${PROJECT_SOURCE_DIR}/src/optim/*.cc
  ${PROJECT_SOURCE_DIR}/src/model/leveraged_gp.cc ${PROJECT_SOURCE_DIR}/src/io/*.cc)
add_library(levgp_fuzz_core STATIC ${LEVGP_FUZZ_CORE_SOURCES})
target_compile_options(levgp_fuzz_core PRIVATE -fsanitize=fuzzer-no-link ${LEVGP_SANITIZER_FLAGS})
target_compile_definitions(levgp_fuzz_core PUBLIC LEVGP_STATIC_DEFINE)
target_include_directories(levgp_fuzz_core
  PUBLIC ${PROJECT_SOURCE_DIR}/include ${LEVGP_GENERATED_INCLUDE_DIR} ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(levgp_fuzz_core
  PUBLIC Eigen3::Eigen OpenMP::OpenMP_CXX Ceres::ceres levgp_deps::cholmod nanoflann::nanoflann
         nlohmann_json::nlohmann_json)

foreach(target csv model hyper)
  add_executable(levgp_fuzz_${target} ${target}_fuzzer.cc)
  target_compile_options(levgp_fuzz_${target} PRIVATE -fsanitize=fuzzer ${LEVGP_SANITIZER_FLAGS})
  target_link_options(levgp_fuzz_${target} PRIVATE -fsanitize=fuzzer ${LEVGP_SANITIZER_FLAGS})
  target_link_libraries(levgp_fuzz_${target} PRIVATE levgp_fuzz_core)
endforeach()
# The --hyper parser lives in the CLI's sources.
target_sources(levgp_fuzz_hyper PRIVATE ${PROJECT_SOURCE_DIR}/src/cli/common.cc)
