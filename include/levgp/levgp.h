// The whole public API of levgp in one include. Each header is also usable alone; they mirror the
// layers of the library (kernels, linalg, likelihood, optim, model, io, experiments).
#ifndef LEVGP_LEVGP_H_
#define LEVGP_LEVGP_H_

#include "levgp/experiments/field.h"
#include "levgp/experiments/field_experiment.h"
#include "levgp/experiments/navigation.h"
#include "levgp/export.h"
#include "levgp/io/csv_parts.h"
#include "levgp/io/dataset_io.h"
#include "levgp/io/model_io.h"
#include "levgp/io/rank_data.h"
#include "levgp/kernels/kernel.h"
#include "levgp/kernels/kernel_matrix.h"
#include "levgp/kernels/neighbour_search.h"
#include "levgp/kernels/sparse_matrix.h"
#include "levgp/likelihood/likelihood_options.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/likelihood/memory_estimate.h"
#include "levgp/linalg/cholmod_cholesky.h"
#include "levgp/linalg/dense_cholesky.h"
#include "levgp/linalg/factorization.h"
#include "levgp/linalg/mpi_session.h"
#include "levgp/linalg/mumps_cholesky.h"
#include "levgp/linalg/rank_samples.h"
#include "levgp/linalg/rank_tasks.h"
#include "levgp/linalg/sparse_inverse_subset.h"
#include "levgp/model/learner.h"
#include "levgp/model/leveraged_gp.h"
#include "levgp/optim/binary_leverage_search.h"
#include "levgp/optim/clean_tail.h"
#include "levgp/optim/hyperparameter_fit.h"
#include "levgp/optim/inlier_residuals.h"
#include "levgp/optim/leverage_optimizer.h"
#include "levgp/version.h"

#endif  // LEVGP_LEVGP_H_
