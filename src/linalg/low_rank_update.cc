#include "levgp/linalg/low_rank_update.h"

#include <cmath>

#include <Eigen/Cholesky>

namespace levgp {

LowRankUpdatedCholesky::LowRankUpdatedCholesky() = default;
LowRankUpdatedCholesky::~LowRankUpdatedCholesky() = default;

bool LowRankUpdatedCholesky::AnalyzePattern(const SparseMatrix& lower, std::string* error) {
  return sparse_.AnalyzePattern(lower, error);
}

bool LowRankUpdatedCholesky::Factorize(const SparseMatrix& lower, std::string* error) {
  V_.resize(lower.rows(), 0);
  G_factor_.resize(0, 0);
  block_of_rank_.clear();
  blocks_given_ = 0;
  log_det_G_ = 0.0;
  return sparse_.Factorize(lower, error);
}

bool LowRankUpdatedCholesky::SetLowRank(const RowMajorMatrix& U,
                                        const std::vector<Eigen::VectorXd>& weights,
                                        bool disjoint, std::string* error) {
  const Eigen::Index n = U.rows();
  const int m = static_cast<int>(U.cols());
  blocks_given_ = static_cast<int>(weights.size());
  block_size_ = m;
  block_of_rank_.clear();
  for (int b = 0; b < blocks_given_; ++b)
    if ((weights[b].array() != 0.0).any()) block_of_rank_.push_back(b);
  const int kept = static_cast<int>(block_of_rank_.size());
  const int rank = kept * m;
  // W and Z = A^-1 W, one block of m columns after the other.
  Eigen::MatrixXd W(n, rank);
  for (int k = 0; k < kept; ++k)
    W.middleCols(k * m, m) = weights[block_of_rank_[k]].asDiagonal() * U;
  Eigen::MatrixXd Z;
  if (disjoint && kept > 1) {
    Eigen::MatrixXd sum = W.leftCols(m);
    for (int k = 1; k < kept; ++k) sum += W.middleCols(k * m, m);
    const Eigen::MatrixXd solved = sparse_.Solve(sum);
    Z = Eigen::MatrixXd::Zero(n, rank);
    for (int k = 0; k < kept; ++k) {
      const Eigen::VectorXd& w = weights[block_of_rank_[k]];
      for (Eigen::Index i = 0; i < n; ++i)
        if (w[i] != 0.0) Z.block(i, k * m, 1, m) = solved.row(i);
    }
  } else {
    Z = sparse_.Solve(W);
  }
  Eigen::MatrixXd G = Eigen::MatrixXd::Identity(rank, rank);
  if (disjoint) {
    // Blocks with disjoint rows: the cross blocks of W^T Z vanish.
    for (int k = 0; k < kept; ++k)
      G.block(k * m, k * m, m, m).noalias() += W.middleCols(k * m, m).transpose() * Z.middleCols(k * m, m);
  } else {
    G.noalias() += W.transpose() * Z;
  }
  W.resize(0, 0);
  G = 0.5 * (G + G.transpose()).eval();
  Eigen::LLT<Eigen::MatrixXd> llt(G);
  if (llt.info() != Eigen::Success) {
    if (error) *error = "the low-rank capacitance matrix I + W^T A^-1 W is not positive definite";
    return false;
  }
  G_factor_ = llt.matrixL();
  log_det_G_ = 2.0 * G_factor_.diagonal().array().log().sum();
  // V = Z L_G^-T, i.e. V L_G^T = Z.
  G_factor_.transpose().triangularView<Eigen::Upper>().solveInPlace<Eigen::OnTheRight>(Z);
  V_ = std::move(Z);
  if (!std::isfinite(log_det_G_) || !V_.allFinite()) {
    if (error) *error = "the low-rank correction is not finite";
    return false;
  }
  return true;
}

Eigen::MatrixXd LowRankUpdatedCholesky::Solve(const Eigen::MatrixXd& rhs) const {
  Eigen::MatrixXd x = sparse_.Solve(rhs);
  if (V_.cols() > 0) x.noalias() -= V_ * (V_.transpose() * rhs);
  return x;
}

Eigen::MatrixXd LowRankUpdatedCholesky::SolveSparsePart(const Eigen::MatrixXd& rhs) const {
  return sparse_.Solve(rhs);
}

double LowRankUpdatedCholesky::LogDeterminant() const {
  return sparse_.LogDeterminant() + log_det_G_;
}

SparseMatrix LowRankUpdatedCholesky::SparseInverseSubset() const {
  SparseMatrix inverse = sparse_.SparseInverseSubset();
  if (V_.cols() == 0) return inverse;
  const RowMajorMatrix V = V_;  // rows contiguous for the per-entry dot products
  const int n = static_cast<int>(inverse.cols());
  const int* outer = inverse.outerIndexPtr();
  const int* inner = inverse.innerIndexPtr();
  double* values = inverse.valuePtr();
#pragma omp parallel for schedule(dynamic, 64)
  for (int j = 0; j < n; ++j)
    for (int k = outer[j]; k < outer[j + 1]; ++k) values[k] -= V.row(inner[k]).dot(V.row(j));
  return inverse;
}

Eigen::VectorXd LowRankUpdatedCholesky::InverseDiagonal() const {
  Eigen::VectorXd diagonal = sparse_.InverseDiagonal();
  if (V_.cols() > 0) diagonal -= V_.rowwise().squaredNorm();
  return diagonal;
}

const FactorizationStats& LowRankUpdatedCholesky::stats() const { return sparse_.stats(); }

std::vector<Eigen::MatrixXd> LowRankUpdatedCholesky::InverseTimesBlocks() const {
  // K^-1 W = Z G^-1 = V L_G^-1.
  std::vector<Eigen::MatrixXd> blocks(blocks_given_);
  if (V_.cols() == 0) return blocks;
  Eigen::MatrixXd all = V_;
  G_factor_.triangularView<Eigen::Lower>().solveInPlace<Eigen::OnTheRight>(all);
  for (size_t k = 0; k < block_of_rank_.size(); ++k)
    blocks[block_of_rank_[k]] = all.middleCols(static_cast<Eigen::Index>(k) * block_size_, block_size_);
  return blocks;
}

}  // namespace levgp
