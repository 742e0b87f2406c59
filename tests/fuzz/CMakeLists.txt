# libFuzzer targets (LEVGP_BUILD_FUZZERS, clang only): the CSV reader, the model loader and the
# --hyper parser. scripts/fuzz.sh builds them in the sanitizer build (build-asan/) and runs each on
# its seed corpus. They link the static library, whose objects carry the coverage instrumentation
# and the sanitizers when LEVGP_BUILD_FUZZERS is on (CMakeLists.txt).
foreach(target csv model hyper)
  add_executable(levgp_fuzz_${target} ${target}_fuzzer.cc)
  target_compile_options(levgp_fuzz_${target} PRIVATE -fsanitize=fuzzer ${LEVGP_SANITIZER_FLAGS})
  target_link_options(levgp_fuzz_${target} PRIVATE -fsanitize=fuzzer ${LEVGP_SANITIZER_FLAGS})
  target_include_directories(levgp_fuzz_${target} PRIVATE ${PROJECT_SOURCE_DIR}/src)
  target_link_libraries(levgp_fuzz_${target} PRIVATE levgp::levgp)
endforeach()
# The --hyper parser lives in the CLI's sources.
target_sources(levgp_fuzz_hyper PRIVATE ${PROJECT_SOURCE_DIR}/src/cli/common.cc)
target_link_libraries(levgp_fuzz_hyper PRIVATE CLI11::CLI11 nlohmann_json::nlohmann_json)
