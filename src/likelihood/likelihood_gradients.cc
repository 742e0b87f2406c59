// MarginalLikelihood's gradients (Eq. 8 and dL/dlog(theta)): exact from K^-1 or its sparse
// inverse subset, stochastic from Rademacher probes, and the full-scale model's low-rank part.
#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <vector>

#include "kernels/parallel.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/linalg/dense_cholesky.h"
#include "levgp/linalg/distributed_factorization.h"
#include "levgp/linalg/low_rank_update.h"
#include "levgp/linalg/mumps_cholesky.h"
#include "likelihood/modulation_halves.h"
#include "likelihood/rank_passes/rank_passes.h"
#include "linalg/probe_signs.h"

namespace levgp {

using internal::ModulationHalves;

namespace {

// Fixed work partitions of the gradient loops (see ForEachEntry): results do not depend on the
// thread count; at most this many threads share a gradient. The stochastic path keeps a
// probes x n buffer per part, hence fewer parts.
constexpr int kExactGradientParts = 16;
constexpr int kStochasticGradientParts = 4;

// Draws the n x p Rademacher probes of one evaluation; serial, so results do not depend on threads.
Eigen::MatrixXd RademacherProbes(int n, int probes, std::uint64_t seed, int evaluation) {
  Eigen::MatrixXd z(n, probes);
  for (int p = 0; p < probes; ++p) {
    for (int w = 0; 64 * w < n; ++w) {
      const std::uint64_t bits = internal::ProbeSignWord(seed, evaluation, p, w);
      for (int i = 64 * w; i < std::min(n, 64 * w + 64); ++i)
        z(i, p) = (bits >> (i & 63)) & 1ULL ? 1.0 : -1.0;
    }
  }
  return z;
}

// Calls visit(part, i, j, k, b, dM_i, dM_j, mod, base_gradient) for every stored entry (i >= j) of
// the lower triangle of K: k is the storage index on the sparse path, b = B_ij, dM_i = dM(g_i,
// g_j)/dg_i, mod = M(g_i, g_j), base_gradient = dB_ij/dlog(theta) (hyperparameters without the
// noise; only filled when asked, since it costs a kernel evaluation per entry and storing it would
// cost one more copy of K per hyperparameter).
//
// Determinism: the columns are cut into `parts` contiguous ranges of about equal work, and each
// range is visited in order by one thread; visitors accumulate into per-part storage, which the
// caller adds up in part order. The cut depends on n and the pattern only, never on the number of
// threads, so results are bit-identical for any thread count (threads beyond `parts` idle).
template <typename Visitor>
void ForEachEntry(const KernelMatrix& matrix, Modulation modulation,
                  const Eigen::VectorXd& leverage, bool want_base_gradient, int threads, int parts,
                  const Visitor& visit) {
  const int n = matrix.rows();
  const int d = static_cast<int>(matrix.inputs().cols());
  const Kernel& kernel = matrix.kernel();
  const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> points =
      matrix.inputs();
  const bool sparse = matrix.storage() != KernelMatrix::Storage::kDense;
  const int* outer = sparse ? matrix.sparse_base().outerIndexPtr() : nullptr;
  const int* inner = sparse ? matrix.sparse_base().innerIndexPtr() : nullptr;
  const double* base = sparse ? matrix.sparse_base().valuePtr() : nullptr;
  const ModulationTable table(modulation, leverage);
  // Column ranges [cut[p], cut[p + 1]) of about equal entry counts (column j holds n - j entries
  // when dense, outer[j + 1] - outer[j] when sparse).
  std::vector<int> cut(parts + 1, n);
  cut[0] = 0;
  {
    const double total = sparse ? static_cast<double>(outer[n]) : 0.5 * n * (n + 1.0);
    double done = 0.0;
    int p = 1;
    for (int j = 0; j < n && p < parts; ++j) {
      done += sparse ? outer[j + 1] - outer[j] : n - j;
      while (p < parts && done >= total * p / parts) cut[p++] = j + 1;
    }
  }
#pragma omp parallel for schedule(static, 1) num_threads(threads) if (threads > 1)
  for (int p = 0; p < parts; ++p) {
    std::vector<double> base_gradient(kernel.NumHyperparameters() - 1, 0.0);
    for (int j = cut[p]; j < cut[p + 1]; ++j) {
      const int begin = sparse ? outer[j] : j;
      const int end = sparse ? outer[j + 1] : n;
      for (int k = begin; k < end; ++k) {
        const int i = sparse ? inner[k] : k;
        const double b = sparse ? base[k] : matrix.dense_base()(i, j);
        if (want_base_gradient)
          kernel.GradientGivenValue(points.row(i).data(), points.row(j).data(), d, b,
                                    base_gradient.data());
        visit(p, i, j, k, b, table.Derivative(i, j), table.Derivative(j, i), table.Value(i, j),
              base_gradient.data());
      }
    }
  }
}

}  // namespace

void MarginalLikelihood::ExactGradients(const Eigen::VectorXd& leverage, bool want_leverage,
                                        bool want_hyper, LikelihoodEvaluation* result) const {
  const Eigen::MatrixXd& alpha = this->alpha();
  // dL/dtheta = sum_ij W_ij dK_ij/dtheta with W = 1/2 alpha alpha^T - m/2 K^-1, needed only where B
  // is non-zero. Leverage (Eq. 8): dK_ij/dg_i = dM_i B_ij, so entry (i, j), i != j, feeds g_i and
  // g_j, twice each because W is symmetric.
  const int n = num_samples();
  const double m = num_outputs();
  const int num_hyper = kernel().NumHyperparameters();
  const int threads = internal::ThreadCount(
      options_.threads, (want_hyper ? 50.0 : 10.0) * matrix_.NonZeros() * num_outputs());
  Eigen::MatrixXd inverse_dense;
  SparseMatrix inverse_subset;
  if (!is_dense()) {
    inverse_subset = factorization_->SparseInverseSubset();
  } else {
    inverse_dense = static_cast<const DenseCholesky&>(*factorization_).Inverse();
  }
  const double* inverse_values = is_dense() ? nullptr : inverse_subset.valuePtr();
  const int parts = kExactGradientParts;
  Eigen::MatrixXd leverage_parts = Eigen::MatrixXd::Zero(want_leverage ? n : 0, parts);
  Eigen::MatrixXd hyper_parts = Eigen::MatrixXd::Zero(num_hyper, parts);
  const double noise = kernel().noise_variance();
  ForEachEntry(matrix_, modulation_, leverage, want_hyper, threads, parts,
               [&](int t, int i, int j, int k, double b, double dmi, double dmj, double mod,
                   const double* base_gradient) {
                 const double inverse = inverse_values ? inverse_values[k] : inverse_dense(i, j);
                 const double w = 0.5 * alpha.row(i).dot(alpha.row(j)) - 0.5 * m * inverse;
                 if (want_leverage && i != j) {
                   leverage_parts(i, t) += 2.0 * w * dmi * b;
                   leverage_parts(j, t) += 2.0 * w * dmj * b;
                 }
                 if (want_hyper) {
                   const double multiplicity = i == j ? 1.0 : 2.0;
                   for (int h = 0; h + 1 < num_hyper; ++h)
                     hyper_parts(h, t) += multiplicity * w * mod * base_gradient[h];
                   if (i == j) hyper_parts(num_hyper - 1, t) += w * noise;
                 }
               });
  if (want_leverage) result->leverage_gradient = leverage_parts.rowwise().sum();
  if (want_hyper) result->log_hyper_gradient = hyper_parts.rowwise().sum();
}

bool MarginalLikelihood::StochasticGradients(const Eigen::VectorXd& leverage, bool want_leverage,
                                             bool want_hyper, LikelihoodEvaluation* result,
                                             std::string* error) const {
  if (alpha_on_ranks_) {
    // K and alpha live on the MUMPS ranks: so do the probes and the passes over K's entries.
    StochasticGradientQuery query;
    query.probes = options_.probes;
    query.seed = options_.seed;
    query.evaluation = evaluations_;
    query.leverage = want_leverage;
    query.hyper = want_hyper;
    StochasticGradient gradient;
    if (!internal::StochasticGradientOnRanks(Ranks(), query, &gradient, error)) return false;
    result->leverage_gradient = std::move(gradient.leverage);
    result->leverage_gradient_stderr = std::move(gradient.leverage_stderr);
    result->log_hyper_gradient = std::move(gradient.log_hyper);
    result->log_hyper_gradient_stderr = std::move(gradient.log_hyper_stderr);
    return true;
  }
  const Eigen::MatrixXd& alpha = this->alpha();
  // Hutchinson: tr(K^-1 dK) = E[u^T dK z], u = K^-1 z, z Rademacher; all probes are solved in one
  // block. Probe p gives, for entry (i, j), the symmetric weight (u_i z_j + u_j z_i)/2 in place of
  // (K^-1)_ij. The data term (alpha) is exact; only the trace term varies over probes, so the
  // standard error is that of the trace samples.
  const int n = num_samples();
  const int probes = options_.probes;
  const double m = num_outputs();
  const int num_hyper = kernel().NumHyperparameters();
  const int threads = internal::ThreadCount(
      options_.threads, (want_hyper ? 50.0 : 10.0) * matrix_.NonZeros() * probes);
  // Probes along rows, so that the probe loop of one entry reads contiguous memory.
  const Eigen::MatrixXd z_columns = RademacherProbes(n, probes, options_.seed, evaluations_);
  const Eigen::MatrixXd u = factorization_->Solve(z_columns).transpose();  // probes x n
  const Eigen::MatrixXd z = z_columns.transpose();
  const int parts = kStochasticGradientParts;
  std::vector<Eigen::MatrixXd> trace_parts(parts);        // per part: probes x n (leverage)
  std::vector<Eigen::MatrixXd> hyper_trace_parts(parts);  // per part: probes x num_hyper
  for (int t = 0; t < parts; ++t) {
    trace_parts[t] = Eigen::MatrixXd::Zero(probes, want_leverage ? n : 0);
    hyper_trace_parts[t] = Eigen::MatrixXd::Zero(probes, num_hyper);
  }
  Eigen::MatrixXd leverage_data = Eigen::MatrixXd::Zero(want_leverage ? n : 0, parts);
  Eigen::MatrixXd hyper_data = Eigen::MatrixXd::Zero(num_hyper, parts);
  const double noise = kernel().noise_variance();
  ForEachEntry(matrix_, modulation_, leverage, want_hyper, threads, parts,
               [&](int t, int i, int j, int, double b, double dmi, double dmj, double mod,
                   const double* base_gradient) {
                 const double w = 0.5 * alpha.row(i).dot(alpha.row(j));
                 // q_p = (u_i z_j + u_j z_i)/2 for every probe.
                 const Eigen::VectorXd q =
                     0.5 * (u.col(i).cwiseProduct(z.col(j)) + u.col(j).cwiseProduct(z.col(i)));
                 if (want_leverage && i != j) {
                   leverage_data(i, t) += 2.0 * w * dmi * b;
                   leverage_data(j, t) += 2.0 * w * dmj * b;
                   trace_parts[t].col(i) += (2.0 * dmi * b) * q;
                   trace_parts[t].col(j) += (2.0 * dmj * b) * q;
                 }
                 if (want_hyper) {
                   const double multiplicity = i == j ? 1.0 : 2.0;
                   for (int h = 0; h + 1 < num_hyper; ++h) {
                     const double dk = multiplicity * mod * base_gradient[h];
                     hyper_data(h, t) += w * dk;
                     hyper_trace_parts[t].col(h) += dk * q;
                   }
                   if (i == j) {
                     hyper_data(num_hyper - 1, t) += w * noise;
                     hyper_trace_parts[t].col(num_hyper - 1) += noise * q;
                   }
                 }
               });
  // gradient = data - m/2 trace; per-probe samples of the trace give the standard error.
  auto finish = [&](const Eigen::MatrixXd& data, const std::vector<Eigen::MatrixXd>& parts,
                    Eigen::VectorXd* mean, Eigen::VectorXd* stderr_out) {
    Eigen::MatrixXd samples = parts[0];
    for (size_t t = 1; t < parts.size(); ++t) samples += parts[t];
    const Eigen::RowVectorXd trace_mean = samples.colwise().mean();
    const Eigen::MatrixXd centred = samples.rowwise() - trace_mean;
    const Eigen::VectorXd trace_stderr =
        (centred.array().square().colwise().sum() / ((probes - 1.0) * probes)).sqrt().transpose();
    *mean = data.rowwise().sum() - 0.5 * m * trace_mean.transpose();
    *stderr_out = 0.5 * m * trace_stderr;
  };
  if (want_leverage)
    finish(leverage_data, trace_parts, &result->leverage_gradient,
           &result->leverage_gradient_stderr);
  if (want_hyper)
    finish(hyper_data, hyper_trace_parts, &result->log_hyper_gradient,
           &result->log_hyper_gradient_stderr);
  return true;
}

void MarginalLikelihood::FullScaleLowRankGradient(const Eigen::VectorXd& leverage,
                                                  Eigen::VectorXd* leverage_gradient) const {
  const Eigen::MatrixXd& alpha = this->alpha();
  // The low-rank part of Eq. (8): with Wt = 1/2 alpha alpha^T - m/2 K^-1 and
  // dM_kj/dg_k = (pi/2)(q_k p_j - p_k q_j),
  //   2 sum_j Wt_kj dM_kj Q_kj = pi [q_k U_k . (Wt pU)_k - p_k U_k . (Wt qU)_k],
  // Wt pU = 1/2 alpha (alpha^T pU) - m/2 K^-1 pU, from K^-1 [qU, pU] of the factorisation.
  const RowMajorMatrix& U = matrix_.low_rank();
  const double m = num_outputs();
  Eigen::VectorXd q, p;
  bool binary = true;
  ModulationHalves(leverage, &q, &p, &binary);
  const std::vector<Eigen::MatrixXd> solved =
      static_cast<const LowRankUpdatedCholesky&>(*factorization_).InverseTimesBlocks();
  auto weighted = [&](const Eigen::VectorXd& w, const Eigen::MatrixXd& inverse_times) {
    Eigen::MatrixXd e = 0.5 * alpha * (alpha.transpose() * (w.asDiagonal() * U));
    if (inverse_times.size() != 0) e -= 0.5 * m * inverse_times;
    return Eigen::VectorXd((U.array() * e.array()).rowwise().sum());
  };
  const Eigen::VectorXd with_p = weighted(p, solved[1]);
  const Eigen::VectorXd with_q = weighted(q, solved[0]);
  *leverage_gradient += M_PI * (q.cwiseProduct(with_p) - p.cwiseProduct(with_q));
}

}  // namespace levgp
