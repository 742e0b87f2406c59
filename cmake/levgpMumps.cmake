# Finds MPI and the double-precision MUMPS, and wraps them in the imported target levgp_deps::mumps.
# Debian's libmumps-dev 5.5 ships neither a CMake package nor a pkg-config file, so this is done by
# hand. Used by levgp's own build and, installed next to levgpConfig.cmake, by consumers of the
# static library of an MPI build (whose link interface names the target).
if(TARGET levgp_deps::mumps)
  set(levgp_MUMPS_FOUND TRUE)
  return()
endif()
set(levgp_MUMPS_FOUND FALSE)
find_package(MPI QUIET COMPONENTS CXX)
if(NOT MPI_CXX_FOUND)
  return()
endif()
# Never the MPI stub of the sequential MUMPS build (/usr/include/mumps_seq/mpi.h): only the
# directory that holds dmumps_c.h is added, and the real mpi.h comes from MPI::MPI_CXX (whose C API
# is all levgp uses; the CXX component because levgp's projects enable no C).
# The PT-Scotch build of the same MUMPS (Debian: libmumps-ptscotch-dev, next to libmumps-dev) is
# preferred: its analysis can order the graph in parallel (ICNTL(28) = 2), so that no rank gathers
# the whole pattern of K; the plain build orders with METIS on rank 0.
find_path(DMUMPS_INCLUDE_DIR dmumps_c.h)
find_library(DMUMPS_PTSCOTCH_LIBRARY dmumps_ptscotch)
find_library(MUMPS_COMMON_PTSCOTCH_LIBRARY mumps_common_ptscotch)
if(DMUMPS_PTSCOTCH_LIBRARY AND MUMPS_COMMON_PTSCOTCH_LIBRARY)
  set(DMUMPS_LIBRARY "${DMUMPS_PTSCOTCH_LIBRARY}")
  set(MUMPS_COMMON_LIBRARY "${MUMPS_COMMON_PTSCOTCH_LIBRARY}")
  set(levgp_MUMPS_PTSCOTCH TRUE)
else()
  find_library(DMUMPS_LIBRARY dmumps)
  find_library(MUMPS_COMMON_LIBRARY mumps_common)
  set(levgp_MUMPS_PTSCOTCH FALSE)
endif()
if(DMUMPS_INCLUDE_DIR AND DMUMPS_LIBRARY AND MUMPS_COMMON_LIBRARY)
  add_library(levgp_deps::mumps UNKNOWN IMPORTED)
  set_target_properties(levgp_deps::mumps PROPERTIES
    IMPORTED_LOCATION "${DMUMPS_LIBRARY}"
    INTERFACE_INCLUDE_DIRECTORIES "${DMUMPS_INCLUDE_DIR}"
    INTERFACE_LINK_LIBRARIES "${MUMPS_COMMON_LIBRARY};MPI::MPI_CXX")
  set(levgp_MUMPS_FOUND TRUE)
endif()
