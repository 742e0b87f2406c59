# Finds CHOLMOD (and SuiteSparse_config) and LAPACK, and wraps them in the imported targets
# levgp_deps::cholmod, levgp_deps::lapack and levgp_deps::blas (the dense factorisation calls LAPACK
# directly, the full-scale approximation BLAS). Debian 12's SuiteSparse 5.12 ships no CMake package, so this is done by hand.
# Used by levgp's own build and, installed next to levgpConfig.cmake, by consumers of the static
# library (whose link interface names the target).
if(TARGET levgp_deps::cholmod)
  return()
endif()
find_path(CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse)
find_library(CHOLMOD_LIBRARY cholmod)
find_library(SUITESPARSECONFIG_LIBRARY suitesparseconfig)
find_library(LEVGP_LAPACK_LIBRARY lapack)
find_library(LEVGP_BLAS_LIBRARY blas)
if(CHOLMOD_INCLUDE_DIR AND CHOLMOD_LIBRARY AND SUITESPARSECONFIG_LIBRARY AND LEVGP_LAPACK_LIBRARY
   AND LEVGP_BLAS_LIBRARY)
  # The full-scale approximation calls BLAS (dgemm, dtrsm) directly as well.
  add_library(levgp_deps::blas UNKNOWN IMPORTED)
  set_target_properties(levgp_deps::blas PROPERTIES IMPORTED_LOCATION "${LEVGP_BLAS_LIBRARY}")
  add_library(levgp_deps::lapack UNKNOWN IMPORTED)
  set_target_properties(levgp_deps::lapack PROPERTIES IMPORTED_LOCATION "${LEVGP_LAPACK_LIBRARY}"
    INTERFACE_LINK_LIBRARIES levgp_deps::blas)
  add_library(levgp_deps::suitesparseconfig UNKNOWN IMPORTED)
  set_target_properties(levgp_deps::suitesparseconfig PROPERTIES
    IMPORTED_LOCATION "${SUITESPARSECONFIG_LIBRARY}")
  add_library(levgp_deps::cholmod UNKNOWN IMPORTED)
  set_target_properties(levgp_deps::cholmod PROPERTIES
    IMPORTED_LOCATION "${CHOLMOD_LIBRARY}"
    INTERFACE_INCLUDE_DIRECTORIES "${CHOLMOD_INCLUDE_DIR}"
    INTERFACE_LINK_LIBRARIES levgp_deps::suitesparseconfig)
  set(levgp_CHOLMOD_FOUND TRUE)
else()
  set(levgp_CHOLMOD_FOUND FALSE)
endif()
