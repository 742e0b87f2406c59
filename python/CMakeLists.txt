# The levgp Python module: one extension, `levgp`, linked against the shared library (so that it
# uses exactly the exported API). Importable from the build tree (PYTHONPATH=<build>/python) and,
# after `cmake --install`, from <prefix>/${LEVGP_PYTHON_INSTALL_DIR}.
pybind11_add_module(levgp_python MODULE levgp_module.cc)
set_target_properties(levgp_python PROPERTIES
  OUTPUT_NAME levgp
  LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(levgp_python PRIVATE levgp)
target_compile_options(levgp_python PRIVATE ${LEVGP_WARNINGS})
target_compile_definitions(levgp_python PRIVATE LEVGP_MODULE_VERSION="${PROJECT_VERSION}")
# Installed, the module finds liblevgp.so relative to itself.
file(RELATIVE_PATH LEVGP_PYTHON_TO_LIB
  ${CMAKE_INSTALL_PREFIX}/${LEVGP_PYTHON_INSTALL_DIR} ${CMAKE_INSTALL_PREFIX}/${CMAKE_INSTALL_LIBDIR})
set_target_properties(levgp_python PROPERTIES INSTALL_RPATH "$ORIGIN/${LEVGP_PYTHON_TO_LIB}")
install(TARGETS levgp_python LIBRARY DESTINATION ${LEVGP_PYTHON_INSTALL_DIR})
