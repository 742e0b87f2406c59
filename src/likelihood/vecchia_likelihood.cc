#include "levgp/likelihood/vecchia_likelihood.h"

#include <omp.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <vector>

#include "kernels/parallel.h"
#include "levgp/likelihood/marginal_likelihood.h"

namespace levgp {
namespace {

constexpr double kLogTwoPi = 1.8378770664093454836;
// Samples between polls of should_stop, and the block of the static schedule.
constexpr int kBlock = 512;

// One thread's reusable matrices and its partial sums.
struct Scratch {
  // sigma: the local covariance, then its Cholesky factor in place; base and distance: k_psd and
  // r of each pair (lower triangle).
  Eigen::MatrixXd sigma, base, distance, z, a;
  Eigen::VectorXd u;
  std::vector<int> set;
  double log_likelihood = 0.0;
  Eigen::VectorXd leverage_gradient;
  Eigen::VectorXd hyper_gradient;
  int failed_sample = -1;
  std::vector<double> pair_gradient, difference;
  Eigen::VectorXd weighted_a;
  Eigen::RowVectorXd r;
};

// log p(y_i | y_N) of one sample and its neighbours (the top of vecchia_likelihood.h), added to
// the thread's sums in *s, with the requested gradients. A local covariance that is not positive
// definite sets s->failed_sample.
struct LocalConditional {
  const Kernel& kernel;
  const Eigen::MatrixXd& scaled;  // d x n, in the kernel's units
  const Eigen::MatrixXd& outputs;
  const ModulationTable& table;
  bool unit_leverage;
  bool want_leverage_gradient;
  bool want_hyper_gradient;

