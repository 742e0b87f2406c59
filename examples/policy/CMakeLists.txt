# A consumer of the installed levgp package (static library: one self-contained binary).
cmake_minimum_required(VERSION 3.18)
project(levgp_policy LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(levgp 0.1 REQUIRED)
add_executable(policy policy.cc)
if(TARGET levgp::levgp_static AND NOT LEVGP_EXAMPLE_SHARED)
  target_link_libraries(policy PRIVATE levgp::levgp_static)
else()
  target_link_libraries(policy PRIVATE levgp::levgp)
endif()
