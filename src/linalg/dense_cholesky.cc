#include "levgp/linalg/dense_cholesky.h"

#include <cmath>

namespace levgp {

bool DenseCholesky::FactorizeDense(const Eigen::MatrixXd& K, std::string* error) {
  llt_.compute(K);
  ++stats_.factorizations;
  stats_.nnz_factor = static_cast<long long>(K.rows()) * (K.rows() + 1) / 2;
  stats_.flops = std::pow(static_cast<double>(K.rows()), 3) / 3.0;
  if (llt_.info() != Eigen::Success) {
    if (error) {
      // Eigen does not say where it stopped; find the first non-positive pivot ourselves.
      const Eigen::MatrixXd& L = llt_.matrixLLT();
      int column = 0;
      while (column < L.rows() && L(column, column) > 0.0 && std::isfinite(L(column, column)))
        ++column;
      *error = "kernel matrix is not positive definite (column " + std::to_string(column) + ")";
    }
    return false;
  }
  return true;
}

Eigen::MatrixXd DenseCholesky::Inverse() const {
  return llt_.solve(Eigen::MatrixXd::Identity(llt_.rows(), llt_.cols()));
}

Eigen::VectorXd DenseCholesky::InverseDiagonal() const {
  // K^-1 = L^-T L^-1, so (K^-1)_ii is the squared norm of column i of L^-1.
  const Eigen::MatrixXd inverse_factor = llt_.matrixL().solve(
      Eigen::MatrixXd::Identity(llt_.rows(), llt_.cols()));
  return inverse_factor.colwise().squaredNorm().transpose();
}

bool DenseCholesky::AnalyzePattern(const SparseMatrix& lower, std::string* error) {
  pattern_ = lower;
  ++stats_.analyses;
  return true;
}

bool DenseCholesky::Factorize(const SparseMatrix& lower, std::string* error) {
  if (pattern_.rows() != lower.rows() || pattern_.nonZeros() != lower.nonZeros()) pattern_ = lower;
  const Eigen::MatrixXd full = lower.selfadjointView<Eigen::Lower>() *
                               Eigen::MatrixXd::Identity(lower.rows(), lower.cols());
  return FactorizeDense(full, error);
}

Eigen::MatrixXd DenseCholesky::Solve(const Eigen::MatrixXd& rhs) const { return llt_.solve(rhs); }

double DenseCholesky::LogDeterminant() const {
  return 2.0 * llt_.matrixLLT().diagonal().array().log().sum();
}

SparseMatrix DenseCholesky::SparseInverseSubset() const {
  const Eigen::MatrixXd inverse = Inverse();
  SparseMatrix subset = pattern_;
  for (int j = 0; j < subset.outerSize(); ++j) {
    for (SparseMatrix::InnerIterator it(subset, j); it; ++it) it.valueRef() = inverse(it.row(), j);
  }
  return subset;
}

}  // namespace levgp
