#include "levgp/likelihood/marginal_likelihood.h"

#include <cmath>
#include <random>
#include <sstream>

#include "kernels/parallel.h"
#include "levgp/linalg/dense_cholesky.h"

namespace levgp {
namespace {

constexpr double kLog2Pi = 1.8378770664093454836;

// Jitter schedule shared with FactorizeWithJitter: 1e-10 .. 1e-4 times the mean diagonal.
bool FactorizeDenseWithJitter(DenseCholesky* cholesky, Eigen::MatrixXd* K, double* jitter,
                              std::string* error) {
  *jitter = 0.0;
  std::string first_error;
  if (cholesky->FactorizeDense(*K, &first_error)) return true;
  double mean_diagonal = std::abs(K->diagonal().mean());
  if (!(mean_diagonal > 0.0) || !std::isfinite(mean_diagonal)) mean_diagonal = 1.0;
  double applied = 0.0;
  for (double scale = 1e-10; scale <= 1.0001e-4; scale *= 10.0) {
    const double added = scale * mean_diagonal;
    K->diagonal().array() += added - applied;
    applied = added;
    std::string retry_error;
    if (cholesky->FactorizeDense(*K, &retry_error)) {
      *jitter = added;
      return true;
    }
  }
  if (error) {
    std::ostringstream s;
    s << first_error << "; still not positive definite with a diagonal jitter of up to 1e-4 x "
      << mean_diagonal;
    *error = s.str();
  }
  return false;
}

// Draws the n x p Rademacher probes of one evaluation; serial, so results do not depend on threads.
Eigen::MatrixXd RademacherProbes(int n, int probes, std::uint64_t seed, int evaluation) {
  std::mt19937_64 engine(seed * 0x9E3779B97F4A7C15ULL + static_cast<std::uint64_t>(evaluation));
  Eigen::MatrixXd z(n, probes);
  std::uint64_t bits = 0;
  int left = 0;
  for (int p = 0; p < probes; ++p) {
    for (int i = 0; i < n; ++i) {
      if (left == 0) {
        bits = engine();
        left = 64;
      }
      z(i, p) = (bits & 1ULL) ? 1.0 : -1.0;
      bits >>= 1;
      --left;
    }
  }
  return z;
}

}  // namespace

const char* ToString(GradientMethod method) {
  return method == GradientMethod::kStochastic ? "stochastic" : "exact";
}

bool FromString(const std::string& text, GradientMethod* method) {
  if (text == "exact") {
    *method = GradientMethod::kExact;
  } else if (text == "stochastic") {
    *method = GradientMethod::kStochastic;
  } else {
    return false;
  }
  return true;
}

bool LikelihoodOptions::IsValid(std::string* error) const {
  auto fail = [error](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  if (dense_below < 0) return fail("dense_below must be non-negative");
  if (!(max_sparse_density > 0.0 && max_sparse_density <= 1.0))
    return fail("max_sparse_density must lie in (0, 1]");
  if (probes < 2) return fail("probes must be at least 2 (the standard error needs two)");
  if (threads < 0) return fail("threads must be non-negative (0 = OpenMP default)");
  return true;
}

KernelMatrix::Storage ChooseStorage(const Eigen::MatrixXd& inputs, const Kernel& kernel,
                                    const LikelihoodOptions& options) {
  if (options.solver == SolverType::kDense || !kernel.IsCompact())
    return KernelMatrix::Storage::kDense;
  if (options.solver == SolverType::kCholmod) return KernelMatrix::Storage::kSparse;
  const int n = static_cast<int>(inputs.rows());
  if (n < options.dense_below) return KernelMatrix::Storage::kDense;
  // Estimate the share of pairs inside the support from up to 200 x 200 sampled pairs.
  const int d = static_cast<int>(inputs.cols());
  const int sample = std::min(n, 200);
  const int stride = std::max(1, n / sample);
  long long inside = 0, total = 0;
  for (int a = 0; a < n; a += stride) {
    for (int b = 0; b < n; b += stride) {
      Eigen::VectorXd xa = inputs.row(a).transpose(), xb = inputs.row(b).transpose();
      inside += kernel.Evaluate(xa.data(), xb.data(), d) != 0.0;
      ++total;
    }
  }
  const double density = static_cast<double>(inside) / std::max<long long>(total, 1);
  return density > options.max_sparse_density ? KernelMatrix::Storage::kDense
                                               : KernelMatrix::Storage::kSparse;
}

MarginalLikelihood::MarginalLikelihood(const Eigen::MatrixXd& inputs,
                                       const Eigen::MatrixXd& outputs, const Kernel& kernel,
                                       Modulation modulation, const LikelihoodOptions& options)
    : outputs_(outputs),
      modulation_(modulation),
      options_(options),
      matrix_(inputs, ChooseStorage(inputs, kernel, options), options.threads) {
  factorization_ = Factorization::Create(is_sparse() ? SolverType::kCholmod : SolverType::kDense);
  SetKernel(kernel);
}

MarginalLikelihood::~MarginalLikelihood() = default;

void MarginalLikelihood::SetKernel(const Kernel& kernel) {
  bool pattern_changed = false;
  matrix_.SetKernel(kernel, &pattern_changed);
  if (pattern_changed) analyzed_ = false;
  factorized_leverage_.resize(0);
}

bool MarginalLikelihood::FactorizeAt(const Eigen::VectorXd& leverage, double* jitter,
                                     std::string* error) {
  if (!is_sparse()) {
    Eigen::MatrixXd K;
    matrix_.AssembleDense(modulation_, leverage, &K);
    return FactorizeDenseWithJitter(static_cast<DenseCholesky*>(factorization_.get()), &K, jitter,
                                    error);
  }
  matrix_.AssembleSparse(modulation_, leverage, &sparse_K_);
  if (!analyzed_) {
    if (!factorization_->AnalyzePattern(sparse_K_, error)) return false;
    analyzed_ = true;
  }
  return FactorizeWithJitter(factorization_.get(), sparse_K_, jitter, error);
}

bool MarginalLikelihood::Evaluate(const Eigen::VectorXd& leverage, bool want_leverage_gradient,
                                  bool want_hyper_gradient, LikelihoodEvaluation* result,
                                  std::string* error) {
  const int n = num_samples();
  if (leverage.size() != n) {
    if (error) {
      *error = "leverage has " + std::to_string(leverage.size()) + " entries for " +
               std::to_string(n) + " samples";
    }
    return false;
  }
  ++evaluations_;
  *result = LikelihoodEvaluation();
  // A value-only evaluation followed by a gradient at the same point (as PLM's line search does)
  // reuses the factorisation.
  const bool cached = factorized_leverage_.size() == n && factorized_leverage_ == leverage;
  if (cached) {
    result->jitter = factorized_jitter_;
  } else {
    factorized_leverage_.resize(0);
    if (!FactorizeAt(leverage, &result->jitter, error)) return false;
    alpha_ = factorization_->Solve(outputs_);
    factorized_leverage_ = leverage;
    factorized_jitter_ = result->jitter;
  }
  const double m = num_outputs();
  const double data_fit = (outputs_.array() * alpha_.array()).sum();
  result->log_marginal_likelihood =
      -0.5 * data_fit - 0.5 * m * factorization_->LogDeterminant() - 0.5 * n * m * kLog2Pi;
  if (!std::isfinite(result->log_marginal_likelihood)) {
    if (error) *error = "log marginal likelihood is not finite";
    return false;
  }
  if (!want_leverage_gradient && !want_hyper_gradient) return true;
  if (options_.gradient == GradientMethod::kStochastic) {
    StochasticGradients(leverage, want_leverage_gradient, want_hyper_gradient, result);
  } else {
    ExactGradients(leverage, want_leverage_gradient, want_hyper_gradient, result);
  }
  return true;
}

namespace {

// Calls visit(thread, i, j, k, b, dM_i, dM_j, mod, base_gradient) for every stored entry (i >= j) of the
// lower triangle of K: k is the storage index on the sparse path, b = B_ij, dM_i = dM(g_i, g_j)/dg_i,
// mod = M(g_i, g_j), base_gradient = dB_ij/dlog(theta) (hyperparameters without the noise; only
// filled when asked, since it costs a kernel evaluation per entry and storing it would cost one
// more copy of K per hyperparameter). Columns are spread over threads; visitors accumulate into
// per-thread storage.
template <typename Visitor>
void ForEachEntry(const KernelMatrix& matrix, Modulation modulation, const Eigen::VectorXd& leverage,
                  bool want_base_gradient, int threads, const Visitor& visit) {
  const int n = matrix.rows();
  const int d = static_cast<int>(matrix.inputs().cols());
  const Kernel& kernel = matrix.kernel();
  const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> points =
      matrix.inputs();
  const bool sparse = matrix.storage() == KernelMatrix::Storage::kSparse;
  const int* outer = sparse ? matrix.sparse_base().outerIndexPtr() : nullptr;
  const int* inner = sparse ? matrix.sparse_base().innerIndexPtr() : nullptr;
  const double* base = sparse ? matrix.sparse_base().valuePtr() : nullptr;
#pragma omp parallel num_threads(threads) if (threads > 1)
  {
    const int t = omp_get_thread_num();
    std::vector<double> base_gradient(kernel.NumHyperparameters() - 1, 0.0);
#pragma omp for schedule(dynamic, 32)
    for (int j = 0; j < n; ++j) {
      const int begin = sparse ? outer[j] : j;
      const int end = sparse ? outer[j + 1] : n;
      for (int k = begin; k < end; ++k) {
        const int i = sparse ? inner[k] : k;
        const double b = sparse ? base[k] : matrix.dense_base()(i, j);
        if (want_base_gradient)
          kernel.EvaluateWithGradient(points.row(i).data(), points.row(j).data(), d,
                                      base_gradient.data());
        visit(t, i, j, k, b, ModulateDerivative(modulation, leverage[i], leverage[j]),
              ModulateDerivative(modulation, leverage[j], leverage[i]),
              Modulate(modulation, leverage[i], leverage[j]), base_gradient.data());
      }
    }
  }
}

}  // namespace

void MarginalLikelihood::ExactGradients(const Eigen::VectorXd& leverage, bool want_leverage,
                                        bool want_hyper, LikelihoodEvaluation* result) const {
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
  if (is_sparse()) {
    inverse_subset = factorization_->SparseInverseSubset();
  } else {
    inverse_dense = static_cast<const DenseCholesky&>(*factorization_).Inverse();
  }
  const double* inverse_values = is_sparse() ? inverse_subset.valuePtr() : nullptr;
  Eigen::MatrixXd leverage_parts = Eigen::MatrixXd::Zero(want_leverage ? n : 0, threads);
  Eigen::MatrixXd hyper_parts = Eigen::MatrixXd::Zero(num_hyper, threads);
  const double noise = kernel().noise_variance();
  ForEachEntry(matrix_, modulation_, leverage, want_hyper, threads,
               [&](int t, int i, int j, int k, double b, double dmi, double dmj, double mod,
                   const double* base_gradient) {
                 const double inverse = inverse_values ? inverse_values[k] : inverse_dense(i, j);
                 const double w = 0.5 * alpha_.row(i).dot(alpha_.row(j)) - 0.5 * m * inverse;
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

void MarginalLikelihood::StochasticGradients(const Eigen::VectorXd& leverage, bool want_leverage,
                                             bool want_hyper, LikelihoodEvaluation* result) const {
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
  std::vector<Eigen::MatrixXd> trace_parts(threads);  // per thread: probes x n (leverage)
  std::vector<Eigen::MatrixXd> hyper_trace_parts(threads);  // per thread: probes x num_hyper
  for (int t = 0; t < threads; ++t) {
    trace_parts[t] = Eigen::MatrixXd::Zero(probes, want_leverage ? n : 0);
    hyper_trace_parts[t] = Eigen::MatrixXd::Zero(probes, num_hyper);
  }
  Eigen::MatrixXd leverage_data = Eigen::MatrixXd::Zero(want_leverage ? n : 0, threads);
  Eigen::MatrixXd hyper_data = Eigen::MatrixXd::Zero(num_hyper, threads);
  const double noise = kernel().noise_variance();
  ForEachEntry(
      matrix_, modulation_, leverage, want_hyper, threads,
      [&](int t, int i, int j, int, double b, double dmi, double dmj, double mod,
          const double* base_gradient) {
        const double w = 0.5 * alpha_.row(i).dot(alpha_.row(j));
        // q_p = (u_i z_j + u_j z_i)/2 for every probe.
        const Eigen::VectorXd q = 0.5 * (u.col(i).cwiseProduct(z.col(j)) +
                                         u.col(j).cwiseProduct(z.col(i)));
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
    for (int t = 1; t < threads; ++t) samples += parts[t];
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
}

}  // namespace levgp
