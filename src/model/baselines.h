// Private pieces of the experiments' baselines (docs/baselines.md): a plain GP helper shared by the
// learners, the factories of the non-leverage baselines, and the closed forms that tests check.
// Defined in src/model/baselines/, one learner per file.
#ifndef LEVGP_SRC_MODEL_BASELINES_H_
#define LEVGP_SRC_MODEL_BASELINES_H_

#include <Eigen/Core>
#include <memory>
#include <string>

#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/model/learner.h"
#include "levgp/model/leveraged_gp.h"

namespace levgp {
namespace internal {

/// Per-output median, the same rule as LeveragedGP (upper median for even n).
Eigen::RowVectorXd MedianOffset(const Eigen::MatrixXd& outputs);

/// Checks what every learner needs: matching rows, finite values, at least one sample and column.
bool CheckTrainingData(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                       std::string* error);

/// Every learner's starting kernel when it fits hyperparameters: InitialKernel of options.kernel,
/// with one ARD scale of 1 per input column when options.ard.
Kernel LearnerStartKernel(const LearnerOptions& options, const Eigen::MatrixXd& inputs,
                          const Eigen::MatrixXd& outputs);

/// The likelihood options every learner's GPs take from its LearnerOptions: threads, seed and the
/// full-scale model.
LikelihoodOptions LearnerLikelihoodOptions(const LearnerOptions& options);

/// A zero-mean GP (all leverages 1) on median-centred outputs, hyperparameters fitted by
/// HyperparameterFit at g = 1 when options.fit_hyperparameters (from `warm_start` if given, else
/// InitialKernel), otherwise options.hyperparameters as given.
class PlainGp {
 public:
  bool Fit(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
           const LearnerOptions& options, const Kernel* warm_start, std::string* error);
  /// Mean with the offset added back, and the noisy predictive variance (n* x m).
  bool Predict(const Eigen::MatrixXd& test_inputs, Eigen::MatrixXd* mean,
               Eigen::MatrixXd* noisy_variance, std::string* error) const;
  /// Leave-one-out standardised residuals (n x m) of the training samples (R&W Eq. 5.12).
  bool LeaveOneOut(Eigen::MatrixXd* standardized, std::string* error);
  const Kernel& kernel() const { return gp_->kernel(); }
  const Eigen::RowVectorXd& offset() const { return offset_; }
  bool is_fitted() const { return gp_ != nullptr; }

 private:
  std::unique_ptr<MarginalLikelihood> likelihood_;
  std::unique_ptr<LeveragedGP> gp_;
  Eigen::RowVectorXd offset_;
  /// Per-output scales (OutputScales, robust): the likelihood holds the centred outputs over them.
  Eigen::RowVectorXd scale_;
};

/// Relevance pursuit, one sample: the extra noise variance rho_i >= 0 that maximises the marginal
/// likelihood with every other rho held, and the log-likelihood gain over the current rho_i.
/// log p(Y) = log p(Y_-i) + sum_o log N(y_io; mu_io, v_i + rho_i), where the leave-one-out mean
/// mu_i and variance v_i (noise w2 included, rho_i excluded) do not depend on rho_i. So
///   rho_i* = max(0, mean_o r_io^2 - v_i),   r_io = alpha_io / [K^-1]_ii,  v_i = 1/[K^-1]_ii -
///   rho_i.
struct ExtraNoiseOptimum {
  double rho = 0.0;
  double gain = 0.0;
};
ExtraNoiseOptimum OptimalExtraNoise(const Eigen::MatrixXd& kernel_inverse,
                                    const Eigen::MatrixXd& alpha, int sample, double current_rho);

/// Student-t log density log t_nu(r; 0, scale2) (scale2 = sigma^2, not the variance).
double StudentTLogDensity(double residual, double dof, double scale2);

std::unique_ptr<Learner> MakeKnnLearner(const LearnerOptions& options);
std::unique_ptr<Learner> MakeStudentTLearner(const LearnerOptions& options);
std::unique_ptr<Learner> MakeTrimmingLearner(const LearnerOptions& options);
std::unique_ptr<Learner> MakeRelevancePursuitLearner(const LearnerOptions& options);

/// The largest n the dense-only baselines (LfD-RGP, RRP) accept.
constexpr int kMaxDenseBaselineSamples = 5000;

}  // namespace internal
}  // namespace levgp

#endif  // LEVGP_SRC_MODEL_BASELINES_H_
