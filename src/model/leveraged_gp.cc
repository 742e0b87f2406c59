#include "levgp/model/leveraged_gp.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>
#include <limits>
#include <new>
#include <random>
#include <sstream>

#include "kernels/parallel.h"
#include "levgp/optim/groups.h"
#include "levgp/optim/hyperparameter_fit.h"
#include "model/linear_trend.h"

namespace levgp {
namespace {

bool AllFinite(const Eigen::MatrixXd& m) { return m.allFinite(); }

}  // namespace

namespace {

// Population standard deviation (scikit-learn's normalize_y divides by it); 1 when it is zero.
double StandardDeviation(const Eigen::VectorXd& values) {
  const double sd = std::sqrt((values.array() - values.mean()).square().mean());
  return sd > 0.0 && std::isfinite(sd) ? sd : 1.0;
}

}  // namespace

Eigen::RowVectorXd OutputScales(const Eigen::MatrixXd& centred, OutputScale rule) {
  if (centred.cols() <= 1 || rule == OutputScale::kShared)
    return Eigen::RowVectorXd::Ones(centred.cols());
  Eigen::RowVectorXd spread(centred.cols());
  for (Eigen::Index o = 0; o < centred.cols(); ++o) {
    spread[o] = rule == OutputScale::kStandard ? StandardDeviation(centred.col(o))
                                               : RobustStandardDeviation(centred.col(o));
  }
  return spread / spread[0];
}

std::string LeveragedGP::Summary::BriefReport() const {
  std::ostringstream s;
  s << (success ? "Fit succeeded" : "Fit failed") << " (" << message << "): solver " << solver
    << ", start " << ToString(start) << ", " << alternations << " alternation(s), objective "
    << final_objective << ", LML " << final_log_marginal_likelihood << ", sparsity " << sparsity
    << ", " << seconds << " s";
  if (jitter > 0.0)
    s << ", jitter " << jitter << " added to the diagonal of K (not numerically positive definite)";
  if (cancelled) s << ", cancelled";
  return s.str();
}

std::string LeveragedGP::Summary::FullReport() const {
  std::ostringstream s;
  s << BriefReport() << "\n";
  if (robust.steps > 0 || robust.success) s << "  " << robust.BriefReport() << "\n";
  if (!vecchia.rounds.empty()) s << "  " << vecchia.BriefReport() << "\n";
  for (const HyperparameterFit::Summary& h : hyperparameters) s << "  " << h.BriefReport() << "\n";
  for (const BinaryLeverageSearch::Summary& b : binary) s << "  " << b.BriefReport() << "\n";
  for (const LeverageOptimizer::Summary& p : optimizer) s << "  " << p.BriefReport() << "\n";
  return s.str();
}

LeveragedGP::LeveragedGP(const Kernel& kernel) : LeveragedGP(kernel, Options()) {}
LeveragedGP::LeveragedGP(const Kernel& kernel, const Options& options)
    : kernel_(kernel), options_(options) {}
LeveragedGP::~LeveragedGP() = default;
LeveragedGP::LeveragedGP(LeveragedGP&&) noexcept = default;
LeveragedGP& LeveragedGP::operator=(LeveragedGP&&) noexcept = default;

Kernel LeveragedGP::KernelToEstimate(
    const std::function<double(const Kernel&, double)>& radius_for_neighbours, bool fitting) const {
  // Refuse up front what cannot fit in memory, before any n x n allocation.
  // A fit of a compact kernel's hyperparameters widens the support up to the cap of
  // max_mean_neighbours, and memory grows with it: every measured fit ended at the cap, with
  // 3-5x the start's memory (docs/reliability.md), so the estimate is made there.
  Kernel estimated = kernel_;
  const HyperparameterFit::Options& hyper = options_.hyperparameters.fit_options;
  if (fitting && options_.hyperparameters.fit && kernel_.IsCompact() &&
      hyper.lower_log_bounds.size() == 0 && hyper.max_mean_neighbours > 0.0) {
    const double cap = hyper.max_support_radius > 0.0
                           ? hyper.max_support_radius
                           : radius_for_neighbours(kernel_, hyper.max_mean_neighbours);
    estimated.set_support_radius(std::max(kernel_.support_radius(), cap));
  }
  return estimated;
}

bool LeveragedGP::Prepare(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                          bool fitting, std::string* error) {
  auto fail = [error](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  likelihood_.reset();
  vecchia_.reset();
  rank_samples_ = RankSamples();
  if (inputs.rows() == 0) return fail("no training samples");
  if (inputs.cols() == 0) return fail("no input columns");
  if (outputs.cols() == 0) return fail("no output columns");
  if (inputs.rows() != outputs.rows()) {
    return fail(std::to_string(inputs.rows()) + " input rows but " +
                std::to_string(outputs.rows()) + " output rows");
  }
  if (!AllFinite(inputs)) return fail("inputs contain a non-finite value");
  if (!AllFinite(outputs)) return fail("outputs contain a non-finite value");
  if (!kernel_.IsValid(static_cast<int>(inputs.cols()), error)) return false;
  if (!options_.IsValid(error)) return false;
  if (inputs.rows() > std::numeric_limits<int>::max() / 2)
    return fail("too many samples (" + std::to_string(inputs.rows()) + ")");
  if (!CheckGroups(groups_, static_cast<int>(inputs.rows()), error)) return false;
  // kAuto beyond the dense range: the nearest-neighbour model for a global kernel. On Walker
  // Lake's cloud gaps it erred 115 against the full-scale model's 139, on synthetic rough and
  // two-scale fields 1.01-1.02x the exact GP against 1.21-1.38x (docs/sparse_accuracy.md); the
  // full-scale model stays for tied demonstrations (groups) until the nearest-neighbour model's
  // group flags are measured on demonstrations.
  nearest_neighbour_ = options_.likelihood.solver == SolverType::kVecchia ||
                       (options_.likelihood.solver == SolverType::kAuto && !kernel_.IsCompact() &&
                        inputs.rows() > options_.likelihood.full_scale_above && groups_.empty());
  if (!uses_vecchia() && !CheckMemory(inputs, static_cast<int>(outputs.cols()),
                                      KernelToEstimate(
                                          [&inputs](const Kernel& kernel, double neighbours) {
                                            return RadiusForNeighbours(inputs, kernel, neighbours);
                                          },
                                          fitting),
                                      options_.likelihood, error))
    return false;
  inputs_ = inputs;
  outputs_ = outputs;
  output_offset_ = Eigen::RowVectorXd::Zero(outputs.cols());
  mean_slopes_.resize(0, 0);
  if (options_.model.mean == MeanFunction::kLinear) {
    const Eigen::MatrixXd plane = internal::LeastAbsolutePlane(inputs, outputs);
    output_offset_ = plane.row(0);
    mean_slopes_ = plane.bottomRows(inputs.cols());
  } else if (options_.model.centre_outputs &&
             options_.model.output_scale == OutputScale::kStandard) {
    output_offset_ = outputs.colwise().mean();
  } else if (options_.model.centre_outputs) {
    for (Eigen::Index o = 0; o < outputs.cols(); ++o) {
      std::vector<double> column(outputs.col(o).data(), outputs.col(o).data() + outputs.rows());
      std::nth_element(column.begin(), column.begin() + column.size() / 2, column.end());
      output_offset_[o] = column[column.size() / 2];
    }
  }
  output_scale_ = OutputScales(outputs - PriorMean(inputs), options_.model.output_scale);
  if (uses_vecchia()) return true;
  likelihood_ = std::make_unique<MarginalLikelihood>(
      inputs, ScaledResiduals(), kernel_, options_.model.modulation, LikelihoodOptionsWithStop());
  return true;
}

namespace {

// The facade's exception firewall: everything below reports bool + message, but an allocation can
// still throw (std::bad_alloc) and a user's callback might; neither may reach the caller.
template <typename Body>
bool Guarded(const Body& body, std::string* error) {
  try {
    return body();
  } catch (const std::bad_alloc&) {
    if (error) *error = "out of memory";
  } catch (const std::exception& e) {
    if (error) *error = std::string("unexpected failure: ") + e.what();
  } catch (...) {
    if (error) *error = "unexpected failure (unknown exception)";
  }
  return false;
}

}  // namespace

bool LeveragedGP::Fit(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                      Summary* summary, const Eigen::VectorXd& initial_leverage,
                      const std::vector<int>& groups) {
  std::string error;
  if (Guarded(
          [&] {
            groups_ = groups;
            return FitUnguarded(inputs, outputs, summary, initial_leverage);
          },
          &error))
    return true;
  if (!error.empty()) {
    summary->success = false;
    summary->message = error;
    likelihood_.reset();
    vecchia_.reset();
  }
  return false;
}

bool LeveragedGP::Condition(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                            const Eigen::VectorXd& leverage, std::string* error) {
  std::string guard_error;
  if (Guarded([&] { return ConditionUnguarded(inputs, outputs, leverage, error); }, &guard_error))
    return true;
  if (!guard_error.empty()) {
    likelihood_.reset();
    if (error) *error = guard_error;
  }
  return false;
}

bool LeveragedGP::Predict(const Eigen::MatrixXd& test_inputs, Prediction* prediction,
                          std::string* error) const {
  std::string guard_error;
  if (Guarded([&] { return PredictUnguarded(test_inputs, true, prediction, error); }, &guard_error))
    return true;
  if (!guard_error.empty() && error) *error = guard_error;
  return false;
}

bool LeveragedGP::PredictMean(const Eigen::MatrixXd& test_inputs, Eigen::MatrixXd* mean,
                              std::string* error) const {
  std::string guard_error;
  Prediction prediction;
  if (Guarded([&] { return PredictUnguarded(test_inputs, false, &prediction, error); },
              &guard_error)) {
    *mean = std::move(prediction.mean);
    return true;
  }
  if (!guard_error.empty() && error) *error = guard_error;
  return false;
}

bool LeveragedGP::ConditionUnguarded(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                                     const Eigen::VectorXd& leverage, std::string* error) {
  groups_.clear();
  if (!Prepare(inputs, outputs, /*fitting=*/false, error)) return false;
  if (leverage.size() != inputs.rows()) {
    likelihood_.reset();
    if (error) *error = "need one leverage per sample";
    return false;
  }
  if (!leverage.allFinite() || leverage.minCoeff() < -1.0 || leverage.maxCoeff() > 1.0) {
    likelihood_.reset();
    if (error) *error = "leverages must lie in [-1, 1]";
    return false;
  }
  leverage_ = leverage;
  if (uses_vecchia()) return ConditionVecchia(error);
  LikelihoodEvaluation evaluation;
  if (!likelihood_->Evaluate(leverage_, false, false, &evaluation, error)) {
    likelihood_.reset();
    return false;
  }
  return true;
}

bool LeveragedGP::FitUnguarded(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                               Summary* summary, const Eigen::VectorXd& initial_leverage) {
  const auto started = std::chrono::steady_clock::now();
  *summary = Summary();
  summary->start = options_.search.start;
  std::string error;
  if (!Prepare(inputs, outputs, /*fitting=*/true, &error)) {
    summary->message = error;
    return false;
  }
  if (uses_vecchia()) return FitVecchia(summary, initial_leverage, started);
  return FitPrepared(summary, initial_leverage, started);
}

bool LeveragedGP::Fit(const RankSamples& samples, Summary* summary,
                      const Eigen::VectorXd& initial_leverage) {
  std::string error;
  if (Guarded(
          [&] {
            const auto started = std::chrono::steady_clock::now();
            *summary = Summary();
            summary->start = options_.search.start;
            groups_.clear();
            if (!PrepareOnRanks(samples, &summary->message)) return false;
            return FitPrepared(summary, initial_leverage, started);
          },
          &error))
    return true;
  if (!error.empty()) summary->message = error;
  likelihood_.reset();
  return false;
}

bool LeveragedGP::PrepareOnRanks(const RankSamples& samples, std::string* error) {
  auto fail = [error](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  likelihood_.reset();
  inputs_.resize(0, 0);
  outputs_.resize(0, 0);
  rank_samples_ = RankSamples();
  if (samples.handle == 0 || samples.n < 1) return fail("no samples on the ranks");
  nearest_neighbour_ = false;
  if (options_.likelihood.solver == SolverType::kVecchia)
    return fail("the vecchia solver reads the samples in this process (no --solver mumps ranks)");
  if (!kernel_.IsValid(samples.dims, error)) return false;
  if (!options_.IsValid(error)) return false;
  // Every hyperparameter fit runs on a subsample gathered from the ranks; on all samples it
  // would need their hyperparameter gradients on the ranks for every step.
  if (options_.hyperparameters.fit && (options_.hyperparameters.subsample <= 0 ||
                                       samples.n <= options_.hyperparameters.subsample)) {
    return fail("fitting the hyperparameters of samples that live on the ranks needs more than " +
                std::to_string(options_.hyperparameters.subsample) +
                " samples (hyperparameters.subsample), the fits' subsample: read the data here");
  }
  if (samples.n > std::numeric_limits<int>::max() / 2)
    return fail("too many samples (" + std::to_string(samples.n) + ")");
  if (!CheckMemory(samples,
                   KernelToEstimate(
                       [&samples](const Kernel& kernel, double neighbours) {
                         return RadiusForNeighbours(samples, kernel, neighbours);
                       },
                       /*fitting=*/true),
                   options_.likelihood, error))
    return false;
  if (options_.model.mean != MeanFunction::kConstant)
    return fail("a linear mean needs the samples in this process");
  output_offset_ = Eigen::RowVectorXd::Zero(samples.outputs);
  output_scale_ = Eigen::RowVectorXd::Ones(samples.outputs);  // no spreads from the ranks yet
  mean_slopes_.resize(0, 0);
  if (options_.model.centre_outputs) {
    // The element nth_element puts at n / 2 in Prepare: the same median, found on the ranks.
    const std::vector<double> median = OutputOrderStatistics(samples, samples.n / 2);
    for (int o = 0; o < samples.outputs; ++o) output_offset_[o] = median[o];
  }
  rank_samples_ = samples;
  likelihood_ = std::make_unique<MarginalLikelihood>(samples, kernel_, options_.model.modulation,
                                                     LikelihoodOptionsWithStop(), output_offset_);
  return true;
}

bool LeveragedGP::FitPrepared(Summary* summary, const Eigen::VectorXd& initial_leverage,
                              std::chrono::steady_clock::time_point started) {
  std::string error;
  const int n = likelihood_->num_samples();
  if (options_.search.start == StartRule::kGiven && initial_leverage.size() != 0) {
    if (initial_leverage.size() != n) {
      summary->message = "initial leverage has " + std::to_string(initial_leverage.size()) +
                         " entries for " + std::to_string(n) + " samples";
      likelihood_.reset();
      return false;
    }
    if (!initial_leverage.allFinite()) {
      summary->message = "initial leverage contains a non-finite value";
      likelihood_.reset();
      return false;
    }
  }
  summary->solver = likelihood_->solver_name();
  const bool fitted = RobustFit(options_.StrategyOptions(), options_.Control())
                          .Fit(likelihood_.get(), LikelihoodOptionsWithStop(), groups_,
                               initial_leverage, &kernel_, &leverage_, summary);
  // A pass that saw the stop request fails with NaN or kCancelledMessage rather than reporting
  // a cancellation itself: the request decides.
  auto stop_requested = [&] {
    if (!likelihood_->StopRequested()) return false;
    summary->cancelled = true;
    summary->message = kCancelledMessage;
    return true;
  };
  if (!fitted || summary->cancelled) {
    stop_requested();
    likelihood_.reset();
    return false;
  }
  LikelihoodEvaluation evaluation;
  if (stop_requested() || !likelihood_->Evaluate(leverage_, false, false, &evaluation, &error)) {
    if (!summary->cancelled) summary->message = error;
    stop_requested();
    likelihood_.reset();
    return false;
  }
  summary->success = true;
  summary->final_log_marginal_likelihood = evaluation.log_marginal_likelihood;
  summary->sparsity = SparsityLevel(leverage_);
  summary->jitter = evaluation.jitter;
  summary->seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  return true;
}

LikelihoodOptions LeveragedGP::LikelihoodOptionsWithStop() const {
  LikelihoodOptions options = options_.likelihood;
  if (!options.should_stop) options.should_stop = options_.should_stop;
  return options;
}

void LeveragedGP::set_should_stop(std::function<bool()> should_stop) {
  options_.should_stop = should_stop;
  if (likelihood_) likelihood_->set_should_stop(std::move(should_stop));
}

bool LeveragedGP::CheckTestInputs(const Eigen::MatrixXd& test_inputs, std::string* error) const {
  if (!is_conditioned()) {
    if (error) *error = "the model is not fitted (call Fit or Condition first)";
    return false;
  }
  if (rank_samples_.handle != 0) {
    if (error) {
      *error =
          "the model's training samples live on the MPI ranks: save it (SaveModelFromRanks) and "
          "load it in one process to predict";
    }
    return false;
  }
  if (test_inputs.cols() != inputs_.cols()) {
    if (error) {
      *error = "test inputs have " + std::to_string(test_inputs.cols()) + " columns, the model " +
               std::to_string(inputs_.cols());
    }
    return false;
  }
  if (!test_inputs.allFinite()) {
    if (error) *error = "test inputs contain a non-finite value";
    return false;
  }
  return true;
}

bool LeveragedGP::PredictCovariance(const Eigen::MatrixXd& test_inputs, Eigen::MatrixXd* covariance,
                                    std::string* error) const {
  std::string guard_error;
  const bool ok = Guarded(
      [&] {
        if (!CheckTestInputs(test_inputs, error)) return false;
        if (vecchia_) {
          if (error)
            *error = "the joint predictive covariance is not available on the vecchia model";
          return false;
        }
        if (likelihood_->is_full_scale()) {
          if (error)
            *error = "the joint predictive covariance is not available on the full-scale model";
          return false;
        }
        const int n = static_cast<int>(inputs_.rows());
        const int d = static_cast<int>(inputs_.cols());
        const int n_test = static_cast<int>(test_inputs.rows());
        const Kernel& kernel = likelihood_->kernel();
        const Modulation modulation = options_.model.modulation;
        const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> train =
            inputs_;
        const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> test =
            test_inputs;
        // The same cross-covariance as Predict (train leverage g_i against test leverage 1).
        Eigen::MatrixXd cross(n, n_test);
        for (int c = 0; c < n_test; ++c) {
          for (int i = 0; i < n; ++i) {
            cross(i, c) = Modulate(modulation, 1.0, leverage_[i]) *
                          kernel.Evaluate(train.row(i).data(), test.row(c).data(), d);
          }
        }
        Eigen::MatrixXd prior(n_test, n_test);
        for (int a = 0; a < n_test; ++a) {
          for (int b = 0; b <= a; ++b) {
            prior(a, b) = prior(b, a) = kernel.Evaluate(test.row(a).data(), test.row(b).data(), d);
          }
        }
        const Eigen::MatrixXd solved = likelihood_->factorization().Solve(cross);
        *covariance = prior - cross.transpose() * solved;
        // Symmetric by construction in exact arithmetic; made so in floating point.
        *covariance = 0.5 * (*covariance + covariance->transpose()).eval();
        return true;
      },
      &guard_error);
  if (!ok && !guard_error.empty() && error) *error = guard_error;
  return ok;
}

Eigen::MatrixXd LeveragedGP::ScaledResiduals() const {
  Eigen::MatrixXd scaled = outputs_ - PriorMean(inputs_);
  if (output_scale_.size() == scaled.cols()) scaled.array().rowwise() /= output_scale_.array();
  return scaled;
}

void LeveragedGP::ToOutputUnits(const Eigen::MatrixXd& test_inputs, const Eigen::MatrixXd& mean,
                                const Eigen::VectorXd* variance, Prediction* prediction) const {
  const Eigen::RowVectorXd scale =
      output_scale_.size() == mean.cols() ? output_scale_ : Eigen::RowVectorXd::Ones(mean.cols());
  prediction->mean = (mean.array().rowwise() * scale.array()).matrix() + PriorMean(test_inputs);
  if (!variance) {
    prediction->variance.resize(0, 0);
    prediction->noisy_variance.resize(0, 0);
    return;
  }
  const Eigen::RowVectorXd scale2 = scale.array().square();
  prediction->variance = *variance * scale2;
  prediction->noisy_variance = (variance->array() + kernel_.noise_variance()).matrix() * scale2;
}

Eigen::MatrixXd LeveragedGP::PriorMean(const Eigen::MatrixXd& inputs) const {
  Eigen::MatrixXd mean = output_offset_.replicate(inputs.rows(), 1);
  if (mean_slopes_.size() > 0) mean.noalias() += inputs * mean_slopes_;
  return mean;
}

bool LeveragedGP::PredictUnguarded(const Eigen::MatrixXd& test_inputs, bool with_variance,
                                   Prediction* prediction, std::string* error) const {
  if (!CheckTestInputs(test_inputs, error)) return false;
  if (vecchia_) return PredictVecchia(test_inputs, with_variance, prediction, error);
  const int n = static_cast<int>(inputs_.rows());
  const int d = static_cast<int>(inputs_.cols());
  const int n_test = static_cast<int>(test_inputs.rows());
  const int m = static_cast<int>(outputs_.cols());
  const Kernel& kernel = likelihood_->kernel();
  const Modulation modulation = options_.model.modulation;
  Eigen::MatrixXd mean(n_test, m);
  Eigen::VectorXd variance(with_variance ? n_test : 0);
  if (likelihood_->is_full_scale()) {
    // Structured: the cross-covariance is low rank plus the taper's neighbours, never n x q.
    if (!likelihood_->FullScalePredict(test_inputs, &mean, with_variance ? &variance : nullptr,
                                       error))
      return false;
    ToOutputUnits(test_inputs, mean, with_variance ? &variance : nullptr, prediction);
    return true;
  }
  const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> train = inputs_;
  const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> test = test_inputs;
  const Eigen::VectorXd modulation_to_test =
      leverage_.unaryExpr([modulation](double g) { return Modulate(modulation, 1.0, g); });
  // Test points in blocks, so that the cross-covariance never exceeds n x kBlock.
  constexpr int kBlock = 256;
  const int threads =
      internal::ThreadCount(options_.likelihood.threads, 20.0 * n * std::min(n_test, kBlock));
  for (int begin = 0; begin < n_test; begin += kBlock) {
    if (likelihood_->StopRequested()) {
      if (error) *error = kCancelledMessage;
      return false;
    }
    const int count = std::min(kBlock, n_test - begin);
    Eigen::MatrixXd cross(n, count);
#pragma omp parallel for schedule(static) num_threads(threads) if (threads > 1)
    for (int c = 0; c < count; ++c) {
      for (int i = 0; i < n; ++i) {
        cross(i, c) = modulation_to_test[i] *
                      kernel.Evaluate(train.row(i).data(), test.row(begin + c).data(), d);
      }
    }
    mean.middleRows(begin, count) = cross.transpose() * likelihood_->alpha();
    if (!with_variance) continue;
    const Eigen::MatrixXd solved = likelihood_->factorization().Solve(cross);
    for (int c = 0; c < count; ++c) {
      const double prior =
          kernel.Evaluate(test.row(begin + c).data(), test.row(begin + c).data(), d);
      variance[begin + c] = std::max(0.0, prior - cross.col(c).dot(solved.col(c)));
    }
  }
  ToOutputUnits(test_inputs, mean, with_variance ? &variance : nullptr, prediction);
  return true;
}

}  // namespace levgp
