#include "levgp/linalg/dense_cholesky.h"

#include <cmath>

extern "C" {
// LAPACK (Fortran interface): Cholesky factor, solve with it, inverse from it, triangular inverse.
void dpotrf_(const char* uplo, const int* n, double* a, const int* lda, int* info);
void dpotrs_(const char* uplo, const int* n, const int* nrhs, const double* a, const int* lda,
             double* b, const int* ldb, int* info);
void dpotri_(const char* uplo, const int* n, double* a, const int* lda, int* info);
void dtrtri_(const char* uplo, const char* diag, const int* n, double* a, const int* lda,
             int* info);
}

namespace levgp {

namespace {
constexpr char kLower = 'L';
}  // namespace

bool DenseCholesky::FactorizeDense(const Eigen::MatrixXd& K, std::string* error) {
  const int n = static_cast<int>(K.rows());
  factor_ = K;
  ++stats_.factorizations;
  stats_.nnz_factor = static_cast<long long>(n) * (n + 1) / 2;
  stats_.flops = std::pow(static_cast<double>(n), 3) / 3.0;
  if (n == 0) return true;
  int info = 0;
  dpotrf_(&kLower, &n, factor_.data(), &n, &info);
  // potrf stops at the first leading minor that is not positive; a NaN in K passes its test,
  // so a non-finite pivot counts as a failure too.
  int column = info > 0 ? info - 1 : n;
  if (info == 0) {
    for (int j = 0; j < n; ++j) {
      if (!(factor_(j, j) > 0.0 && std::isfinite(factor_(j, j)))) {
        column = j;
        break;
      }
    }
  }
  if (info != 0 || column < n) {
    if (error)
      *error = "kernel matrix is not positive definite (column " + std::to_string(column) + ")";
    factor_.resize(0, 0);
    return false;
  }
  return true;
}

Eigen::MatrixXd DenseCholesky::FactorL() const {
  Eigen::MatrixXd L = factor_.triangularView<Eigen::Lower>();
  return L;
}

Eigen::MatrixXd DenseCholesky::Inverse() const {
  const int n = static_cast<int>(factor_.rows());
  Eigen::MatrixXd inverse = factor_;
  if (n == 0) return inverse;
  int info = 0;
  dpotri_(&kLower, &n, inverse.data(), &n, &info);
  inverse.triangularView<Eigen::StrictlyUpper>() = inverse.transpose();
  return inverse;
}

Eigen::VectorXd DenseCholesky::InverseDiagonal() const {
  // K^-1 = L^-T L^-1, so (K^-1)_ii is the squared norm of column i of L^-1.
  const int n = static_cast<int>(factor_.rows());
  Eigen::MatrixXd inverse_factor = factor_;
  if (n == 0) return Eigen::VectorXd();
  int info = 0;
  const char non_unit = 'N';
  dtrtri_(&kLower, &non_unit, &n, inverse_factor.data(), &n, &info);
  Eigen::VectorXd diagonal(n);
  for (int i = 0; i < n; ++i) diagonal[i] = inverse_factor.col(i).tail(n - i).squaredNorm();
  return diagonal;
}

bool DenseCholesky::AnalysePattern(const SparseMatrix& lower, std::string* error) {
  pattern_ = lower;
  ++stats_.analyses;
  return true;
}

bool DenseCholesky::Factorize(const SparseMatrix& lower, std::string* error) {
  if (pattern_.rows() != lower.rows() || pattern_.nonZeros() != lower.nonZeros()) pattern_ = lower;
  const Eigen::MatrixXd full =
      lower.selfadjointView<Eigen::Lower>() * Eigen::MatrixXd::Identity(lower.rows(), lower.cols());
  return FactorizeDense(full, error);
}

Eigen::MatrixXd DenseCholesky::Solve(const Eigen::MatrixXd& rhs) const {
  const int n = static_cast<int>(factor_.rows());
  const int columns = static_cast<int>(rhs.cols());
  Eigen::MatrixXd solution = rhs;
  if (n == 0 || columns == 0) return solution;
  int info = 0;
  dpotrs_(&kLower, &n, &columns, factor_.data(), &n, solution.data(), &n, &info);
  return solution;
}

double DenseCholesky::LogDeterminant() const {
  return 2.0 * factor_.diagonal().array().log().sum();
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
