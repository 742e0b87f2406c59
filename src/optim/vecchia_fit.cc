#include "levgp/optim/vecchia_fit.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <random>
#include <sstream>

#include "kernels/parallel.h"
#include "levgp/kernels/neighbour_search.h"
#include "levgp/likelihood/marginal_likelihood.h"
#include "levgp/likelihood/vecchia_predictor.h"
#include "levgp/optim/robust_start.h"
#include "optim/subsample.h"

namespace levgp {
namespace {

// Candidates differ by type and smoothness; Wendland's Name() does not show its smoothness.
bool SameFamily(const Kernel& a, const Kernel& b) {
  return a.type() == b.type() &&
         (a.type() == KernelType::kSquaredExponential || a.smoothness() == b.smoothness());
}

std::string FamilyName(const Kernel& k) {
  return k.IsCompact() ? k.Name() + std::to_string(k.smoothness()) : k.Name();
}

double Median(std::vector<double> values) {
  if (values.empty()) return 0.0;
  const size_t half = values.size() / 2;
  std::nth_element(values.begin(), values.begin() + half, values.end());
  return values[half];
}

using internal::SelectRows;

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
  const RadiusSearch tree(SelectRows(scaled, rows));
  constexpr int kBatch = 16384;
  for (int begin = 0; begin < n; begin += kBatch) {
    const int count = std::min(kBatch, n - begin);
    const Eigen::MatrixXi nearest =
        tree.NearestTo(scaled.middleRows(begin, count), neighbours + 1, threads);
#pragma omp parallel for schedule(static) \
    num_threads(internal::ThreadCount(threads, 50.0 * count * neighbours))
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

// Each group's Mahalanobis distance from its joint leave-group-out predictive: the group G (k
// samples) kriged jointly from the union C of its members' nearest conditioning samples outside
// G, r^T (S_GG - S_GC S_CC^-1 S_CG)^-1 r summed over the outputs; under the model a chi-square
// with k m degrees of freedom. Per-sample scores would not do: the errors of one group's members
// share their missing neighbours, so their squares are not independent.
bool GroupDistances(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                    const std::vector<char>& conditioning, const std::vector<int>& groups,
                    const Kernel& kernel, int neighbours, int threads,
                    std::vector<double>* distance, std::vector<int>* size, std::string* error) {
  const int n = static_cast<int>(inputs.rows());
  const int d = static_cast<int>(inputs.cols());
  const int num_groups = *std::max_element(groups.begin(), groups.end()) + 1;
  std::vector<std::vector<int>> members(num_groups);
  for (int i = 0; i < n; ++i) members[groups[i]].push_back(i);
  std::vector<int> rows;
  for (int i = 0; i < n; ++i)
    if (conditioning[i]) rows.push_back(i);
  distance->assign(num_groups, 0.0);
  size->assign(num_groups, 0);
  if (rows.empty()) return true;
  const Eigen::MatrixXd scaled = ScaledInputs(inputs, kernel);
  const RadiusSearch tree(SelectRows(scaled, rows));
  const Eigen::MatrixXd points = inputs.transpose();
  const double noise = kernel.noise_variance();
  int failed = -1;
#pragma omp parallel for schedule(dynamic, 8) num_threads(internal::ThreadCount(threads, 1e9))
  for (int g = 0; g < num_groups; ++g) {
    const std::vector<int>& group = members[g];
    const int k = static_cast<int>(group.size());
    (*size)[g] = k;
    if (k == 0) continue;
    // Each member's nearest conditioning samples outside the group, about 2 m + 5 k in all.
    const int each = std::max(5, (2 * neighbours + k - 1) / k);
    const Eigen::MatrixXi nearest = tree.NearestTo(SelectRows(scaled, group), each + k, 1);
    std::vector<int> given;
    for (int r = 0; r < k; ++r) {
      int taken = 0;
      for (int e = 0; e < nearest.cols() && taken < each; ++e) {
        const int row = rows[nearest(r, e)];
        if (groups[row] == g) continue;
        given.push_back(row);
        ++taken;
      }
    }
    std::sort(given.begin(), given.end());
    given.erase(std::unique(given.begin(), given.end()), given.end());
    const int c = static_cast<int>(given.size());
    auto covariance = [&](const std::vector<int>& a, const std::vector<int>& b, bool diagonal) {
      Eigen::MatrixXd out(a.size(), b.size());
      for (size_t i = 0; i < a.size(); ++i)
        for (size_t j = 0; j < b.size(); ++j)
          out(i, j) = kernel.Evaluate(points.col(a[i]).data(), points.col(b[j]).data(), d) +
                      (diagonal && i == j ? noise : 0.0);
      return out;
    };
    Eigen::MatrixXd predictive = covariance(group, group, true);
    Eigen::MatrixXd residual = SelectRows(outputs, group);
    if (c > 0) {
      const Eigen::LLT<Eigen::MatrixXd> given_factor(covariance(given, given, true));
      if (given_factor.info() != Eigen::Success) {
#pragma omp critical
        failed = g;
        continue;
      }
      const Eigen::MatrixXd cross = covariance(given, group, false);
      const Eigen::MatrixXd solved = given_factor.solve(cross);
      predictive -= cross.transpose() * solved;
      residual -= solved.transpose() * SelectRows(outputs, given);
    }
    const Eigen::LLT<Eigen::MatrixXd> factor(predictive);
    if (factor.info() != Eigen::Success) {
#pragma omp critical
      failed = g;
      continue;
    }
    (*distance)[g] = (factor.matrixL().solve(residual)).squaredNorm();
  }
  if (failed >= 0) {
    *error = "the joint predictive covariance of group " + std::to_string(failed) +
             " is not positive definite";
    return false;
  }
  return true;
}

// Whole groups kept or flagged: each group's distance (GroupDistances), in units of the samples'
// robust scale squared, against the chi-square quantiles (k m degrees of freedom) of the trimming
// and the flag thresholds' tails.
void FlagGroupsBy(double trim_threshold, double flag_threshold, const std::vector<int>& groups,
                  const std::vector<double>& distance, const std::vector<int>& size, int outputs,
                  std::vector<char>* trimmed, std::vector<char>* inlier,
                  VecchiaFit::Round* record) {
  const int n = static_cast<int>(groups.size());
  const int num_groups = static_cast<int>(distance.size());
  const double scale2 = std::max(record->residual_scale * record->residual_scale, 1e-300);
  std::vector<char> keep_trim(num_groups, 1), keep_flag(num_groups, 1);
  for (int g = 0; g < num_groups; ++g) {
    if (size[g] == 0) continue;
    const double dof = static_cast<double>(size[g]) * outputs;
    keep_trim[g] = distance[g] / scale2 <= ChiSquareTailQuantile(dof, trim_threshold);
    keep_flag[g] = distance[g] / scale2 <= ChiSquareTailQuantile(dof, flag_threshold);
  }
  record->changed = record->flagged = 0;
  for (int i = 0; i < n; ++i) {
    const char keep = keep_trim[groups[i]];
    if (keep != (*trimmed)[i]) ++record->changed;
    (*trimmed)[i] = keep;
    (*inlier)[i] = keep_flag[groups[i]];
    if (!(*inlier)[i]) ++record->flagged;
  }
}

}  // namespace

bool VecchiaFit::Options::IsValid(std::string* error) const {
  if (!vecchia.IsValid(error)) return false;
  if (residual_neighbours < 1) {
    *error = "residual_neighbours must be >= 1";
    return false;
  }
  if (!(flag_threshold > 0.0) || !(group_flag_threshold > 0.0)) {
    *error = "flag_threshold and group_flag_threshold must be positive";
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
  s << "Nearest-neighbour fit " << (success ? "succeeded" : "failed") << " (" << message
    << "): " << rounds.size() << " round(s), " << flagged << " flagged, "
    << (converged ? "flags stable" : "flags still changing") << ", LML "
    << final_log_marginal_likelihood << ", " << seconds << " s";
  return s.str();
}

double ChiSquareTailQuantile(double dof, double threshold) {
  // The one-sided normal quantile of the two-sided tail erfc(threshold / sqrt 2) at `threshold`.
  const double z = TwoSidedNormalQuantile(2.0 * std::erfc(threshold / std::sqrt(2.0)));
  const double a = 2.0 / (9.0 * dof);
  const double root = 1.0 - a + z * std::sqrt(a);
  return dof * root * root * root;
}

bool NeighbourResiduals(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                        const std::vector<char>& inlier, const Kernel& kernel,
                        Modulation modulation, int neighbours, int threads, Eigen::VectorXd* z,
                        std::string* error, const std::vector<int>& groups) {
  const int n = static_cast<int>(inputs.rows());
  Eigen::VectorXd leverage(n);
  for (int i = 0; i < n; ++i) leverage[i] = inlier[i] ? 1.0 : 0.0;
  VecchiaPredictor predictor(inputs, outputs, leverage, kernel, modulation, neighbours, threads);
  std::vector<int> self(n);
  for (int i = 0; i < n; ++i) self[i] = groups.empty() ? i : groups[i];
  if (!groups.empty()) predictor.set_groups(groups);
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
  const Eigen::MatrixXd test = SelectRows(inputs, rows), truth = SelectRows(outputs, rows);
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
  if (options_.progress) {
    options_.progress(
        static_cast<int>(summary->hyperparameters.size()),
        static_cast<int>(inputs.rows() - rows.size()),
        std::chrono::duration<double>(std::chrono::steady_clock::now() - summary->started).count());
  }
  VecchiaOptions vecchia = options_.vecchia;
  if (!vecchia.should_stop) vecchia.should_stop = options_.should_stop;
  VecchiaLikelihood likelihood(SelectRows(inputs, rows), SelectRows(outputs, rows), *kernel,
                               modulation, vecchia);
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
                      Modulation modulation, const std::vector<int>& groups, const Kernel& kernel,
                      const std::vector<char>& conditioning, std::vector<char>* trimmed,
                      std::vector<char>* inlier, Round* record, Summary* summary) const {
  const int n = static_cast<int>(inputs.rows());
  Eigen::VectorXd z;
  if (!NeighbourResiduals(inputs, outputs, conditioning, kernel, modulation,
                          options_.residual_neighbours, options_.vecchia.threads, &z,
                          &summary->message, groups))
    return false;
  std::vector<double> kept_z;
  for (int i = 0; i < n; ++i)
    if (conditioning[i]) kept_z.push_back(z[i]);
  // z >= 0 here (a root mean square): its median is the MAD of a centred law.
  record->residual_scale = 1.4826 * Median(kept_z);
  if (!groups.empty()) {
    std::vector<double> distance;
    std::vector<int> size;
    if (!GroupDistances(inputs, outputs, conditioning, groups, kernel, options_.residual_neighbours,
                        options_.vecchia.threads, &distance, &size, &summary->message))
      return false;
    FlagGroupsBy(options_.trim_threshold, options_.group_flag_threshold, groups, distance, size,
                 static_cast<int>(outputs.cols()), trimmed, inlier, record);
    return true;
  }
  const Eigen::VectorXd local = LocalScale(
      inputs, kernel, conditioning, z, options_.local_scale_neighbours, options_.vecchia.threads);
  record->changed = record->flagged = 0;
  summary->scores.resize(n);
  for (int i = 0; i < n; ++i) {
    const double scale = std::max({record->residual_scale, local[i], 1e-300});
    summary->scores[i] = z[i] / scale;
    const char keep = z[i] <= options_.trim_threshold * scale ? 1 : 0;
    if (keep != (*trimmed)[i]) ++record->changed;
    (*trimmed)[i] = keep;
    (*inlier)[i] = z[i] <= options_.flag_threshold * scale ? 1 : 0;
    if (!(*inlier)[i]) ++record->flagged;
  }
  return true;
}

bool VecchiaFit::Rounds(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                        Modulation modulation, const std::vector<int>& groups, Kernel* kernel,
                        std::vector<char>* trimmed, std::vector<char>* inlier,
                        Summary* summary) const {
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
    if (!Flag(inputs, outputs, modulation, groups, *kernel, conditioning, trimmed, inlier, &record,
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
                     Summary* summary, const std::vector<int>& groups) const {
  const auto started = std::chrono::steady_clock::now();
  *summary = Summary();
  summary->started = started;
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
  if (!groups.empty() &&
      (static_cast<int>(groups.size()) != n || *std::min_element(groups.begin(), groups.end()) < 0))
    return finish(false, "groups need one non-negative id per sample");
  std::vector<char> trimmed(n, 1), inlier(n, 1);
  Kernel current = *kernel;
  if (!Rounds(inputs, outputs, modulation, groups, &current, &trimmed, &inlier, summary))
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
      // The start's scale; across supports a radius of three length scales (the correlation
      // a compact kernel keeps at a third of its radius is about an SE's at one length scale).
      const double length = current.Length() / (current.IsCompact() ? 3.0 : 1.0);
      const double scale =
          candidate.IsCompact() == current.IsCompact()
              ? (current.IsCompact() ? current.support_radius() : current.length_scale2())
              : (candidate.IsCompact() ? 3.0 * length : length * length);
      Kernel k = Kernel::Of(candidate.type(), current.signal_variance(), scale,
                            current.noise_variance(), candidate.smoothness());
      k.set_input_scales(current.input_scales());
      if (!SameFamily(k, current)) compared.push_back(k);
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
      score.name = FamilyName(k);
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
    if (!SameFamily(best, current)) {
      current = best;
      if (!Rounds(inputs, outputs, modulation, groups, &current, &trimmed, &inlier, summary))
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
      if (!Flag(inputs, outputs, modulation, groups, current, conditioning, &unused, &inlier,
                &record, summary))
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
