// RRP: relevance pursuit (Ament et al. 2024), per-sample extra noise on a greedy support
// (docs/baselines.md).
#include <algorithm>
#include <cmath>
#include <vector>

#include "levgp/linalg/dense_cholesky.h"
#include "levgp/optim/hyperparameter_fit.h"
#include "model/baselines.h"
#include "model/baselines/common.h"
#include "optim/subsample.h"

namespace levgp {
namespace internal {
namespace {

constexpr double kLogTwoPi = 1.8378770664093453;

// K^-1, alpha = K^-1 Y and log|K| of K = K0 + diag(rho), kept current by Sherman-Morrison updates.
class NoiseState {
 public:
  bool Reset(const Eigen::MatrixXd& K0, const Eigen::MatrixXd& Y, const Eigen::VectorXd& rho,
             std::string* error) {
    Eigen::MatrixXd K = K0;
    K.diagonal() += rho;
    DenseCholesky cholesky;
    if (!FactorizeDenseWithJitter(K, &cholesky, error)) return false;
    inverse_ = cholesky.Inverse();
    alpha_ = cholesky.Solve(Y);
    log_det_ = cholesky.LogDeterminant();
    rho_ = rho;
    Y_ = &Y;
    return true;
  }
  // rho_j <- value: K changes by delta e_j e_j^T.
  void Set(int j, double value) {
    const double delta = value - rho_[j];
    if (delta == 0.0) return;
    const double denominator = 1.0 + delta * inverse_(j, j);
    const double c = delta / denominator;
    const Eigen::VectorXd u = inverse_.col(j);
    const Eigen::RowVectorXd alpha_j = alpha_.row(j);
    inverse_.noalias() -= c * u * u.transpose();
    alpha_.noalias() -= c * u * alpha_j;
    log_det_ += std::log(denominator);
    rho_[j] = value;
  }
  double LogMarginalLikelihood() const {
    const double n = static_cast<double>(alpha_.rows()), m = static_cast<double>(alpha_.cols());
    return -0.5 * Y_->cwiseProduct(alpha_).sum() - 0.5 * m * log_det_ - 0.5 * n * m * kLogTwoPi;
  }
  ExtraNoiseOptimum Optimum(int j) const { return OptimalExtraNoise(inverse_, alpha_, j, rho_[j]); }
  const Eigen::VectorXd& rho() const { return rho_; }
  const Eigen::MatrixXd& alpha() const { return alpha_; }

 private:
  Eigen::MatrixXd inverse_;
  Eigen::MatrixXd alpha_;
  double log_det_ = 0.0;
  Eigen::VectorXd rho_;
  const Eigen::MatrixXd* Y_ = nullptr;
};

// Coordinate-wise closed-form re-optimisation of rho on the support, a few sweeps.
void Sweep(const std::vector<int>& support, int max_sweeps, NoiseState* state) {
  for (int sweep = 0; sweep < max_sweeps; ++sweep) {
    bool changed = false;
    for (int j : support) {
      const ExtraNoiseOptimum best = state->Optimum(j);
      const double old = state->rho()[j];
      if (std::abs(best.rho - old) > 1e-6 * (best.rho + old) + 1e-300) {
        state->Set(j, best.rho);
        changed = true;
      }
    }
    if (!changed) break;
  }
}

class RelevancePursuitLearner : public Learner {
 public:
  explicit RelevancePursuitLearner(const LearnerOptions& options)
      : options_(options), kernel_(options.hyperparameters) {}
  std::string name() const override { return "RRP"; }

  bool Fit(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
           const std::vector<int>& /*groups*/, std::string* error) override {
    fitted_ = false;
    if (!StartFromPlainGp("RRP", inputs, outputs, options_, &kernel_, &offset_, error))
      return false;
    const int n = static_cast<int>(inputs.rows());
    inputs_ = inputs;
    centred_ = outputs.rowwise() - offset_;
    Eigen::MatrixXd K0 = KernelWithNoise();
    Eigen::VectorXd rho;
    if (!SelectSupport(K0, &rho, error)) return false;
    // Hyperparameters: refitted on the complement of S (the rho -> infinity limit of "rho fixed":
    // the library's HyperparameterFit has no per-sample noise), then S is selected again at the new
    // kernel, until S repeats (at most kMaxRounds refits). One refit alone is not enough with many
    // outliers: the plain-GP start absorbs them into a large noise and hides most of them.
    constexpr int kMaxRounds = 3;
    for (int round = 0; options_.fit_hyperparameters && round < kMaxRounds; ++round) {
      std::vector<int> inliers;
      for (int i = 0; i < n; ++i)
        if (rho[i] == 0.0) inliers.push_back(i);
      if (static_cast<int>(inliers.size()) == n) break;
      Kernel refit = kernel_;
      MarginalLikelihood likelihood(SelectRows(inputs, inliers), SelectRows(centred_, inliers),
                                    kernel_, Modulation::kSmooth,
                                    LearnerLikelihoodOptions(options_));
      HyperparameterFit::Summary summary;
      if (!HyperparameterFit().Fit(&likelihood, Eigen::VectorXd::Ones(inliers.size()), &refit,
                                   &summary))
        return Fail(error, "RRP hyperparameter refit: " + summary.message);
      kernel_ = refit;
      K0 = KernelWithNoise();
      Eigen::VectorXd next;
      if (!SelectSupport(K0, &next, error)) return false;
      const bool same = ((next.array() > 0.0) == (rho.array() > 0.0)).all();
      rho = next;
      if (same) break;
    }
    NoiseState state;
    if (!state.Reset(K0, centred_, rho, error)) return false;
    rho_ = rho;
    alpha_ = state.alpha();
    log_marginal_likelihood_ = state.LogMarginalLikelihood();
    fitted_ = true;
    return true;
  }

