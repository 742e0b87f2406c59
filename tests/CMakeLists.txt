find_package(GTest REQUIRED)
include(GoogleTest)

file(GLOB LEVGP_TEST_SOURCES CONFIGURE_DEPENDS */*_test.cc)
add_executable(levgp_tests ${LEVGP_TEST_SOURCES})
target_include_directories(levgp_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/src)
# Tests may reach internals (src/) but link only the public target.
target_link_libraries(levgp_tests PRIVATE levgp::levgp GTest::gtest GTest::gtest_main)
target_compile_options(levgp_tests PRIVATE ${LEVGP_WARNINGS} ${LEVGP_SANITIZER_FLAGS})
target_compile_definitions(levgp_tests PRIVATE
  LEVGP_CLI_PATH="$<TARGET_FILE:levgp_cli>"
  LEVGP_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  LEVGP_PYTHON="/usr/bin/python3")
add_dependencies(levgp_tests levgp_cli)
gtest_discover_tests(levgp_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
