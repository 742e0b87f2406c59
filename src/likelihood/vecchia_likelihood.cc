#include "levgp/likelihood/vecchia_likelihood.h"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <exception>
#include <limits>
#include <vector>

#include <Eigen/Cholesky>

#include "kernels/parallel.h"
#include "levgp/likelihood/marginal_likelihood.h"

namespace levgp {
namespace {

constexpr double kLogTwoPi = 1.8378770664093454836;
// Samples between polls of should_stop, and the block of the static schedule.
constexpr int kBlock = 512;

// One thread's reusable matrices and its partial sums.
struct Scratch {
  Eigen::MatrixXd sigma, base, y, z, a, w, kernel_gradient;
  Eigen::VectorXd u;
  std::vector<int> set;
  double log_likelihood = 0.0;
  Eigen::VectorXd leverage_gradient;
  Eigen::VectorXd hyper_gradient;
  int failed_sample = -1;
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
  const int m = static_cast<int>(outputs_.cols());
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
  const bool want_gradient = want_leverage_gradient || want_hyper_gradient;
  const ModulationTable table(modulation_, leverage);
  const double noise = kernel_.noise_variance();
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
    std::vector<double> pair_gradient(std::max(1, num_hyper - 1));
#pragma omp for schedule(static, 1)
    for (int block = 0; block < blocks; ++block) {
      if (stop() || s.failed_sample >= 0) continue;
      const int end = std::min(n, (block + 1) * kBlock);
      for (int p = block * kBlock; p < end && s.failed_sample < 0; ++p) {
        // S: the neighbours, then the sample itself.
        const int count = sets_.size(p);
        const int t = count + 1;
        s.set.assign(sets_.begin(p), sets_.begin(p) + count);
        s.set.push_back(sets_.order[p]);
        s.sigma.resize(t, t);
        s.base.resize(t, t);
        for (int b = 0; b < t; ++b) {
          const double* xb = points_.col(s.set[b]).data();
          for (int a = b; a < t; ++a) {
            const double value = kernel_.Evaluate(points_.col(s.set[a]).data(), xb, d);
            s.base(a, b) = s.base(b, a) = value;
            const double entry = a == b ? value + noise : table.Value(s.set[a], s.set[b]) * value;
            s.sigma(a, b) = s.sigma(b, a) = entry;
          }
        }
        const Eigen::LLT<Eigen::MatrixXd> factor(s.sigma);
        if (factor.info() != Eigen::Success) {
          s.failed_sample = s.set.back();
          break;
        }
        const Eigen::MatrixXd& L = factor.matrixLLT();
        s.y.resize(t, m);
        for (int a = 0; a < t; ++a) s.y.row(a) = outputs_.row(s.set[a]);
        // z = L^-1 y_S; the last row is r / sqrt(v).
        s.z = factor.matrixL().solve(s.y);
        const double root_v = L(count, count);
        if (!(root_v > 0.0) || !std::isfinite(root_v)) {
          s.failed_sample = s.set.back();
          break;
        }
        s.log_likelihood += -0.5 * m * kLogTwoPi - m * std::log(root_v) -
                            0.5 * s.z.row(count).squaredNorm();
        if (!want_gradient) continue;
        const double v = root_v * root_v;
        // u = [-b; 1], b = L_N^-T l; a_o = L_N^-T z_N,o (padded with 0).
        s.u.resize(t);
        s.a.setZero(t, m);
        if (count > 0) {
          const auto L_N = L.topLeftCorner(count, count).triangularView<Eigen::Lower>();
          s.u.head(count) = -L_N.transpose().solve(L.row(count).head(count).transpose());
          s.a.topRows(count) = L_N.transpose().solve(s.z.topRows(count));
        }
        s.u[count] = 1.0;
        Eigen::RowVectorXd r = s.z.row(count) * root_v;
        // W = sum_o (r_o / v)(a_o u^T + u a_o^T) + (sum_o r_o^2 / v^2 - m / v) u u^T.
        const Eigen::VectorXd weighted_a = s.a * (r.transpose() / v);
        s.w = weighted_a * s.u.transpose();
        s.w += s.w.transpose().eval();
        s.w.noalias() += (r.squaredNorm() / (v * v) - m / v) * (s.u * s.u.transpose());
        if (want_hyper_gradient) {
          for (int b = 0; b < t; ++b) {
            const double* xb = points_.col(s.set[b]).data();
            for (int a = b; a < t; ++a) {
              kernel_.GradientGivenValue(points_.col(s.set[a]).data(), xb, d, s.base(a, b),
                                         pair_gradient.data());
              // Off the diagonal the pair counts twice (W and Sigma symmetric), times the 1/2.
              const double weight =
                  a == b ? 0.5 * s.w(a, a) : s.w(a, b) * table.Value(s.set[a], s.set[b]);
              for (int h = 0; h + 1 < num_hyper; ++h) s.hyper_gradient[h] += weight * pair_gradient[h];
            }
          }
          s.hyper_gradient[num_hyper - 1] += 0.5 * noise * s.w.trace();
        }
        if (want_leverage_gradient) {
          for (int a = 0; a < t; ++a) {
            double sum = 0.0;
            for (int b = 0; b < t; ++b) {
              if (b == a) continue;
              sum += s.w(a, b) * table.Derivative(s.set[a], s.set[b]) * s.base(a, b);
            }
            s.leverage_gradient[s.set[a]] += sum;
          }
        }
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
               std::to_string(noise) + ")";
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
