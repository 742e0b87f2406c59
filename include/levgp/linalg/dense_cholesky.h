// The dense reference factorisation (LAPACK's potrf, potrs and potri). Everything sparse is tested
// against it.
#ifndef LEVGP_LINALG_DENSE_CHOLESKY_H_
#define LEVGP_LINALG_DENSE_CHOLESKY_H_

#include <Eigen/Core>

#include "levgp/export.h"
#include "levgp/linalg/factorization.h"

namespace levgp {

/// Dense Cholesky K = L L^T by LAPACK: the reference for every sparse result. LAPACK rather than
/// Eigen's LLT because the full inverse, which every exact dense gradient needs, costs 2/3 n^3
/// flops by potri against 2 n^3 by solving with the identity (measured at n = 800: 18 against
/// 104 ms; n = 5,000: 1.7 against 13 s). The BLAS behind it (OpenBLAS on Debian) uses its own
/// threads: OPENBLAS_NUM_THREADS bounds them.
class LEVGP_EXPORT DenseCholesky : public Factorization {
 public:
  /// Direct dense entry: factorises the full symmetric matrix K (only its lower triangle is read).
  bool FactorizeDense(const Eigen::MatrixXd& K, std::string* error);
  /// Full inverse K^-1 (n x n); for the dense path only.
  Eigen::MatrixXd Inverse() const;
  /// The lower-triangular factor L (its strict upper triangle is zero).
  Eigen::MatrixXd FactorL() const;

  bool AnalysePattern(const SparseMatrix& lower, std::string* error) override;
  bool Factorize(const SparseMatrix& lower, std::string* error) override;
  Eigen::MatrixXd Solve(const Eigen::MatrixXd& rhs) const override;
  double LogDeterminant() const override;
  SparseMatrix SparseInverseSubset() const override;
  /// diag(K^-1) as the squared column norms of L^-1 (trtri, n^3/3 flops, half of Inverse()).
  Eigen::VectorXd InverseDiagonal() const override;
  const FactorizationStats& stats() const override { return stats_; }

 private:
  Eigen::MatrixXd factor_;  // L in the lower triangle; the strict upper triangle is not referenced
  SparseMatrix pattern_;
  FactorizationStats stats_;
};

}  // namespace levgp

#endif  // LEVGP_LINALG_DENSE_CHOLESKY_H_
