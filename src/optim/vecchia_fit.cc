#include "levgp/optim/vecchia_fit.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <random>
#include <sstream>

#include "kernels/parallel.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/kernels/neighbor_search.h"
#include "levgp/likelihood/vecchia_predictor.h"
#include "levgp/optim/robust_start.h"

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

// The local spread of each sample's z: the median z of its `neighbours` nearest inliers (itself
// excluded) over 0.674, the median of |N(0, 1)|. Zeros without neighbours to ask.
Eigen::VectorXd LocalScale(const Eigen::MatrixXd& inputs, const Kernel& kernel,
                           const std::vector<char>& inlier, const Eigen::VectorXd& z,
                           int neighbours, int threads) {
  const int n = static_cast<int>(inputs.rows());
  Eigen::VectorXd local = Eigen::VectorXd::Zero(n);
  std::vector<int> rows;
  for (int i = 0; i < n; ++i)
    if (inlier[i]) rows.push_back(i);
  if (neighbours <= 0 || static_cast<int>(rows.size()) <= neighbours) return local;
  const Eigen::MatrixXd scaled = ScaledInputs(inputs, kernel);
  const RadiusSearch tree(Rows(scaled, rows));
  constexpr int kBatch = 16384;
  for (int begin = 0; begin < n; begin += kBatch) {
    const int count = std::min(kBatch, n - begin);
    const Eigen::MatrixXi nearest = tree.NearestTo(scaled.middleRows(begin, count), neighbours + 1,
                                                   threads);
#pragma omp parallel for schedule(static) num_threads(internal::ThreadCount(threads, 50.0 * count * neighbours))
    for (int r = 0; r < count; ++r) {
      std::vector<double> values;
      values.reserve(neighbours);
      for (int e = 0; e < nearest.cols() && static_cast<int>(values.size()) < neighbours; ++e) {
        const int row = rows[nearest(r, e)];
        if (row != begin + r) values.push_back(z[row]);
      }
      local[begin + r] = Median(values) / 0.6744897501960817;
    }
  }
  return local;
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

std::vector<char> CrossValidationBlocks(const Eigen::MatrixXd& scaled_inputs,
                                        const std::vector<char>& inlier, int blocks, double side,
                                        std::uint64_t seed) {
  const int n = static_cast<int>(scaled_inputs.rows());
  std::vector<char> held_out(n, 0);
  std::vector<int> candidates;
  for (int i = 0; i < n; ++i)
    if (inlier[i]) candidates.push_back(i);
  if (candidates.empty() || blocks <= 0) return held_out;
  const Eigen::RowVectorXd extent =
      scaled_inputs.colwise().maxCoeff() - scaled_inputs.colwise().minCoeff();
  const double half = 0.5 * side * extent.norm();
  std::mt19937_64 engine(seed);
  for (int b = 0; b < blocks; ++b) {
    const int centre = candidates[engine() % candidates.size()];
    for (int i = 0; i < n; ++i) {
      if (!inlier[i]) continue;
      if (((scaled_inputs.row(i) - scaled_inputs.row(centre)).array().abs() < half).all())
        held_out[i] = 1;
    }
  }
  return held_out;
}

bool BlockedScore(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                  const std::vector<char>& inlier, const std::vector<char>& held_out,
                  const Kernel& kernel, Modulation modulation, int neighbours, int threads,
                  double* crps, double* rmse, std::string* error) {
  const int n = static_cast<int>(inputs.rows());
  Eigen::VectorXd leverage(n);
  std::vector<int> rows;
  for (int i = 0; i < n; ++i) {
    leverage[i] = inlier[i] && !held_out[i] ? 1.0 : 0.0;
    if (inlier[i] && held_out[i]) rows.push_back(i);
  }
  *crps = *rmse = 0.0;
  if (rows.empty()) return true;
  const VecchiaPredictor predictor(inputs, outputs, leverage, kernel, modulation, neighbours,
                                   threads);
  const Eigen::MatrixXd test = Rows(inputs, rows), truth = Rows(outputs, rows);
  Eigen::MatrixXd mean;
  Eigen::VectorXd variance;
  if (!predictor.Predict(test, {}, &mean, &variance, error)) return false;
  // CRPS of N(mu, s^2) at y: s [z (2 Phi(z) - 1) + 2 phi(z) - 1 / sqrt(pi)], z = (y - mu) / s.
  double crps_sum = 0.0, square_sum = 0.0;
  const double inv_sqrt_pi = 0.56418958354775628695;
  for (int r = 0; r < static_cast<int>(rows.size()); ++r) {
    const double sd = std::sqrt(variance[r] + kernel.noise_variance());
    for (int o = 0; o < outputs.cols(); ++o) {
      const double residual = truth(r, o) - mean(r, o);
      const double z = residual / sd;
      const double cdf = 0.5 * std::erfc(-z / std::sqrt(2.0));
      const double pdf = std::exp(-0.5 * z * z) / std::sqrt(2.0 * M_PI);
      crps_sum += sd * (z * (2.0 * cdf - 1.0) + 2.0 * pdf - inv_sqrt_pi);
      square_sum += residual * residual;
    }
  }
  const double count = static_cast<double>(rows.size()) * outputs.cols();
  *crps = crps_sum / count;
  *rmse = std::sqrt(square_sum / count);
  return true;
}

bool VecchiaFit::FitOnInliers(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                              Modulation modulation, const std::vector<char>& inlier, bool step,
                              Kernel* kernel, double* log_marginal_likelihood,
                              Summary* summary) const {
  std::vector<int> rows;
  for (int i = 0; i < static_cast<int>(inputs.rows()); ++i)
    if (inlier[i]) rows.push_back(i);
  VecchiaOptions vecchia = options_.vecchia;
  if (!vecchia.should_stop) vecchia.should_stop = options_.should_stop;
  VecchiaLikelihood likelihood(Rows(inputs, rows), Rows(outputs, rows), *kernel, modulation,
                               vecchia);
  const Eigen::VectorXd ones = Eigen::VectorXd::Ones(static_cast<Eigen::Index>(rows.size()));
  if (!options_.fit_hyperparameters) {
    LikelihoodEvaluation evaluation;
    if (!likelihood.Evaluate(ones, false, false, &evaluation, &summary->message)) return false;
    *log_marginal_likelihood = evaluation.log_marginal_likelihood;
    return true;
  }
  HyperparameterFit::Options hyper = options_.hyperparameter_fit;
  if (!hyper.should_stop) hyper.should_stop = options_.should_stop;
  if (step)
    hyper.function_tolerance = std::max(hyper.function_tolerance, options_.step_function_tolerance);
  HyperparameterFit::Summary fit;
  const bool ok = HyperparameterFit(hyper).Fit(&likelihood, ones, kernel, &fit);
  summary->hyperparameters.push_back(fit);
  if (!ok) {
    summary->message = "hyperparameter fit failed: " + fit.message;
    return false;
  }
  if (fit.cancelled) {
    summary->cancelled = true;
    summary->message = kCancelledMessage;
    return false;
  }
  *log_marginal_likelihood = fit.final_log_marginal_likelihood;
  return true;
}

bool VecchiaFit::Flag(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                      Modulation modulation, const Kernel& kernel,
                      const std::vector<char>& conditioning, std::vector<char>* trimmed,
                      std::vector<char>* inlier, Round* record, Summary* summary) const {
  const int n = static_cast<int>(inputs.rows());
  Eigen::VectorXd z;
  if (!NeighbourResiduals(inputs, outputs, conditioning, kernel, modulation,
                          options_.residual_neighbours, options_.vecchia.threads, &z,
                          &summary->message))
    return false;
  std::vector<double> kept_z;
  for (int i = 0; i < n; ++i)
    if (conditioning[i]) kept_z.push_back(z[i]);
  // z >= 0 here (a root mean square): its median is the MAD of a centred law.
  record->residual_scale = 1.4826 * Median(kept_z);
  const Eigen::VectorXd local = LocalScale(inputs, kernel, conditioning, z,
                                           options_.local_scale_neighbours,
                                           options_.vecchia.threads);
  record->changed = record->flagged = 0;
  for (int i = 0; i < n; ++i) {
    const double scale = std::max({record->residual_scale, local[i], 1e-300});
    const char keep = z[i] <= options_.trim_threshold * scale ? 1 : 0;
    if (keep != (*trimmed)[i]) ++record->changed;
    (*trimmed)[i] = keep;
    (*inlier)[i] = z[i] <= options_.flag_threshold * scale ? 1 : 0;
    if (!(*inlier)[i]) ++record->flagged;
  }
  return true;
}

bool VecchiaFit::Rounds(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                        Modulation modulation, Kernel* kernel, std::vector<char>* trimmed,
                        std::vector<char>* inlier, Summary* summary) const {
  const int n = static_cast<int>(inputs.rows());
  summary->converged = false;
  for (int round = 0; round < options_.max_rounds; ++round) {
    if (internal::AsksToStop(options_.should_stop)) {
      summary->cancelled = true;
      summary->message = kCancelledMessage;
      return false;
    }
    Round record;
    if (!FitOnInliers(inputs, outputs, modulation, *trimmed, /*step=*/options_.robust, kernel,
                      &record.log_marginal_likelihood, summary))
      return false;
    summary->final_log_marginal_likelihood = record.log_marginal_likelihood;
    if (!options_.robust) {
      summary->rounds.push_back(record);
      summary->converged = true;
      return true;
    }
    const bool trims = std::count(trimmed->begin(), trimmed->end(), 0) > 0;
    if (options_.correct_noise && trims && options_.fit_hyperparameters)
      kernel->set_noise_variance(kernel->noise_variance() /
                                 TrimmedNormalVariance(options_.trim_threshold));
    const std::vector<char> conditioning = *trimmed;
    if (!Flag(inputs, outputs, modulation, *kernel, conditioning, trimmed, inlier, &record,
              summary))
      return false;
    summary->rounds.push_back(record);
    if (record.changed <= options_.settled_share * n) {
      summary->converged = true;
      return true;
    }
  }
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
  if (n < 2 || outputs.rows() != n)
    return finish(false, "need at least 2 samples, one output row each");
  std::vector<char> trimmed(n, 1), inlier(n, 1);
  Kernel current = *kernel;
  if (!Rounds(inputs, outputs, modulation, &current, &trimmed, &inlier, summary))
    return finish(false, summary->message);
  if (!options_.kernel_candidates.empty()) {
    const std::vector<char> held_out =
        CrossValidationBlocks(ScaledInputs(inputs, current), trimmed, options_.cv_blocks,
                              options_.block_side, options_.seed);
    summary->cv_held_out = static_cast<int>(std::count(held_out.begin(), held_out.end(), 1));
    Kernel best = current;
    double best_crps = std::numeric_limits<double>::infinity();
    std::vector<Kernel> compared = {current};
    for (const Kernel& candidate : options_.kernel_candidates) {
      Kernel k = Kernel::Of(candidate.type(), current.signal_variance(), current.length_scale2(),
                            current.noise_variance(), candidate.smoothness());
      k.set_input_scales(current.input_scales());
      if (k.Name() != current.Name()) compared.push_back(k);
    }
    for (size_t c = 0; c < compared.size(); ++c) {
      KernelScore score;
      Kernel k = compared[c];
      if (c == 0) {
        score.log_marginal_likelihood = summary->final_log_marginal_likelihood;
      } else if (!FitOnInliers(inputs, outputs, modulation, trimmed, /*step=*/true, &k,
                               &score.log_marginal_likelihood, summary)) {
        if (summary->cancelled) return finish(false, summary->message);
        continue;  // a candidate that cannot be fitted is not chosen
      }
      score.name = k.Name();
      if (!BlockedScore(inputs, outputs, trimmed, held_out, k, modulation,
                        options_.residual_neighbours, options_.vecchia.threads, &score.crps,
                        &score.rmse, &error))
        continue;
      summary->kernel_scores.push_back(score);
      if (score.crps < best_crps) {
        best_crps = score.crps;
        best = k;
      }
    }
    if (best.Name() != current.Name()) {
      current = best;
      if (!Rounds(inputs, outputs, modulation, &current, &trimmed, &inlier, summary))
        return finish(false, summary->message);
    }
  }
  if (options_.robust && options_.final_refit) {
    // The inliers' own model: every unflagged sample, and only those, shapes the final kernel.
    // Its flags are recomputed under it; a flag that changes triggers another refit, at most
    // kFinalRefits in all, and the last refit always follows the last flags.
    constexpr int kFinalRefits = 3;
    for (int refit = 0; refit < kFinalRefits; ++refit) {
      Round record;
      if (!FitOnInliers(inputs, outputs, modulation, inlier, /*step=*/false, &current,
                        &record.log_marginal_likelihood, summary))
        return finish(false, summary->message);
      summary->final_log_marginal_likelihood = record.log_marginal_likelihood;
      if (refit + 1 == kFinalRefits) break;
      const std::vector<char> conditioning = inlier;
      std::vector<char> unused = trimmed;
      if (!Flag(inputs, outputs, modulation, current, conditioning, &unused, &inlier, &record,
                summary))
        return finish(false, summary->message);
      record.changed = 0;
      for (int i = 0; i < n; ++i) record.changed += inlier[i] != conditioning[i];
      summary->rounds.push_back(record);
      summary->final_refits = refit + 1;
      if (record.changed == 0) break;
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