  void Add(const int* neighbours, int count, int sample, Scratch* scratch) const {
    Scratch& s = *scratch;
    const int d = static_cast<int>(scaled.rows());
    const int m = static_cast<int>(outputs.cols());
    const int num_hyper = kernel.NumHyperparameters();
    const double noise = kernel.noise_variance();
    const double signal = kernel.signal_variance();
    // S: the neighbours, then the sample itself.
    const int t = count + 1;
    std::vector<double>& pair_gradient = s.pair_gradient;
    std::vector<double>& difference = s.difference;
    Eigen::VectorXd& weighted_a = s.weighted_a;
    Eigen::RowVectorXd& r = s.r;
    s.set.assign(neighbours, neighbours + count);
    s.set.push_back(sample);
    s.sigma.resize(t, t);
    s.base.resize(t, t);
    s.distance.resize(t, t);
    for (int b = 0; b < t; ++b) {
      const double* xb = scaled.col(s.set[b]).data();
      s.base(b, b) = signal * kernel.Profile(0.0, d);
      s.distance(b, b) = 0.0;
      s.sigma(b, b) = s.base(b, b) + noise;
      for (int a = b + 1; a < t; ++a) {
        const double* xa = scaled.col(s.set[a]).data();
        double s2 = 0.0;
        for (int k = 0; k < d; ++k) s2 += (xa[k] - xb[k]) * (xa[k] - xb[k]);
        const double distance = std::sqrt(s2);
        const double value = signal * kernel.Profile(distance, d);
        s.distance(a, b) = distance;
        s.base(a, b) = value;
        s.sigma(a, b) = unit_leverage ? value : table.Value(s.set[a], s.set[b]) * value;
      }
    }
    // In place: the lower triangle of sigma becomes L.
    Eigen::LLT<Eigen::Ref<Eigen::MatrixXd>> factor(s.sigma);
    if (factor.info() != Eigen::Success) {
      s.failed_sample = sample;
      return;
    }
    const auto L = s.sigma.triangularView<Eigen::Lower>();
    s.z.resize(t, m);
    for (int a = 0; a < t; ++a) s.z.row(a) = outputs.row(s.set[a]);
    // z = L^-1 y_S; the last row is r / sqrt(v).
    L.solveInPlace(s.z);
    const double root_v = s.sigma(count, count);
    if (!(root_v > 0.0) || !std::isfinite(root_v)) {
      s.failed_sample = sample;
      return;
    }
    s.log_likelihood +=
        -0.5 * m * kLogTwoPi - m * std::log(root_v) - 0.5 * s.z.row(count).squaredNorm();
    if (!want_leverage_gradient && !want_hyper_gradient) return;
    const double v = root_v * root_v;
    // u = [-b; 1], b = L_N^-T l; a_o = L_N^-T z_N,o (padded with 0).
    s.u.resize(t);
    s.a.setZero(t, m);
    if (count > 0) {
      const auto L_N =
          s.sigma.topLeftCorner(count, count).triangularView<Eigen::Lower>().transpose();
      s.u.head(count) = -s.sigma.row(count).head(count).transpose();
      L_N.solveInPlace(s.u.head(count));
      s.a.topRows(count) = s.z.topRows(count);
      L_N.solveInPlace(s.a.topRows(count));
    }
    s.u[count] = 1.0;
    r = s.z.row(count) * root_v;
    // W = w u^T + u w^T + c u u^T with w = sum_o (r_o / v) a_o, c = sum_o r_o^2 / v^2 - m / v;
    // its entries are formed where they are used.
    weighted_a.noalias() = s.a * (r.transpose() / v);
    const double c = r.squaredNorm() / (v * v) - m / v;
    auto W = [&](int a, int b) {
      return weighted_a[a] * s.u[b] + s.u[a] * weighted_a[b] + c * s.u[a] * s.u[b];
    };
    if (want_hyper_gradient) {
      double trace = 0.0;
      for (int b = 0; b < t; ++b) {
        const double* xb = scaled.col(s.set[b]).data();
        const double w_bb = W(b, b);
        trace += w_bb;
        // The diagonal: r = 0, only g2's derivative (the value itself).
        s.hyper_gradient[0] += 0.5 * w_bb * s.base(b, b);
        for (int a = b + 1; a < t; ++a) {
          const double* xa = scaled.col(s.set[a]).data();
          for (int k = 0; k < d; ++k) difference[k] = xa[k] - xb[k];
          kernel.GradientAtScaledDifference(difference.data(), s.distance(a, b), d, s.base(a, b),
                                            pair_gradient.data());
          // Off the diagonal the pair counts twice (W and Sigma symmetric), times the 1/2.
          const double weight = unit_leverage ? W(a, b) : W(a, b) * table.Value(s.set[a], s.set[b]);
          for (int h = 0; h + 1 < num_hyper; ++h) s.hyper_gradient[h] += weight * pair_gradient[h];
        }
      }
      s.hyper_gradient[num_hyper - 1] += 0.5 * noise * trace;
    }
    if (want_leverage_gradient) {
      for (int a = 0; a < t; ++a) {
        double sum = 0.0;
        for (int b = 0; b < t; ++b) {
          if (b == a) continue;
          const double base = a > b ? s.base(a, b) : s.base(b, a);
          sum += W(a, b) * table.Derivative(s.set[a], s.set[b]) * base;
        }
        s.leverage_gradient[s.set[a]] += sum;
      }
    }
  }
};

}  // namespace

bool VecchiaOptions::IsValid(std::string* error) const {
  if (neighbours < 0) {
    *error = "neighbours must be >= 0";
    return false;
  }
  if (prediction_neighbours < 1) {
    *error = "prediction_neighbours must be >= 1";
    return false;
  }
  if (threads < 0) {
    *error = "threads must be >= 0";
    return false;
  }
  return true;
}

VecchiaLikelihood::VecchiaLikelihood(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                                     const Kernel& kernel, Modulation modulation,
                                     const VecchiaOptions& options)
    : inputs_(inputs),
      points_(inputs.transpose()),
      outputs_(outputs),
      kernel_(kernel),
      modulation_(modulation),
      options_(options) {
  Reorder();
}

void VecchiaLikelihood::Reorder() {
  const Eigen::MatrixXd scaled = ScaledInputs(inputs_, kernel_);
  sets_ = NearestPreviousNeighbours(scaled, OrderSamples(scaled, options_.ordering, options_.seed),
                                    options_.neighbours, options_.threads);
}

bool VecchiaLikelihood::SetKernel(const Kernel& kernel, std::string* error) {
  std::string why;
  if (!kernel.IsValid(static_cast<int>(inputs_.cols()), &why)) {
    if (error) *error = why;
    return false;
  }
  kernel_ = kernel;
  return true;
}

bool VecchiaLikelihood::StopRequested() const { return internal::AsksToStop(options_.should_stop); }

bool VecchiaLikelihood::Evaluate(const Eigen::VectorXd& leverage, bool want_leverage_gradient,
                                 bool want_hyper_gradient, LikelihoodEvaluation* result,
                                 std::string* error) {
  *result = LikelihoodEvaluation();
  const int n = num_samples();
  const int d = static_cast<int>(inputs_.cols());
  const int num_hyper = kernel_.NumHyperparameters();
  std::string why;
  if (leverage.size() != n) {
    *error = "leverage has " + std::to_string(leverage.size()) + " entries for " +
             std::to_string(n) + " samples";
    return false;
  }
  if (outputs_.rows() != n) {
    *error = "outputs and inputs have different numbers of rows";
    return false;
  }
  if (!options_.IsValid(&why) || !kernel_.IsValid(d, &why)) {
    *error = why;
    return false;
  }
  ++evaluations_;
  const ModulationTable table(modulation_, leverage);
  // The points in the kernel's units, d x n: r is a plain Euclidean distance there.
  const Eigen::MatrixXd scaled = (ScaledInputs(inputs_, kernel_) / kernel_.Length()).transpose();
  // Every leverage 1 (a hyperparameter fit of the inliers): M = 1 and dM = 0 everywhere.
  const LocalConditional conditional{kernel_,
                                     scaled,
                                     outputs_,
                                     table,
                                     (leverage.array() == 1.0).all(),
                                     want_leverage_gradient,
                                     want_hyper_gradient};
  const double max_set = static_cast<double>(options_.neighbours) + 1.0;
  const int team = internal::ThreadCount(options_.threads, n * max_set * max_set * max_set);
  std::vector<Scratch> scratch(team);
  internal::ParallelStop stop([this] { return StopRequested(); });
  const int blocks = (n + kBlock - 1) / kBlock;
#pragma omp parallel num_threads(team)
  {
    Scratch& s = scratch[omp_get_thread_num()];
    if (want_leverage_gradient) s.leverage_gradient = Eigen::VectorXd::Zero(n);
    if (want_hyper_gradient) s.hyper_gradient = Eigen::VectorXd::Zero(num_hyper);
    s.pair_gradient.resize(std::max(1, num_hyper - 1));
    s.difference.resize(d);
#pragma omp for schedule(static, 1)
    for (int block = 0; block < blocks; ++block) {
      if (stop() || s.failed_sample >= 0) continue;
      const int end = std::min(n, (block + 1) * kBlock);
      for (int p = block * kBlock; p < end && s.failed_sample < 0; ++p) {
        conditional.Add(sets_.begin(p), sets_.size(p), sets_.order[p], &s);
      }
    }
  }
  if (stop.stopped()) {
    *error = kCancelledMessage;
    return false;
  }
  double total = 0.0;
  for (const Scratch& s : scratch) {
    if (s.failed_sample >= 0) {
      *error = "the local covariance of sample " + std::to_string(s.failed_sample) +
               " and its neighbours is not positive definite (noise variance " +
               std::to_string(kernel_.noise_variance()) + ")";
      return false;
    }
    total += s.log_likelihood;
  }
  if (!std::isfinite(total)) {
    *error = "the nearest-neighbour likelihood is not finite";
    return false;
  }
  result->log_marginal_likelihood = total;
  if (want_leverage_gradient) {
    result->leverage_gradient = Eigen::VectorXd::Zero(n);
    for (const Scratch& s : scratch)
      if (s.leverage_gradient.size() == n) result->leverage_gradient += s.leverage_gradient;
  }
  if (want_hyper_gradient) {
    result->log_hyper_gradient = Eigen::VectorXd::Zero(num_hyper);
    for (const Scratch& s : scratch)
      if (s.hyper_gradient.size() == num_hyper) result->log_hyper_gradient += s.hyper_gradient;
  }
  return true;
}

}  // namespace levgp
