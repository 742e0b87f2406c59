// The leveraged kernel matrix K(leverage, hyperparameters) of a training set, dense or sparse.
//
// K_ij = M(g_i, g_j) B_ij + w2 [i == j] with B_ij = k_psd(x_i, x_j). B depends on the hyperparameters
// only, so it is computed once per kernel and K is re-assembled cheaply for every new leverage. On the
// sparse path B lives on the lower-triangular pattern of a compact kernel, which is fixed while the
// support (radius and ARD scales) is.
#ifndef LEVGP_KERNELS_KERNEL_MATRIX_H_
#define LEVGP_KERNELS_KERNEL_MATRIX_H_

#include "levgp/export.h"

#include <Eigen/Core>

#include "levgp/kernels/kernel.h"
#include "levgp/kernels/sparse_matrix.h"

namespace levgp {

/// K_ij = M(g_i, g_j) B_ij + w2 [i == j] (Eqs. 1-2 applied to a base kernel): B once per kernel,
/// K re-assembled cheaply per leverage vector, on a dense matrix or a fixed sparse pattern.
class LEVGP_EXPORT KernelMatrix {
 public:
  enum class Storage { kDense, kSparse };

  /// inputs: n x d training inputs (copied). kSparse needs a compact kernel.
  KernelMatrix(const Eigen::MatrixXd& inputs, Storage storage, int threads = 0);

  /// Recomputes B for a new kernel. On the sparse path the neighbour pattern is rebuilt only when the
  /// support changed, and *pattern_changed (optional) says whether the new pattern differs from the
  /// old one (a new symbolic analysis is then needed). Low level: throws std::invalid_argument for a
  /// non-compact kernel on sparse storage, and std::bad_alloc / std::length_error (more non-zeros
  /// than an int index holds) from the pattern; MarginalLikelihood::SetKernel checks and catches.
  void SetKernel(const Kernel& kernel, bool* pattern_changed = nullptr);

  /// Dense K (full symmetric n x n). Dense storage only.
  void AssembleDense(Modulation modulation, const Eigen::VectorXd& leverage,
                     Eigen::MatrixXd* K) const;
  /// Sparse lower-triangular K on the pattern of sparse_base(). Sparse storage only.
  void AssembleSparse(Modulation modulation, const Eigen::VectorXd& leverage,
                      SparseMatrix* K) const;

  Storage storage() const { return storage_; }
  int rows() const { return static_cast<int>(inputs_.rows()); }
  const Eigen::MatrixXd& inputs() const { return inputs_; }
  const Kernel& kernel() const { return kernel_; }
  /// Full symmetric B (dense storage).
  const Eigen::MatrixXd& dense_base() const { return dense_base_; }
  /// Lower-triangular B, diagonal included (sparse storage).
  const SparseMatrix& sparse_base() const { return sparse_base_; }
  /// Stored entries of the lower triangle (diagonal included): n(n+1)/2 when dense.
  long long NonZeros() const;
  int threads() const { return threads_; }

 private:
  Eigen::MatrixXd inputs_;
  Storage storage_;
  int threads_;
  Kernel kernel_ = Kernel::SquaredExponential(1.0, 1.0, 0.0);
  bool has_kernel_ = false;
  Eigen::MatrixXd dense_base_;
  SparseMatrix sparse_base_;
};

}  // namespace levgp

#endif  // LEVGP_KERNELS_KERNEL_MATRIX_H_