  bool Predict(const Eigen::MatrixXd& test_inputs, Eigen::MatrixXd* mean,
               std::string* error) const override {
    return KernelMean(fitted_, kernel_, inputs_, alpha_, offset_, test_inputs, mean, error);
  }

  Eigen::VectorXd leverage() const override {
    return (rho_.array() > 0.0)
        .select(Eigen::VectorXd::Zero(rho_.size()), Eigen::VectorXd::Ones(rho_.size()));
  }

 private:
  Eigen::MatrixXd KernelWithNoise() const {
    Eigen::MatrixXd K0 = BaseMatrix(kernel_, inputs_, options_.threads);
    K0.diagonal().array() += kernel_.noise_variance();
    return K0;
  }

  // Forward greedy path at the kernel K0 (noise included): add the sample with the largest exact
  // gain of its optimal rho, re-optimise rho on S by closed-form coordinate sweeps, and record the
  // penalised likelihood L(S) - |S| 1/2 log(n m) (BIC: one extra parameter per sample in S). The
  // path stops kPatience steps after its best point or at |S| = n/2; *rho gets its best point.
  bool SelectSupport(const Eigen::MatrixXd& K0, Eigen::VectorXd* rho, std::string* error) const {
    const int n = static_cast<int>(K0.rows());
    const double penalty = 0.5 * std::log(static_cast<double>(n) * centred_.cols());
    const int cap = n / 2;
    NoiseState state;
    if (!state.Reset(K0, centred_, Eigen::VectorXd::Zero(n), error)) return false;
    std::vector<int> support;
    std::vector<bool> in_support(n, false);
    double best_objective = state.LogMarginalLikelihood();
    *rho = state.rho();
    int since_best = 0;
    constexpr int kPatience = 5;
    while (static_cast<int>(support.size()) < cap && since_best < kPatience) {
      int chosen = -1;
      ExtraNoiseOptimum chosen_optimum;
      for (int i = 0; i < n; ++i) {
        if (in_support[i]) continue;
        const ExtraNoiseOptimum optimum = state.Optimum(i);
        if (optimum.gain > chosen_optimum.gain) {
          chosen = i;
          chosen_optimum = optimum;
        }
      }
      if (chosen < 0) break;  // No sample gains from extra noise.
      state.Set(chosen, chosen_optimum.rho);
      support.push_back(chosen);
      in_support[chosen] = true;
      Sweep(support, 5, &state);
      // Refresh against drift of the rank-one updates.
      if (support.size() % 25 == 0 && !state.Reset(K0, centred_, state.rho(), error)) return false;
      const double objective =
          state.LogMarginalLikelihood() - penalty * static_cast<double>(support.size());
      if (objective > best_objective) {
        best_objective = objective;
        *rho = state.rho();
        since_best = 0;
      } else {
        ++since_best;
      }
    }
    return true;
  }

  LearnerOptions options_;
  Kernel kernel_;
  bool fitted_ = false;
  Eigen::MatrixXd inputs_;
  Eigen::MatrixXd centred_;
  Eigen::RowVectorXd offset_;
  Eigen::VectorXd rho_;
  Eigen::MatrixXd alpha_;
  double log_marginal_likelihood_ = 0.0;
};

}  // namespace

ExtraNoiseOptimum OptimalExtraNoise(const Eigen::MatrixXd& kernel_inverse,
                                    const Eigen::MatrixXd& alpha, int sample, double current_rho) {
  const double precision = kernel_inverse(sample, sample);
  const double m = static_cast<double>(alpha.cols());
  // Mean over outputs of the squared leave-one-out residual, and the LOO variance without rho_i.
  const double residual2 = alpha.row(sample).squaredNorm() / (precision * precision) / m;
  const double variance = std::max(1.0 / precision - current_rho, 1e-300);
  ExtraNoiseOptimum optimum;
  optimum.rho = std::max(0.0, residual2 - variance);
  // m * [-1/2 residual2 / s - 1/2 log s] at s = variance + rho, new minus current.
  auto term = [&](double rho) {
    const double s = variance + rho;
    return -0.5 * m * (residual2 / s + std::log(s));
  };
  optimum.gain = term(optimum.rho) - term(current_rho);
  return optimum;
}

std::unique_ptr<Learner> MakeRelevancePursuitLearner(const LearnerOptions& options) {
  return std::make_unique<RelevancePursuitLearner>(options);
}

}  // namespace internal
}  // namespace levgp
