// What the file of a pass over the rows (rank_passes.h) uses of linalg's MPI room: the group and
// its collectives, the rows of K on this rank, and the registry of the passes' worker parts.
// Included only in builds with MUMPS (under #ifdef LEVGP_HAVE_MUMPS).
#ifndef LEVGP_SRC_LIKELIHOOD_RANK_PASSES_PASS_CONTEXT_H_
#define LEVGP_SRC_LIKELIHOOD_RANK_PASSES_PASS_CONTEXT_H_

#include <mpi.h>

#include "kernels/parallel.h"
#include "linalg/mpi/exchange.h"
#include "linalg/mpi/group.h"
#include "linalg/mpi/rank_rows.h"
#include "linalg/mpi/row_pass.h"

#endif  // LEVGP_SRC_LIKELIHOOD_RANK_PASSES_PASS_CONTEXT_H_
