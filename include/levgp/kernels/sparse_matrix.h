// The one sparse matrix type of levgp, shared by the kernel and linear-algebra layers.
#ifndef LEVGP_KERNELS_SPARSE_MATRIX_H_
#define LEVGP_KERNELS_SPARSE_MATRIX_H_

#include <Eigen/SparseCore>

namespace levgp {

/// Column-major sparse matrix with int indices; symmetric matrices are stored by their lower
/// triangle, diagonal included (CHOLMOD's stype = -1).
using SparseMatrix = Eigen::SparseMatrix<double, Eigen::ColMajor, int>;

}  // namespace levgp

#endif  // LEVGP_KERNELS_SPARSE_MATRIX_H_
