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

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(Ceres REQUIRED)
find_package(nanoflann REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)

# Debian 12's SuiteSparse 5.12 ships no CMake package: find CHOLMOD by hand.
find_path(CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse REQUIRED)
find_library(CHOLMOD_LIBRARY cholmod REQUIRED)
find_library(SUITESPARSECONFIG_LIBRARY suitesparseconfig REQUIRED)

set(LEVGP_WARNINGS -Wall -Wextra -Wno-unused-parameter)
set(LEVGP_SANITIZER_FLAGS "")
if(LEVGP_SANITIZE)
  set(LEVGP_SANITIZER_FLAGS -fsanitize=address,undefined -fno-omit-frame-pointer)
endif()

file(GLOB LEVGP_SOURCES CONFIGURE_DEPENDS
  src/kernels/*.cc src/linalg/*.cc src/likelihood/*.cc src/optim/*.cc
  src/model/*.cc src/io/*.cc src/experiments/*.cc)
add_library(levgp ${LEVGP_SOURCES})
add_library(levgp::levgp ALIAS levgp)
target_include_directories(levgp
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src ${CHOLMOD_INCLUDE_DIR})
target_link_libraries(levgp
  PUBLIC Eigen3::Eigen
  PRIVATE OpenMP::OpenMP_CXX Ceres::ceres nanoflann::nanoflann nlohmann_json::nlohmann_json
          ${CHOLMOD_LIBRARY} ${SUITESPARSECONFIG_LIBRARY})
target_compile_options(levgp PRIVATE ${LEVGP_WARNINGS} ${LEVGP_SANITIZER_FLAGS})
target_link_options(levgp PUBLIC ${LEVGP_SANITIZER_FLAGS})

file(GLOB LEVGP_CLI_SOURCES CONFIGURE_DEPENDS src/cli/*.cc)
add_executable(levgp_cli ${LEVGP_CLI_SOURCES})
set_target_properties(levgp_cli PROPERTIES OUTPUT_NAME levgp)
target_include_directories(levgp_cli PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(levgp_cli PRIVATE levgp::levgp CLI11::CLI11)
target_compile_options(levgp_cli PRIVATE ${LEVGP_WARNINGS} ${LEVGP_SANITIZER_FLAGS})

if(LEVGP_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(LEVGP_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()
