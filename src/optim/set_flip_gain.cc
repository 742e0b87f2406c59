#include "optim/set_flip_gain.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>

#include "kernels/parallel.h"
#include "levgp/linalg/dense_cholesky.h"

namespace levgp {
namespace internal {
namespace {

constexpr double kLog2Pi = 1.8378770664093454836;
// Largest compact product (K^-1 times the masked base columns) the sparse path forms: 256 MiB.
constexpr double kMaxCompactDoubles = 32.0 * 1024 * 1024;

// dL from the pieces of one set T (see the header): A_TT = (K^-1)_TT, v = (K^-1 c^)_T,
// Q = c^T K^-1 c^, mc = c^T alpha (|T| x m), K_TT (noise included), y_T and alpha_T.
double ChangeFromPieces(const Eigen::MatrixXd& inverse_tt, const Eigen::MatrixXd& v,
                        const Eigen::MatrixXd& q, const Eigen::MatrixXd& mc,
                        const Eigen::MatrixXd& k_tt, const Eigen::MatrixXd& y_t,
                        const Eigen::MatrixXd& alpha_t) {
  const int b = static_cast<int>(inverse_tt.rows());
  const int m = static_cast<int>(y_t.cols());
  const double minus_infinity = -std::numeric_limits<double>::infinity();
  const Eigen::LLT<Eigen::MatrixXd> inverse_factor(inverse_tt);
  if (inverse_factor.info() != Eigen::Success) return minus_infinity;
  // Old conditional (leave-T-out): covariance C = A_TT^-1, residual C alpha_T, and the quadratic
  // form r^T C^-1 r = alpha_T^T C alpha_T.
  const Eigen::MatrixXd leave_out_cov = inverse_factor.solve(Eigen::MatrixXd::Identity(b, b));
  const Eigen::MatrixXd residual = leave_out_cov * alpha_t;
  const double log_det_leave_out = -2.0 * inverse_factor.matrixLLT().diagonal().array().log().sum();
  double old_log_p = 0.0;
  for (int o = 0; o < m; ++o)
    old_log_p += -0.5 * (b * kLog2Pi + log_det_leave_out + alpha_t.col(o).dot(residual.col(o)));
  // New conditional, from R through the downdated K_RR^-1.
  Eigen::MatrixXd covariance = k_tt - q + v.transpose() * leave_out_cov * v;
  covariance = 0.5 * (covariance + covariance.transpose()).eval();
  const Eigen::MatrixXd error = y_t - (mc - v.transpose() * residual);
  const Eigen::LLT<Eigen::MatrixXd> covariance_factor(covariance);
  if (covariance_factor.info() != Eigen::Success) return minus_infinity;
  const double log_det_new = 2.0 * covariance_factor.matrixLLT().diagonal().array().log().sum();
  const Eigen::MatrixXd whitened = covariance_factor.matrixL().solve(error);
  double new_log_p = 0.0;
  for (int o = 0; o < m; ++o)
    new_log_p += -0.5 * (b * kLog2Pi + log_det_new + whitened.col(o).squaredNorm());
  const double change = new_log_p - old_log_p;
  return std::isfinite(change) ? change : minus_infinity;
}

Eigen::MatrixXd Rows(const Eigen::MatrixXd& matrix, const std::vector<int>& rows) {
  Eigen::MatrixXd out(rows.size(), matrix.cols());
  for (size_t p = 0; p < rows.size(); ++p) out.row(p) = matrix.row(rows[p]);
  return out;
}

}  // namespace

SetFlipGain::SetFlipGain(const MarginalLikelihood& likelihood, const Eigen::VectorXd& leverage)
    : likelihood_(likelihood) {
  const KernelMatrix& matrix = likelihood.kernel_matrix();
  const Eigen::MatrixXd& alpha = likelihood.alpha();
  const int n = matrix.rows();
  in_s_.resize(n);
  position_.resize(n);
  for (int i = 0; i < n; ++i) {
    in_s_[i] = leverage[i] > 0.5;
    std::vector<int>& block = in_s_[i] ? s_ : o_;
    position_[i] = static_cast<int>(block.size());
    block.push_back(i);
  }
  other_mean_ = Eigen::MatrixXd::Zero(n, alpha.cols());
  if (!likelihood.is_sparse()) {
    inverse_ = static_cast<const DenseCholesky&>(likelihood.factorization()).Inverse();
    PrepareCompact();
    const Eigen::MatrixXd alpha_s = Rows(alpha, s_), alpha_o = Rows(alpha, o_);
    const Eigen::MatrixXd mean_s = base_os_.transpose() * alpha_o;
    const Eigen::MatrixXd mean_o = base_so_.transpose() * alpha_s;
    for (size_t c = 0; c < s_.size(); ++c) other_mean_.row(s_[c]) = mean_s.row(c);
    for (size_t c = 0; c < o_.size(); ++c) other_mean_.row(o_[c]) = mean_o.row(c);
    return;
  }
  base_full_ = matrix.sparse_base().selfadjointView<Eigen::Lower>();
  for (int k = 0; k < n; ++k) {
    for (SparseMatrix::InnerIterator it(base_full_, k); it; ++it) {
      if (in_s_[it.row()] != in_s_[k]) other_mean_.row(k) += it.value() * alpha.row(it.row());
    }
  }
}

void SetFlipGain::PrepareCompact() const {
  const int ns = static_cast<int>(s_.size()), no = static_cast<int>(o_.size());
  base_os_ = Eigen::MatrixXd::Zero(no, ns);
  if (!likelihood_.is_sparse()) {
    const Eigen::MatrixXd& base = likelihood_.kernel_matrix().dense_base();
    for (int c = 0; c < ns; ++c)
      for (int r = 0; r < no; ++r) base_os_(r, c) = base(o_[r], s_[c]);
    base_so_ = base_os_.transpose();
    // K^-1 is block diagonal, so K^-1 times a column masked to the other block is that block's
    // inverse times it: only (K^-1)_OO and (K^-1)_SS are needed.
    Eigen::MatrixXd inverse_oo(no, no), inverse_ss(ns, ns);
    for (int c = 0; c < no; ++c)
      for (int r = 0; r < no; ++r) inverse_oo(r, c) = inverse_(o_[r], o_[c]);
    for (int c = 0; c < ns; ++c)
      for (int r = 0; r < ns; ++r) inverse_ss(r, c) = inverse_(s_[r], s_[c]);
    w_s_ = inverse_oo * base_os_;
    w_o_ = inverse_ss * base_so_;
    compact_ = true;
    return;
  }
  for (int c = 0; c < ns; ++c) {
    for (SparseMatrix::InnerIterator it(base_full_, s_[c]); it; ++it)
      if (!in_s_[it.row()]) base_os_(position_[it.row()], c) = it.value();
  }
  base_so_ = base_os_.transpose();
  // n solves with the factorisation (in chunks of columns), kept on the other block only.
  const int n = likelihood_.num_samples();
  const int chunk = static_cast<int>(std::max<size_t>(64, (size_t{1} << 24) / std::max(n, 1)));
  auto solve_block = [&](const std::vector<int>& rows, const Eigen::MatrixXd& masked,
                         Eigen::MatrixXd* w) {
    w->resize(masked.rows(), masked.cols());
    for (int first = 0; first < masked.cols(); first += chunk) {
      if (likelihood_.StopRequested()) {
        stopped_ = true;
        return;
      }
      const int count = std::min<int>(chunk, static_cast<int>(masked.cols()) - first);
      Eigen::MatrixXd rhs = Eigen::MatrixXd::Zero(n, count);
      for (size_t r = 0; r < rows.size(); ++r)
        rhs.row(rows[r]) = masked.row(r).segment(first, count);
      const Eigen::MatrixXd solved = likelihood_.factorization().Solve(rhs);
      for (size_t r = 0; r < rows.size(); ++r)
        w->row(r).segment(first, count) = solved.row(rows[r]);
    }
  };
  solve_block(o_, base_os_, &w_s_);
  if (!stopped_) solve_block(s_, base_so_, &w_o_);
  if (!stopped_) inverse_subset_ = likelihood_.factorization().SparseInverseSubset();
  compact_ = true;
}

double SetFlipGain::InverseEntry(int i, int j) const {
  if (!likelihood_.is_sparse()) return inverse_(i, j);
  // The subset is the lower triangle of K's pattern; an entry outside it is not known here.
  const int row = std::max(i, j), column = std::min(i, j);
  for (SparseMatrix::InnerIterator it(inverse_subset_, column); it; ++it)
    if (it.row() == row) return it.value();
  return std::numeric_limits<double>::quiet_NaN();
}

double SetFlipGain::BaseEntry(int i, int j) const {
  if (!likelihood_.is_sparse()) return likelihood_.kernel_matrix().dense_base()(i, j);
  return base_full_.coeff(i, j);
}

double SetFlipGain::Change(const std::vector<int>& set) const {
  const int b = static_cast<int>(set.size());
  const double w2 = likelihood_.kernel().noise_variance();
  Eigen::MatrixXd inverse_tt(b, b), masked(b, b), k_tt(b, b), w_tt(b, b), g_tt(b, b);
  for (int q = 0; q < b; ++q) {
    const int l = set[q];
    for (int p = 0; p < b; ++p) {
      const int j = set[p];
      const bool same = in_s_[j] == in_s_[l];
      const double base = BaseEntry(j, l);
      inverse_tt(p, q) = InverseEntry(j, l);
      if (std::isnan(inverse_tt(p, q))) return std::numeric_limits<double>::quiet_NaN();
      masked(p, q) = same ? 0.0 : base;
      k_tt(p, q) = same ? base : 0.0;
      // W = K^-1 M: column l lives on the block l is not in.
      w_tt(p, q) =
          same ? 0.0
               : (in_s_[l] ? w_s_(position_[j], position_[l]) : w_o_(position_[j], position_[l]));
      // G = M^T K^-1 M: zero across blocks (disjoint supports of M_j and W_l).
      g_tt(p, q) = !same      ? 0.0
                   : in_s_[l] ? base_os_.col(position_[j]).dot(w_s_.col(position_[l]))
                              : base_so_.col(position_[j]).dot(w_o_.col(position_[l]));
    }
    k_tt(q, q) += w2;
  }
  // The padded columns c^ are the masked ones with the rows of T zeroed (see the header).
  const Eigen::MatrixXd v = w_tt - inverse_tt * masked;
  const Eigen::MatrixXd q = g_tt - w_tt.transpose() * masked - masked.transpose() * w_tt +
                            masked.transpose() * inverse_tt * masked;
  const Eigen::MatrixXd alpha_t = Rows(likelihood_.alpha(), set);
  const Eigen::MatrixXd mc = Rows(other_mean_, set) - masked.transpose() * alpha_t;
  return ChangeFromPieces(inverse_tt, v, q, mc, k_tt, Rows(likelihood_.outputs(), set), alpha_t);
}

void SetFlipGain::SparseChanges(const std::vector<std::vector<int>>& sets,
                                Eigen::VectorXd* changes) const {
  const int n = likelihood_.num_samples();
  const double w2 = likelihood_.kernel().noise_variance();
  // Sets are solved in chunks of columns: enough for CHOLMOD's multi-column solve to pay, small
  // enough that the right-hand sides stay below about 128 MiB.
  const size_t max_columns = std::max<size_t>(64, (size_t{1} << 24) / std::max(n, 1));
  std::vector<int> mark(n, -1);
  size_t first = 0;
  while (first < sets.size()) {
    if (likelihood_.StopRequested()) {
      stopped_ = true;
      return;
    }
    size_t last = first, columns = 0;
    while (last < sets.size() && (last == first || columns + 2 * sets[last].size() <= max_columns))
      columns += 2 * sets[last++].size();
    Eigen::MatrixXd rhs = Eigen::MatrixXd::Zero(n, static_cast<Eigen::Index>(columns));
    size_t column = 0;
    for (size_t s = first; s < last; ++s) {
      const std::vector<int>& set = sets[s];
      for (int j : set) mark[j] = static_cast<int>(s);
      for (size_t p = 0; p < set.size(); ++p) {
        const int k = set[p];
        for (SparseMatrix::InnerIterator it(base_full_, k); it; ++it) {
          const int j = it.row();
          if (in_s_[j] != in_s_[k] && mark[j] != static_cast<int>(s))
            rhs(j, column + p) = it.value();
        }
        rhs(k, column + set.size() + p) = 1.0;
      }
      column += 2 * set.size();
    }
    const Eigen::MatrixXd solved = likelihood_.factorization().Solve(rhs);
    column = 0;
    for (size_t s = first; s < last; ++s) {
      const std::vector<int>& set = sets[s];
      const int b = static_cast<int>(set.size());
      const auto c_hat = rhs.middleCols(column, b);
      const auto u = solved.middleCols(column, b);
      Eigen::MatrixXd inverse_tt(b, b), v(b, b), k_tt(b, b);
      for (int q = 0; q < b; ++q) {
        for (int p = 0; p < b; ++p) {
          inverse_tt(p, q) = solved(set[p], column + b + q);
          v(p, q) = u(set[p], q);
          k_tt(p, q) = in_s_[set[p]] == in_s_[set[q]] ? BaseEntry(set[p], set[q]) : 0.0;
        }
        k_tt(q, q) += w2;
      }
      inverse_tt = 0.5 * (inverse_tt + inverse_tt.transpose()).eval();
      const Eigen::MatrixXd q = c_hat.transpose() * u;
      const Eigen::MatrixXd mc = c_hat.transpose() * likelihood_.alpha();
      (*changes)[s] =
          ChangeFromPieces(inverse_tt, v, 0.5 * (q + q.transpose()), mc, k_tt,
                           Rows(likelihood_.outputs(), set), Rows(likelihood_.alpha(), set));
      column += 2 * b;
    }
    first = last;
  }
}

Eigen::VectorXd SetFlipGain::LogLikelihoodChanges(const std::vector<std::vector<int>>& sets) const {
  Eigen::VectorXd changes(sets.size());
  if (likelihood_.is_sparse() && !compact_) {
    // The compact products cost n solves and 2 n_S n_O doubles; the per-set route 2 |T| solves per
    // set. The former wins for many sets (the ball inversion scores about 2n of them).
    double members = 0.0;
    for (const std::vector<int>& set : sets) members += static_cast<double>(set.size());
    const double compact_doubles = 2.0 * static_cast<double>(s_.size()) * o_.size();
    if (2.0 * members > likelihood_.num_samples() && compact_doubles <= kMaxCompactDoubles) {
      PrepareCompact();
    } else {
      SparseChanges(sets, &changes);
      if (stopped_) changes.setConstant(-std::numeric_limits<double>::infinity());
      return changes;
    }
  }
  if (stopped_ || likelihood_.StopRequested()) {
    // Stopped: no set gains anything, so no caller acts on a half-computed pass.
    changes.setConstant(-std::numeric_limits<double>::infinity());
    return changes;
  }
  double work = 0.0;
  for (const std::vector<int>& set : sets)
    work += static_cast<double>(set.size()) * set.size() * (likelihood_.num_samples() + set.size());
  const int threads = internal::ThreadCount(likelihood_.kernel_matrix().threads(), work);
  const int count = static_cast<int>(sets.size());
  // In slices, with a stop poll between them (a set's change does not depend on the slicing). The
  // exception firewall: an allocation failure inside the region marks the set as unusable.
  constexpr int kSlice = 4096;
  for (int begin = 0; begin < count; begin += kSlice) {
    if (likelihood_.StopRequested()) {
      changes.setConstant(-std::numeric_limits<double>::infinity());
      return changes;
    }
    const int end = std::min(count, begin + kSlice);
#pragma omp parallel for schedule(dynamic, 8) num_threads(threads) if (threads > 1)
    for (int s = begin; s < end; ++s) {
      try {
        changes[s] = Change(sets[s]);
      } catch (...) {
        changes[s] = -std::numeric_limits<double>::infinity();
      }
    }
  }
  // Sparse path: a set with a pair outside K's pattern has no (K^-1)_TT in the inverse subset; it
  // is solved directly.
  std::vector<std::vector<int>> missing;
  std::vector<int> where;
  for (int s = 0; s < count; ++s) {
    if (std::isnan(changes[s])) {
      missing.push_back(sets[s]);
      where.push_back(s);
    }
  }
  if (!missing.empty()) {
    Eigen::VectorXd solved(missing.size());
    SparseChanges(missing, &solved);
    if (stopped_) solved.setConstant(-std::numeric_limits<double>::infinity());
    for (size_t a = 0; a < where.size(); ++a) changes[where[a]] = solved[a];
  }
  return changes;
}

Eigen::VectorXd SetFlipGain::ObjectiveChanges(const std::vector<std::vector<int>>& sets,
                                              double lambda) const {
  Eigen::VectorXd changes = -LogLikelihoodChanges(sets);
  for (size_t s = 0; s < sets.size(); ++s) {
    int leaving = 0;
    for (int j : sets[s]) leaving += in_s_[j] ? 1 : -1;
    changes[s] += lambda * leaving;
  }
  return changes;
}

}  // namespace internal
}  // namespace levgp
