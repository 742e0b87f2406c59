// LeveragedGP's nearest-neighbour model (LikelihoodOptions::solver kVecchia): the robust fit of
// VecchiaFit, or PLM on the Vecchia likelihood, and prediction by neighbour kriging.
#include <chrono>
#include <string>
#include <vector>

#include "levgp/likelihood/vecchia_likelihood.h"
#include "levgp/model/leveraged_gp.h"
#include "levgp/optim/leverage_optimizer.h"
#include "levgp/optim/vecchia_fit.h"
#include "optim/progress_hooks.h"

namespace levgp {

bool LeveragedGP::FitVecchia(Summary* summary, const Eigen::VectorXd& initial_leverage,
                             std::chrono::steady_clock::time_point started) {
  const int n = static_cast<int>(inputs_.rows());
  const Eigen::MatrixXd centred = ScaledResiduals();
  summary->solver = ToString(SolverType::kVecchia);
  VecchiaFit::Options fit_options =
      VecchiaStepOptions(options_.robust_start, options_.hyperparameters.fit_options,
                         options_.Control(), options_.likelihood);
  fit_options.fit_hyperparameters = options_.hyperparameters.fit;
  fit_options.robust = options_.search.method == FitMethod::kBinary;
  Kernel kernel = kernel_;
  Eigen::VectorXd leverage;
  if (!VecchiaFit(fit_options)
           .Fit(inputs_, centred, options_.model.modulation, &kernel, &leverage, &summary->vecchia,
                groups_)) {
    summary->message = summary->vecchia.message;
    summary->cancelled = summary->vecchia.cancelled;
    return false;
  }
  summary->hyperparameters = summary->vecchia.hyperparameters;
  summary->final_log_marginal_likelihood = summary->vecchia.final_log_marginal_likelihood;
  if (options_.search.method == FitMethod::kProximal) {
    // The paper's PLM on every sample at the fitted kernel, with the exact leverage gradient.
    VecchiaOptions vecchia = fit_options.vecchia;
    if (!vecchia.should_stop) vecchia.should_stop = options_.should_stop;
    VecchiaLikelihood likelihood(inputs_, centred, kernel, options_.model.modulation, vecchia);
    LikelihoodObjective objective(&likelihood, groups_);
    // g = 1 is stationary: start from the plain fit's leave-one-out residuals (StartRule).
    Eigen::VectorXd scores;
    std::string why;
    if (options_.search.start == StartRule::kResidual &&
        !NeighbourResiduals(inputs_, centred, std::vector<char>(n, 1), kernel,
                            options_.model.modulation, fit_options.residual_neighbours,
                            options_.likelihood.threads, &scores, &why)) {
      summary->message = why;
      return false;
    }
    // One parameter per group (LikelihoodObjective ties them): its members' mean start.
    Eigen::VectorXd g = objective.GroupMeans(
        StartingLeverage(options_.search, options_.seed, scores, initial_leverage, n));
    LeverageOptimizer::Options optimizer = options_.search.proximal;
    if (!optimizer.should_stop) optimizer.should_stop = options_.should_stop;
    optimizer.progress = internal::IterationProgress(options_.callback);
    LeverageOptimizer::Summary plm;
    LeverageOptimizer(options_.search.penalty, optimizer).Minimize(&objective, &g, &plm);
    summary->optimizer.push_back(plm);
    if (!plm.IsSolutionUsable()) {
      summary->message = "PLM failed: " + plm.message;
      return false;
    }
    leverage = objective.Expand(g);
    summary->final_log_marginal_likelihood = plm.final_log_marginal_likelihood;
    summary->final_objective = plm.final_objective;
  }
  kernel_ = kernel;
  leverage_ = leverage;
  std::string error;
  if (!ConditionVecchia(&error)) {
    summary->message = error;
    return false;
  }
  summary->success = true;
  summary->message = summary->vecchia.message;
  summary->sparsity = SparsityLevel(leverage_);
  summary->seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  return true;
}

bool LeveragedGP::ConditionVecchia(std::string* error) {
  const Eigen::MatrixXd centred = ScaledResiduals();
  vecchia_ = std::make_unique<VecchiaPredictor>(
      inputs_, centred, leverage_, kernel_, options_.model.modulation,
      options_.likelihood.vecchia.prediction_neighbours, options_.likelihood.threads);
  return true;
}

bool LeveragedGP::PredictVecchia(const Eigen::MatrixXd& test_inputs, bool with_variance,
                                 Prediction* prediction, std::string* error) const {
  Eigen::MatrixXd mean;
  Eigen::VectorXd variance;
  std::string why;
  if (!vecchia_->Predict(test_inputs, {}, &mean, with_variance ? &variance : nullptr, &why,
                         options_.should_stop)) {
    if (error) *error = why;
    return false;
  }
  ToOutputUnits(test_inputs, mean, with_variance ? &variance : nullptr, prediction);
  return true;
}

}  // namespace levgp
