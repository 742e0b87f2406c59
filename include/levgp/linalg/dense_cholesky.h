// The dense reference factorisation (Eigen LLT). Everything faster is tested against it.
#ifndef LEVGP_LINALG_DENSE_CHOLESKY_H_
#define LEVGP_LINALG_DENSE_CHOLESKY_H_

#include "levgp/export.h"

#include <Eigen/Cholesky>

#include "levgp/linalg/factorization.h"

namespace levgp {

/// Factorization by Eigen's dense LLT: the reference for every sparse result.
class LEVGP_EXPORT DenseCholesky : public Factorization {
 public:
  /// Direct dense entry: factorises the full symmetric matrix K (only its lower triangle is read).
  bool FactorizeDense(const Eigen::MatrixXd& K, std::string* error);
  /// Full inverse K^-1 (n x n); for the dense path only.
  Eigen::MatrixXd Inverse() const;

  bool AnalyzePattern(const SparseMatrix& lower, std::string* error) override;
  bool Factorize(const SparseMatrix& lower, std::string* error) override;
  Eigen::MatrixXd Solve(const Eigen::MatrixXd& rhs) const override;
  double LogDeterminant() const override;
  SparseMatrix SparseInverseSubset() const override;
  /// diag(K^-1) as the squared column norms of L^-1: one triangular solve (n^3 flops) instead of
  /// the two of Inverse().
  Eigen::VectorXd InverseDiagonal() const override;
  const FactorizationStats& stats() const override { return stats_; }

 private:
  Eigen::LLT<Eigen::MatrixXd> llt_;
  SparseMatrix pattern_;
  FactorizationStats stats_;
};

}  // namespace levgp

#endif  // LEVGP_LINALG_DENSE_CHOLESKY_H_
