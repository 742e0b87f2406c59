// MarginalLikelihood's prediction under the full-scale model (low rank plus taper), which the
// exact GP's conditioning cannot give: the low-rank part by the Woodbury identity, the taper's
// sparse part from the factor.
#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <vector>

#include "kernels/blas.h"
#include "kernels/parallel.h"
#include "levgp/kernels/neighbour_search.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/linalg/dense_cholesky.h"
#include "levgp/linalg/low_rank_update.h"
#include "likelihood/modulation_halves.h"

namespace levgp {

using internal::ModulationHalves;

bool MarginalLikelihood::FullScalePredict(const Eigen::MatrixXd& test, Eigen::MatrixXd* mean,
                                          Eigen::VectorXd* variance, std::string* error,
                                          double exact_budget) const {
  const Eigen::MatrixXd& alpha = this->alpha();
  // Test points have g = 1, so M(1, g_j) = p_j and k_t = pU u_t + rho_t with rho_t the tapered
  // residual cross times p. Mean k_t^T alpha. Variance
  //   B_tt - k_t^T K^-1 k_t = B_tt - u^T H u - 2 rho^T Y u - rho^T A^-1 rho + |V^T rho|^2,
  // H = (pU)^T Y (from the capacitance alone), Y = K^-1 pU, K^-1 = A^-1 - V V^T.
  if (!is_full_scale() || factorized_leverage_.size() != num_samples()) {
    if (error) *error = "FullScalePredict needs a factorised full-scale model";
    return false;
  }
  const auto& factorization = static_cast<const LowRankUpdatedCholesky&>(*factorization_);
  const RowMajorMatrix& U = matrix_.low_rank();
  const int d = static_cast<int>(test.cols());
  Eigen::VectorXd q, p;
  bool binary = true;
  ModulationHalves(factorized_leverage_, &q, &p, &binary);
  // (pU)^T alpha without forming pU (n x m).
  const Eigen::MatrixXd projected_alpha =
      U.transpose() * (p.asDiagonal() * alpha).eval();  // m x outputs
  RowMajorMatrix Y_rows;                                // the sparse rho^T Y reads rows
  Eigen::MatrixXd H;
  if (variance) {
    Y_rows = factorization.InverseTimesBlock(1);
    if (Y_rows.size() != 0) H = factorization.BlockQuadratic(1);
  }
  const int q_test = static_cast<int>(test.rows());
  // About ten seconds of solves on two cores; beyond, the local term (never below the exact one).
  const bool exact_sparse_term =
      static_cast<double>(q_test) * static_cast<double>(factorization.stats().nnz_factor) <=
      exact_budget;
  mean->resize(q_test, num_outputs());
  if (variance) variance->resize(q_test);
  // Batches of nearby test points gather few rows of alpha, Y and V (n x m each), and gather them
  // again from the cache; one k-d tree of the training inputs serves every batch.
  const std::vector<int> order = SpatialOrder(test);
  const RadiusSearch search = matrix_.TaperSearch();
  const int threads = internal::ThreadCount(options_.threads, 1e9);
  constexpr int kBatch = 512;
  for (int begin = 0; begin < q_test; begin += kBatch) {
    if (StopRequested()) {
      if (error) *error = kCancelledMessage;
      return false;
    }
    const int count = std::min(kBatch, q_test - begin);
    RowMajorMatrix points(count, d);
    for (int c = 0; c < count; ++c) points.row(c) = test.row(order[begin + c]);
    Eigen::MatrixXd u;
    SparseMatrix rho;
    matrix_.FullScaleCross(Eigen::MatrixXd(points), &u, &rho, &search);
    rho = p.asDiagonal() * rho;
    const Eigen::MatrixXd batch_mean = u.transpose() * projected_alpha + rho.transpose() * alpha;
    for (int c = 0; c < count; ++c) mean->row(order[begin + c]) = batch_mean.row(c);
    if (!variance) continue;
    // rho has a taper's worth of non-zeros per column: every product with it stays sparse except
    // the solve with A.
    Eigen::VectorXd sparse_term(count);
    if (exact_sparse_term) {
      const Eigen::MatrixXd solved = factorization.SolveSparsePart(Eigen::MatrixXd(rho));
      for (int c = 0; c < count; ++c) {
        double sum = 0.0;
        for (SparseMatrix::InnerIterator it(rho, c); it; ++it)
          sum += it.value() * solved(it.row(), c);
        sparse_term[c] = sum;
      }
    } else {
      LocalSparseTerm(rho, &sparse_term);
    }
    const Eigen::VectorXd correction = factorization.CorrectionQuadratic(rho);
    // u^T H u + 2 rho^T Y u, the low-rank part's share; rho^T Y one gathered row at a time.
    Eigen::VectorXd low_rank_term = Eigen::VectorXd::Zero(count);
    if (H.size() != 0) {
      Eigen::MatrixXd H_u(H.rows(), count);
      internal::Gemm(false, false, 1.0, H, u, 0.0, &H_u);
#pragma omp parallel for schedule(static) num_threads(threads) if (threads > 1)
      for (int c = 0; c < count; ++c) {
        Eigen::RowVectorXd rho_t_Y = Eigen::RowVectorXd::Zero(Y_rows.cols());
        for (SparseMatrix::InnerIterator it(rho, c); it; ++it)
          rho_t_Y.noalias() += it.value() * Y_rows.row(it.row());
        low_rank_term[c] = u.col(c).dot(H_u.col(c)) + 2.0 * rho_t_Y.dot(u.col(c));
      }
    }
    for (int c = 0; c < count; ++c) {
      const double explained = sparse_term[c] - correction[c] + low_rank_term[c];
      const double prior = kernel().Evaluate(points.row(c).data(), points.row(c).data(), d);
      (*variance)[order[begin + c]] = std::max(0.0, prior - explained);
    }
  }
  return true;
}

void MarginalLikelihood::LocalSparseTerm(const SparseMatrix& rho, Eigen::VectorXd* term) const {
  // rho_N^T A_NN^-1 rho_N on each column's non-zeros N: (A^-1)_NN >= (A_NN)^-1, so this is never
  // above the exact rho^T A^-1 rho, and the variance it leaves never below the exact one. A is the
  // assembled sparse part (lower triangle), plus the jitter its factorisation needed.
  const SparseMatrix& A = sparse_K_;
  const int* outer = A.outerIndexPtr();
  const int* inner = A.innerIndexPtr();
  const double* stored = A.valuePtr();
  const int count = static_cast<int>(rho.cols());
  term->resize(count);
#pragma omp parallel for schedule(dynamic, 16) \
    num_threads(internal::ThreadCount(options_.threads, 1e9))
  for (int c = 0; c < count; ++c) {
    std::vector<int> rows;
    std::vector<double> values;
    for (SparseMatrix::InnerIterator it(rho, c); it; ++it) {
      rows.push_back(static_cast<int>(it.row()));
      values.push_back(it.value());
    }
    const int s = static_cast<int>(rows.size());
    if (s == 0) {
      (*term)[c] = 0.0;
      continue;
    }
    // Column rows[b] of the lower triangle against rows[b..]: both sorted, so one merge.
    Eigen::MatrixXd local = Eigen::MatrixXd::Zero(s, s);
    for (int b = 0; b < s; ++b) {
      int k = outer[rows[b]];
      const int end = outer[rows[b] + 1];
      for (int a = b; a < s && k < end; ++a) {
        while (k < end && inner[k] < rows[a]) ++k;
        if (k < end && inner[k] == rows[a]) local(a, b) = local(b, a) = stored[k];
      }
      local(b, b) += factorized_jitter_;
    }
    const Eigen::Map<const Eigen::VectorXd> r(values.data(), s);
    (*term)[c] = r.dot(Eigen::LLT<Eigen::MatrixXd>(local).solve(r));
  }
}

}  // namespace levgp
