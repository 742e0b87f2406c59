# A consumer of the installed levgp package: configure with
#   cmake -S examples/fit_predict -B build-example -DCMAKE_PREFIX_PATH=<levgp prefix>
cmake_minimum_required(VERSION 3.18)
project(levgp_fit_predict LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(levgp 0.1 REQUIRED)
add_executable(fit_predict fit_predict.cc)
target_link_libraries(fit_predict PRIVATE levgp::levgp)
