// K = A + W W^T: a sparse A factorised by CHOLMOD (or MUMPS) and a dense low-rank W, by the
// Woodbury identity and the determinant lemma. This is the linear algebra of the full-scale
// approximation (kernel_matrix.h), where W = [diag(w_1) U, diag(w_2) U] for the two halves of the
// smooth leverage modulation.
//
// With Z = A^-1 W and G = I + W^T Z = L_G L_G^T:
//   K^-1 = A^-1 - V V^T,  V = Z L_G^-T;      log det K = log det A + log det G.
// Only V is kept, so a solve costs one CHOLMOD solve plus two thin products. When the blocks have
// disjoint rows and A couples none of them (binary leverages), G is block diagonal and V splits
// into one piece per block on that block's rows: n x m in all instead of n x 2m, and a quarter of
// the n m^2 work.
#ifndef LEVGP_LINALG_LOW_RANK_UPDATE_H_
#define LEVGP_LINALG_LOW_RANK_UPDATE_H_

#include <Eigen/Core>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "levgp/export.h"
#include "levgp/kernels/kernel_matrix.h"
#include "levgp/linalg/cholmod_cholesky.h"
#include "levgp/linalg/factorization.h"

namespace levgp {

/// Factorization of A + W W^T with W = [diag(weights[0]) U, diag(weights[1]) U, ...].
class LEVGP_EXPORT LowRankUpdatedCholesky : public Factorization {
 public:
  /// sparse_part factorises A: CHOLMOD when empty; a MumpsCholesky puts A's factorisation and
  /// solves on the MPI ranks, while W, V and their thin products stay in this process.
  explicit LowRankUpdatedCholesky(std::unique_ptr<Factorization> sparse_part = nullptr);
  ~LowRankUpdatedCholesky() override;

  /// The sparse part A: analysed once per pattern, factorised per leverage (the low-rank part is
  /// then unset until SetLowRank).
  bool AnalysePattern(const SparseMatrix& lower, std::string* error) override;
  bool Factorize(const SparseMatrix& lower, std::string* error) override;

  /// Sets W from U (n x m) and one weight vector per block; blocks whose weights are all zero are
  /// dropped. disjoint: every row has a non-zero weight in at most one block and A couples no two
  /// rows of different blocks (the smooth modulation at binary leverages), so one solve with the
  /// sum of the blocks gives all of Z. Returns false when G is not positive definite.
  bool SetLowRank(const RowMajorMatrix& U, const std::vector<Eigen::VectorXd>& weights,
                  bool disjoint, std::string* error);

  /// K^-1 rhs.
  Eigen::MatrixXd Solve(const Eigen::MatrixXd& rhs) const override;
  /// A^-1 rhs (the sparse part alone).
  Eigen::MatrixXd SolveSparsePart(const Eigen::MatrixXd& rhs) const;
  double LogDeterminant() const override;
  /// K^-1 on the pattern of A: (A^-1)_ij - V_i . V_j.
  SparseMatrix SparseInverseSubset() const override;
  Eigen::VectorXd InverseDiagonal() const override;
  /// Probes A alone, whose inverse decays with distance as a compact kernel's does (K^-1 does
  /// not: V V^T couples every pair), and subtracts the low-rank part's diagonal exactly.
  Eigen::VectorXd ProbeDiagonal(const std::vector<int>& colour, int colours,
                                const Eigen::VectorXd& sign, int block,
                                const std::function<bool()>& should_stop) const override;
  const FactorizationStats& stats() const override;
  /// Also the sparse part's, whose selected inversion is the long operation.
  void set_should_stop(std::function<bool()> should_stop) override;

  /// K^-1 diag(weights[b]) U for every block b given to SetLowRank (empty for a dropped block).
  std::vector<Eigen::MatrixXd> InverseTimesBlocks() const;
  /// K^-1 W_b (n x m) of block b alone (empty for a dropped block).
  Eigen::MatrixXd InverseTimesBlock(int block) const;
  /// W_b^T K^-1 W_b (m x m), from the capacitance alone: I - G^-1 on the block's columns, since
  /// W^T K^-1 W = (G - I) - (G - I) G^-1 (G - I). Zero for a dropped block.
  Eigen::MatrixXd BlockQuadratic(int block) const;
  /// rho^T (V V^T) rho for every column of a sparse rho (the low-rank share of rho^T K^-1 rho).
  Eigen::VectorXd CorrectionQuadratic(const SparseMatrix& rho) const;

 private:
  /// One piece of V: K^-1 = A^-1 - sum_p E_p V_p V_p^T E_p^T, E_p selecting its rows. Every row
  /// of K lies in exactly one piece.
  struct Piece {
    std::vector<int> rows;     ///< Rows of K (all of them when the blocks are not disjoint).
    std::vector<int> blocks;   ///< Blocks of SetLowRank whose columns this piece holds.
    Eigen::MatrixXd V;         ///< rows.size() x (m * blocks.size()).
    Eigen::MatrixXd G_factor;  ///< L_G of the piece (lower).
  };

  Eigen::MatrixXd PieceInverseTimes(const Piece& piece) const;
  Eigen::MatrixXd ScatterBlock(const Piece& piece, const Eigen::MatrixXd& all, size_t k) const;
  /// A row-major copy of piece p's V, made on first use after each SetLowRank.
  const RowMajorMatrix& RowMajorCorrection(size_t piece) const;

  /// Subtracts V V^T's diagonal from a diagonal of A^-1.
  void SubtractCorrectionDiagonal(Eigen::VectorXd* diagonal) const;

  std::unique_ptr<Factorization> sparse_;
  std::vector<Piece> pieces_;
  mutable std::vector<RowMajorMatrix> row_major_;
  mutable std::mutex row_major_mutex_;
  std::vector<int> piece_of_row_, local_row_;
  int blocks_given_ = 0;
  int block_size_ = 0;
  double log_det_G_ = 0.0;
};

}  // namespace levgp

#endif  // LEVGP_LINALG_LOW_RANK_UPDATE_H_
