find_package(benchmark REQUIRED)
file(GLOB LEVGP_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_benchmark.cc)
# mumps_benchmark.cc has its own main (rank 0 measures, the other ranks serve) and needs MUMPS.
if(NOT LEVGP_HAVE_MUMPS)
  list(FILTER LEVGP_BENCH_SOURCES EXCLUDE REGEX "/mumps_benchmark\\.cc$")
endif()
foreach(source ${LEVGP_BENCH_SOURCES})
  get_filename_component(name ${source} NAME_WE)
  add_executable(${name} ${source})
  # OpenMP as the library has it, so that Eigen code compiled here runs as it does inside levgp.
  target_link_libraries(${name} PRIVATE levgp::levgp benchmark::benchmark OpenMP::OpenMP_CXX)
  # Benchmarks measure what users get: always optimised, whatever the build type.
  target_compile_options(${name} PRIVATE -O3 -DNDEBUG)
endforeach()
