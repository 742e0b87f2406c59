#include "levgp/linalg/low_rank_update.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>

#include "kernels/blas.h"

namespace levgp {
namespace {

Eigen::MatrixXd GatherRows(const Eigen::MatrixXd& m, const std::vector<int>& rows) {
  Eigen::MatrixXd out(static_cast<Eigen::Index>(rows.size()), m.cols());
  for (size_t r = 0; r < rows.size(); ++r) out.row(static_cast<Eigen::Index>(r)) = m.row(rows[r]);
  return out;
}

}  // namespace

LowRankUpdatedCholesky::LowRankUpdatedCholesky(std::unique_ptr<Factorization> sparse_part)
    : sparse_(sparse_part ? std::move(sparse_part) : std::make_unique<CholmodCholesky>()) {}
LowRankUpdatedCholesky::~LowRankUpdatedCholesky() = default;

bool LowRankUpdatedCholesky::AnalysePattern(const SparseMatrix& lower, std::string* error) {
  return sparse_->AnalysePattern(lower, error);
}

bool LowRankUpdatedCholesky::Factorize(const SparseMatrix& lower, std::string* error) {
  pieces_.clear();
  row_major_.clear();
  piece_of_row_.assign(lower.rows(), -1);
  local_row_.assign(lower.rows(), -1);
  blocks_given_ = 0;
  log_det_G_ = 0.0;
  return sparse_->Factorize(lower, error);
}

bool LowRankUpdatedCholesky::SetLowRank(const RowMajorMatrix& U,
                                        const std::vector<Eigen::VectorXd>& weights, bool disjoint,
                                        std::string* error) {
  const int n = static_cast<int>(U.rows());
  const int m = static_cast<int>(U.cols());
  blocks_given_ = static_cast<int>(weights.size());
  block_size_ = m;
  pieces_.clear();
  row_major_.clear();
  piece_of_row_.assign(n, -1);
  local_row_.assign(n, -1);
  log_det_G_ = 0.0;
  std::vector<int> kept;
  for (int b = 0; b < blocks_given_; ++b)
    if ((weights[b].array() != 0.0).any()) kept.push_back(b);
  // Each piece: Z_p = (A^-1 W)(rows_p, blocks_p), G_p = I + W_p^T Z_p, V_p = Z_p L_p^-T.
  auto finish_piece = [&](Piece* piece, Eigen::MatrixXd Z, const Eigen::MatrixXd& W) {
    const Eigen::Index rank = Z.cols();
    Eigen::MatrixXd G = Eigen::MatrixXd::Identity(rank, rank);
    internal::Gemm(true, false, 1.0, W, Z, 1.0, &G);
    G = 0.5 * (G + G.transpose()).eval();
    Eigen::LLT<Eigen::MatrixXd> llt(G);
    if (llt.info() != Eigen::Success) {
      if (error) *error = "the low-rank capacitance matrix I + W^T A^-1 W is not positive definite";
      return false;
    }
    piece->G_factor = llt.matrixL();
    log_det_G_ += 2.0 * piece->G_factor.diagonal().array().log().sum();
    internal::SolveLowerOnTheRight(piece->G_factor, /*transpose=*/true, &Z);
    piece->V = std::move(Z);
    return true;
  };
  if (!kept.empty() && disjoint) {
    // One solve with the sum of the blocks; block b's rows of it are A^-1 W_b there (A couples no
    // two blocks), and W_b vanishes elsewhere.
    Eigen::MatrixXd sum = Eigen::MatrixXd::Zero(n, m);
    for (int b : kept) sum.noalias() += weights[b].asDiagonal() * U;
    const Eigen::MatrixXd solved = sparse_->Solve(sum);
    sum.resize(0, 0);
    for (int b : kept) {
      Piece piece;
      piece.blocks = {b};
      for (int i = 0; i < n; ++i)
        if (weights[b][i] != 0.0) piece.rows.push_back(i);
      Eigen::MatrixXd W(static_cast<Eigen::Index>(piece.rows.size()), m);
      for (size_t r = 0; r < piece.rows.size(); ++r)
        W.row(static_cast<Eigen::Index>(r)) = weights[b][piece.rows[r]] * U.row(piece.rows[r]);
      if (!finish_piece(&piece, GatherRows(solved, piece.rows), W)) return false;
      pieces_.push_back(std::move(piece));
    }
  } else if (!kept.empty()) {
    Piece piece;
    piece.blocks = kept;
    piece.rows.resize(n);
    for (int i = 0; i < n; ++i) piece.rows[i] = i;
    Eigen::MatrixXd W(n, static_cast<Eigen::Index>(kept.size()) * m);
    for (size_t k = 0; k < kept.size(); ++k)
      W.middleCols(static_cast<Eigen::Index>(k) * m, m) = weights[kept[k]].asDiagonal() * U;
    if (!finish_piece(&piece, sparse_->Solve(W), W)) return false;
    pieces_.push_back(std::move(piece));
  }
  for (size_t p = 0; p < pieces_.size(); ++p) {
    for (size_t r = 0; r < pieces_[p].rows.size(); ++r) {
      piece_of_row_[pieces_[p].rows[r]] = static_cast<int>(p);
      local_row_[pieces_[p].rows[r]] = static_cast<int>(r);
    }
    if (!pieces_[p].V.allFinite()) {
      if (error) *error = "the low-rank correction is not finite";
      return false;
    }
  }
  if (!std::isfinite(log_det_G_)) {
    if (error) *error = "the low-rank correction is not finite";
    return false;
  }
  return true;
}

Eigen::MatrixXd LowRankUpdatedCholesky::Solve(const Eigen::MatrixXd& rhs) const {
  Eigen::MatrixXd x = sparse_->Solve(rhs);
  for (const Piece& piece : pieces_) {
    const Eigen::MatrixXd projected = piece.V.transpose() * GatherRows(rhs, piece.rows);
    const Eigen::MatrixXd back = piece.V * projected;
    for (size_t r = 0; r < piece.rows.size(); ++r)
      x.row(piece.rows[r]) -= back.row(static_cast<Eigen::Index>(r));
  }
  return x;
}

Eigen::MatrixXd LowRankUpdatedCholesky::SolveSparsePart(const Eigen::MatrixXd& rhs) const {
  return sparse_->Solve(rhs);
}

double LowRankUpdatedCholesky::LogDeterminant() const {
  return sparse_->LogDeterminant() + log_det_G_;
}

SparseMatrix LowRankUpdatedCholesky::SparseInverseSubset() const {
  SparseMatrix inverse = sparse_->SparseInverseSubset();
  if (pieces_.empty()) return inverse;
  // Rows contiguous for the per-entry dot products.
  std::vector<RowMajorMatrix> V(pieces_.size());
  for (size_t p = 0; p < pieces_.size(); ++p) V[p] = pieces_[p].V;
  const int n = static_cast<int>(inverse.cols());
  const int* outer = inverse.outerIndexPtr();
  const int* inner = inverse.innerIndexPtr();
  double* values = inverse.valuePtr();
#pragma omp parallel for schedule(dynamic, 64)
  for (int j = 0; j < n; ++j) {
    const int pj = piece_of_row_[j];
    if (pj < 0) continue;
    for (int k = outer[j]; k < outer[j + 1]; ++k) {
      const int i = inner[k];
      if (piece_of_row_[i] == pj)
        values[k] -= V[pj].row(local_row_[i]).dot(V[pj].row(local_row_[j]));
    }
  }
  return inverse;
}

void LowRankUpdatedCholesky::SubtractCorrectionDiagonal(Eigen::VectorXd* diagonal) const {
  for (const Piece& piece : pieces_) {
    const Eigen::VectorXd squares = piece.V.rowwise().squaredNorm();
    for (size_t r = 0; r < piece.rows.size(); ++r)
      (*diagonal)[piece.rows[r]] -= squares[static_cast<Eigen::Index>(r)];
  }
}

Eigen::VectorXd LowRankUpdatedCholesky::InverseDiagonal() const {
  Eigen::VectorXd diagonal = sparse_->InverseDiagonal();
  SubtractCorrectionDiagonal(&diagonal);
  return diagonal;
}

Eigen::VectorXd LowRankUpdatedCholesky::ProbeDiagonal(
    const std::vector<int>& colour, int colours, const Eigen::VectorXd& sign, int block,
    const std::function<bool()>& should_stop) const {
  Eigen::VectorXd diagonal = sparse_->ProbeDiagonal(colour, colours, sign, block, should_stop);
  if (diagonal.size() == static_cast<Eigen::Index>(colour.size()))
    SubtractCorrectionDiagonal(&diagonal);
  return diagonal;
}

Eigen::VectorXd LowRankUpdatedCholesky::CorrectionQuadratic(const SparseMatrix& rho) const {
  Eigen::VectorXd quadratic = Eigen::VectorXd::Zero(rho.cols());
  for (size_t p = 0; p < pieces_.size(); ++p) {
    const RowMajorMatrix& V = RowMajorCorrection(p);
    const int piece = static_cast<int>(p);
#pragma omp parallel for schedule(static)
    for (Eigen::Index c = 0; c < rho.cols(); ++c) {
      Eigen::RowVectorXd projected = Eigen::RowVectorXd::Zero(V.cols());
      for (SparseMatrix::InnerIterator it(rho, c); it; ++it)
        if (piece_of_row_[it.row()] == piece) projected += it.value() * V.row(local_row_[it.row()]);
      quadratic[c] += projected.squaredNorm();
    }
  }
  return quadratic;
}

const RowMajorMatrix& LowRankUpdatedCholesky::RowMajorCorrection(size_t piece) const {
  // Kept for the batches of one prediction: rows of V contiguous for the sparse projections.
  std::lock_guard<std::mutex> lock(row_major_mutex_);
  if (row_major_.size() != pieces_.size()) row_major_.assign(pieces_.size(), RowMajorMatrix());
  if (row_major_[piece].rows() != pieces_[piece].V.rows() ||
      row_major_[piece].cols() != pieces_[piece].V.cols())
    row_major_[piece] = pieces_[piece].V;
  return row_major_[piece];
}

const FactorizationStats& LowRankUpdatedCholesky::stats() const { return sparse_->stats(); }

void LowRankUpdatedCholesky::set_should_stop(std::function<bool()> should_stop) {
  sparse_->set_should_stop(should_stop);
  Factorization::set_should_stop(std::move(should_stop));
}

// K^-1 W_p = Z_p G_p^-1 = (V_p L_p^T)(L_p^-T L_p^-1) = V_p L_p^-1 on the piece's rows, zero
// elsewhere: every block of the piece at once.
Eigen::MatrixXd LowRankUpdatedCholesky::PieceInverseTimes(const Piece& piece) const {
  Eigen::MatrixXd all = piece.V;
  internal::SolveLowerOnTheRight(piece.G_factor, /*transpose=*/false, &all);
  return all;
}

// Block `k` of a piece (block_size_ columns of its K^-1 W) scattered to the rows of K.
Eigen::MatrixXd LowRankUpdatedCholesky::ScatterBlock(const Piece& piece, const Eigen::MatrixXd& all,
                                                     size_t k) const {
  Eigen::MatrixXd out =
      Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(piece_of_row_.size()), block_size_);
  const Eigen::Index first = static_cast<Eigen::Index>(k) * block_size_;
  for (size_t r = 0; r < piece.rows.size(); ++r)
    out.row(piece.rows[r]) = all.block(static_cast<Eigen::Index>(r), first, 1, block_size_);
  return out;
}

