# The levgp Python package: the directory levgp/ holds the compiled extension `levgp._levgp`
# (linked against the shared library, so that it uses exactly the exported API) and pure-Python
# modules (levgp/__init__.py re-exports the extension; levgp.sklearn, levgp.plotting).
# Importable from the build tree (PYTHONPATH=<build>/python) and, after `cmake --install`, from
# <prefix>/${LEVGP_PYTHON_INSTALL_DIR}. Both trees have the same layout, so that a test of one
# is a test of the other.
set(LEVGP_PYTHON_PACKAGE_DIR ${CMAKE_CURRENT_BINARY_DIR}/levgp)
pybind11_add_module(levgp_python MODULE
  levgp_module.cc
  bindings/csv.cc
  bindings/experiments.cc
  bindings/field.cc
  bindings/helpers.cc
  bindings/kernel.cc
  bindings/likelihood.cc
  bindings/model.cc
  bindings/navigation.cc
  bindings/options.cc
  bindings/summaries.cc)
set_target_properties(levgp_python PROPERTIES
  OUTPUT_NAME _levgp
  LIBRARY_OUTPUT_DIRECTORY ${LEVGP_PYTHON_PACKAGE_DIR})
target_include_directories(levgp_python PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_options(levgp_python PRIVATE ${LEVGP_WARNINGS})
target_compile_definitions(levgp_python PRIVATE LEVGP_MODULE_VERSION="${PROJECT_VERSION}")
if(LEVGP_PYTHON_WHEEL)
  # Nothing of levgp outside the module file, so no RPATH: the installed module needs only the
  # system's libraries (Ceres, CHOLMOD, OpenMP, ...).
  target_link_libraries(levgp_python PRIVATE levgp_static)
else()
  target_link_libraries(levgp_python PRIVATE levgp)
  # Installed, the module finds liblevgp.so relative to itself.
  file(RELATIVE_PATH LEVGP_PYTHON_TO_LIB
    ${CMAKE_INSTALL_PREFIX}/${LEVGP_PYTHON_INSTALL_DIR}/levgp
    ${CMAKE_INSTALL_PREFIX}/${CMAKE_INSTALL_LIBDIR})
  set_target_properties(levgp_python PROPERTIES INSTALL_RPATH "$ORIGIN/${LEVGP_PYTHON_TO_LIB}")
endif()
# The component `python` is the package alone: setup.py installs it with
# `cmake --install --component python` into the wheel's tree.
install(TARGETS levgp_python LIBRARY DESTINATION ${LEVGP_PYTHON_INSTALL_DIR}/levgp COMPONENT python)

# The pure-Python modules are copied (not linked) into the build tree: configure_file re-runs
# when a source changes, and the build tree then imports exactly what gets installed.
file(GLOB LEVGP_PYTHON_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/levgp/*.py)
foreach(source ${LEVGP_PYTHON_SOURCES})
  get_filename_component(name ${source} NAME)
  configure_file(${source} ${LEVGP_PYTHON_PACKAGE_DIR}/${name} COPYONLY)
endforeach()
install(FILES ${LEVGP_PYTHON_SOURCES} DESTINATION ${LEVGP_PYTHON_INSTALL_DIR}/levgp COMPONENT python)
