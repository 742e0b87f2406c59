#include "levgp/optim/vecchia_fit.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <sstream>

#include "kernels/parallel.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/likelihood/vecchia_predictor.h"

namespace levgp {
namespace {

double Median(std::vector<double> values) {
  if (values.empty()) return 0.0;
  const size_t half = values.size() / 2;
  std::nth_element(values.begin(), values.begin() + half, values.end());
  return values[half];
}

Eigen::MatrixXd Rows(const Eigen::MatrixXd& matrix, const std::vector<int>& rows) {
  Eigen::MatrixXd out(static_cast<Eigen::Index>(rows.size()), matrix.cols());
  for (size_t r = 0; r < rows.size(); ++r) out.row(static_cast<Eigen::Index>(r)) = matrix.row(rows[r]);
  return out;
}

}  // namespace

bool VecchiaFit::Options::IsValid(std::string* error) const {
  if (!vecchia.IsValid(error)) return false;
  if (residual_neighbours < 1) {
    *error = "residual_neighbours must be >= 1";
    return false;
  }
  if (!(flag_threshold > 0.0)) {
    *error = "flag_threshold must be positive";
    return false;
  }
  if (max_rounds < 1) {
    *error = "max_rounds must be >= 1";
    return false;
  }
  return true;
}

std::string VecchiaFit::Summary::BriefReport() const {
  std::ostringstream s;
  s << "Nearest-neighbour fit " << (success ? "succeeded" : "failed") << " (" << message << "): "
    << rounds.size() << " round(s), " << flagged << " flagged, "
    << (converged ? "flags stable" : "flags still changing") << ", LML "
    << final_log_marginal_likelihood << ", " << seconds << " s";
  return s.str();
}

bool NeighbourResiduals(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                        const std::vector<char>& inlier, const Kernel& kernel,
                        Modulation modulation, int neighbours, int threads, Eigen::VectorXd* z,
                        std::string* error) {
  const int n = static_cast<int>(inputs.rows());
  Eigen::VectorXd leverage(n);
  for (int i = 0; i < n; ++i) leverage[i] = inlier[i] ? 1.0 : 0.0;
  const VecchiaPredictor predictor(inputs, outputs, leverage, kernel, modulation, neighbours,
                                   threads);
  std::vector<int> self(n);
  for (int i = 0; i < n; ++i) self[i] = i;
  Eigen::MatrixXd mean;
  Eigen::VectorXd variance;
  if (!predictor.Predict(inputs, self, &mean, &variance, error)) return false;
  const Eigen::ArrayXd sd = (variance.array() + kernel.noise_variance()).sqrt();
  const Eigen::MatrixXd standardised = (outputs - mean).array().colwise() / sd;
  *z = (standardised.array().square().rowwise().sum() / static_cast<double>(outputs.cols())).sqrt();
  return true;
}

bool VecchiaFit::Fit(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                     Modulation modulation, Kernel* kernel, Eigen::VectorXd* leverage,
                     Summary* summary) const {
  const auto started = std::chrono::steady_clock::now();
  *summary = Summary();
  auto finish = [&](bool success, const std::string& message) {
    summary->success = success;
    summary->message = message;
    summary->seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
    return success;
  };
  std::string error;
  if (!options_.IsValid(&error)) return finish(false, "invalid options: " + error);
  const int n = static_cast<int>(inputs.rows());
  if (n < 2 || outputs.rows() != n) return finish(false, "need at least 2 samples, one output row each");
  const int threads = options_.vecchia.threads;
  VecchiaOptions vecchia = options_.vecchia;
  if (!vecchia.should_stop) vecchia.should_stop = options_.should_stop;
  HyperparameterFit::Options hyper = options_.hyperparameter_fit;
  if (!hyper.should_stop) hyper.should_stop = options_.should_stop;
  std::vector<char> inlier(n, 1);
  Kernel current = *kernel;
  for (int round = 0; round < options_.max_rounds; ++round) {
    if (internal::AsksToStop(options_.should_stop)) {
      summary->cancelled = true;
      return finish(false, kCancelledMessage);
    }
    std::vector<int> rows;
    for (int i = 0; i < n; ++i)
      if (inlier[i]) rows.push_back(i);
    const Eigen::MatrixXd x = Rows(inputs, rows), y = Rows(outputs, rows);
    VecchiaLikelihood likelihood(x, y, current, modulation, vecchia);
    const Eigen::VectorXd ones = Eigen::VectorXd::Ones(static_cast<Eigen::Index>(rows.size()));
    Round record;
    if (options_.fit_hyperparameters) {
      HyperparameterFit::Summary fit;
      if (!HyperparameterFit(hyper).Fit(&likelihood, ones, &current, &fit)) {
        summary->hyperparameters.push_back(fit);
        return finish(false, "hyperparameter fit failed: " + fit.message);
      }
      summary->hyperparameters.push_back(fit);
      if (fit.cancelled) {
        summary->cancelled = true;
        return finish(false, kCancelledMessage);
      }
      record.log_marginal_likelihood = fit.final_log_marginal_likelihood;
    } else {
      LikelihoodEvaluation evaluation;
      if (!likelihood.Evaluate(ones, false, false, &evaluation, &error))
        return finish(false, error);
      record.log_marginal_likelihood = evaluation.log_marginal_likelihood;
    }
    summary->final_log_marginal_likelihood = record.log_marginal_likelihood;
    if (!options_.robust) {
      summary->rounds.push_back(record);
      summary->converged = true;
      break;
    }
    Eigen::VectorXd z;
    if (!NeighbourResiduals(inputs, outputs, inlier, current, modulation,
                            options_.residual_neighbours, threads, &z, &error))
      return finish(false, error);
    std::vector<double> inlier_z;
    for (int i = 0; i < n; ++i)
      if (inlier[i]) inlier_z.push_back(z[i]);
    // z >= 0 here (a root mean square): its median is the MAD of a centred law.
    record.residual_scale = 1.4826 * Median(inlier_z);
    const double bound = options_.flag_threshold * std::max(record.residual_scale, 1e-300);
    for (int i = 0; i < n; ++i) {
      const char keep = z[i] <= bound ? 1 : 0;
      if (keep != inlier[i]) ++record.changed;
      inlier[i] = keep;
      if (!keep) ++record.flagged;
    }
    summary->rounds.push_back(record);
    if (record.changed == 0) {
      summary->converged = true;
      break;
    }
  }
  *kernel = current;
  leverage->resize(n);
  int flagged = 0;
  for (int i = 0; i < n; ++i) {
    (*leverage)[i] = inlier[i] ? 1.0 : 0.0;
    flagged += inlier[i] ? 0 : 1;
  }
  summary->flagged = flagged;
  return finish(true, summary->converged ? "flags stable" : "max_rounds reached");
}

}  // namespace levgp