std::vector<Eigen::MatrixXd> LowRankUpdatedCholesky::InverseTimesBlocks() const {
  std::vector<Eigen::MatrixXd> blocks(blocks_given_);
  for (const Piece& piece : pieces_) {
    const Eigen::MatrixXd all = PieceInverseTimes(piece);
    for (size_t k = 0; k < piece.blocks.size(); ++k)
      blocks[piece.blocks[k]] = ScatterBlock(piece, all, k);
  }
  return blocks;
}

Eigen::MatrixXd LowRankUpdatedCholesky::InverseTimesBlock(int block) const {
  for (const Piece& piece : pieces_) {
    const auto found = std::find(piece.blocks.begin(), piece.blocks.end(), block);
    if (found != piece.blocks.end())
      return ScatterBlock(piece, PieceInverseTimes(piece),
                          static_cast<size_t>(found - piece.blocks.begin()));
  }
  return Eigen::MatrixXd();
}

Eigen::MatrixXd LowRankUpdatedCholesky::BlockQuadratic(int block) const {
  for (const Piece& piece : pieces_) {
    const auto found = std::find(piece.blocks.begin(), piece.blocks.end(), block);
    if (found == piece.blocks.end()) continue;
    const Eigen::Index rank = piece.G_factor.rows();
    Eigen::MatrixXd inverse = Eigen::MatrixXd::Identity(rank, rank);
    internal::SolveLowerOnTheLeft(piece.G_factor, &inverse);  // L^-1
    const Eigen::Index first =
        static_cast<Eigen::Index>(found - piece.blocks.begin()) * block_size_;
    const Eigen::MatrixXd columns = inverse.middleCols(first, block_size_);
    // G^-1 = L^-T L^-1, so its block is columns^T columns.
    Eigen::MatrixXd quadratic = -columns.transpose() * columns;
    quadratic.diagonal().array() += 1.0;
    return quadratic;
  }
  return Eigen::MatrixXd::Zero(block_size_, block_size_);
}

}  // namespace levgp
