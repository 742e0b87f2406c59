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

namespace levgp {
namespace {

bool AllFinite(const Eigen::MatrixXd& m) { return m.allFinite(); }

}  // namespace

const char* ToString(FitMethod method) {
  return method == FitMethod::kProximal ? "proximal" : "binary";
}

bool FromString(const std::string& text, FitMethod* method) {
  if (text == "binary") {
    *method = FitMethod::kBinary;
  } else if (text == "proximal" || text == "plm") {
    *method = FitMethod::kProximal;
  } else {
    return false;
  }
  return true;
}

const char* ToString(StartRule rule) {
  switch (rule) {
    case StartRule::kJitter:
      return "jitter";
    case StartRule::kGiven:
      return "given";
    default:
      return "residual";
  }
}

bool FromString(const std::string& text, StartRule* rule) {
  if (text == "residual") {
    *rule = StartRule::kResidual;
  } else if (text == "jitter") {
    *rule = StartRule::kJitter;
  } else if (text == "given") {
    *rule = StartRule::kGiven;
  } else {
    return false;
  }
  return true;
}

bool LeveragedGP::Options::IsValid(std::string* error) const {
  auto fail = [error](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  if (!likelihood.IsValid(error)) return false;
  if (!optimizer.IsValid(error)) return false;
  if (!binary.IsValid(error)) return false;
  if (!(start_threshold > 0.0)) return fail("start_threshold must be positive");
  if (!(start_jitter >= 0.0 && start_jitter < 1.0)) return fail("start_jitter must lie in [0, 1)");
  if (max_alternations < 1) return fail("max_alternations must be >= 1");
  for (int id : groups)
    if (id < 0) return fail("group ids must be non-negative");
  return true;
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

bool LeveragedGP::Prepare(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                          std::string* error) {
  auto fail = [error](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  likelihood_.reset();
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
  if (!options_.groups.empty() && options_.groups.size() != static_cast<size_t>(inputs.rows()))
    return fail("groups need one id per sample");
  if (inputs.rows() > std::numeric_limits<int>::max() / 2)
    return fail("too many samples (" + std::to_string(inputs.rows()) + ")");
  // Refuse up front what cannot fit in memory, before any n x n allocation.
  if (!CheckMemory(inputs, static_cast<int>(outputs.cols()), kernel_, options_.likelihood, error))
    return false;
  inputs_ = inputs;
  outputs_ = outputs;
  output_offset_ = Eigen::RowVectorXd::Zero(outputs.cols());
  if (options_.center_outputs) {
    for (Eigen::Index o = 0; o < outputs.cols(); ++o) {
      std::vector<double> column(outputs.col(o).data(), outputs.col(o).data() + outputs.rows());
      std::nth_element(column.begin(), column.begin() + column.size() / 2, column.end());
      output_offset_[o] = column[column.size() / 2];
    }
  }
  const Eigen::MatrixXd centred = outputs.rowwise() - output_offset_;
  hyper_subsample_.clear();
  likelihood_ = std::make_unique<MarginalLikelihood>(inputs, centred, kernel_, options_.modulation,
                                                     options_.likelihood);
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
                      Summary* summary, const Eigen::VectorXd& initial_leverage) {
  std::string error;
  if (Guarded([&] { return FitUnguarded(inputs, outputs, summary, initial_leverage); }, &error))
    return true;
  if (!error.empty()) {
    summary->success = false;
    summary->message = error;
    likelihood_.reset();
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
  if (Guarded([&] { return PredictUnguarded(test_inputs, prediction, error); }, &guard_error))
    return true;
  if (!guard_error.empty() && error) *error = guard_error;
  return false;
}

bool LeveragedGP::ConditionUnguarded(const Eigen::MatrixXd& inputs,
                                     const Eigen::MatrixXd& outputs,
                                     const Eigen::VectorXd& leverage, std::string* error) {
  if (!Prepare(inputs, outputs, error)) return false;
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
  LikelihoodEvaluation evaluation;
  if (!likelihood_->Evaluate(leverage_, false, false, &evaluation, error)) {
    likelihood_.reset();
    return false;
  }
  return true;
}

bool LeaveOneOutResiduals(MarginalLikelihood* likelihood, const Eigen::VectorXd& leverage,
                          Eigen::MatrixXd* standardized, std::string* error) {
  LikelihoodEvaluation evaluation;
  if (!likelihood->Evaluate(leverage, false, false, &evaluation, error)) return false;
  const Eigen::VectorXd diagonal = likelihood->factorization().InverseDiagonal();
  *standardized = likelihood->alpha().array().colwise() / diagonal.array().sqrt();
  return true;
}

Eigen::VectorXd LeveragedGP::StartingLeverage(const Eigen::VectorXd& initial_leverage) {
  const int n = static_cast<int>(inputs_.rows());
  std::mt19937_64 engine(options_.seed);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  Eigen::VectorXd start = Eigen::VectorXd::Ones(n);
  if (options_.start == StartRule::kGiven && initial_leverage.size() == n) {
    start = initial_leverage.cwiseMax(0.0).cwiseMin(1.0);
  } else if (options_.start == StartRule::kResidual) {
    Eigen::MatrixXd z;
    std::string error;
    if (LeaveOneOutResiduals(likelihood_.get(), Eigen::VectorXd::Ones(n), &z, &error)) {
      // One score per sample over all outputs: the root mean square of its standardised residuals.
      const Eigen::VectorXd score = (z.array().square().rowwise().mean()).sqrt();
      for (int i = 0; i < n; ++i) {
        if (score[i] > options_.start_threshold) start[i] = options_.start_threshold / score[i];
      }
    }
  }
  // Break the symmetry of g = 1 (a stationary point of the smooth modulation), reproducibly.
  for (int i = 0; i < n; ++i) start[i] = std::max(0.0, start[i] - options_.start_jitter * uniform(engine));
  return start;
}

bool LeveragedGP::FitUnguarded(const Eigen::MatrixXd& inputs, const Eigen::MatrixXd& outputs,
                               Summary* summary, const Eigen::VectorXd& initial_leverage) {
  const auto started = std::chrono::steady_clock::now();
  *summary = Summary();
  summary->start = options_.start;
  std::string error;
  if (!Prepare(inputs, outputs, &error)) {
    summary->message = error;
    return false;
  }
  if (options_.method == FitMethod::kBinary && !options_.groups.empty()) {
    summary->message = "tied leverages (groups) need the proximal method";
    likelihood_.reset();
    return false;
  }
  const int n = static_cast<int>(inputs.rows());
  if (options_.start == StartRule::kGiven && initial_leverage.size() != 0) {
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
  summary->solver = likelihood_->is_sparse() ? "cholmod" : "dense";
  if (options_.fit_hyperparameters && options_.initial_hyperparameter_fit) {
    // Hyperparameters of the plain GP first: every start rule needs a sensible kernel.
    HyperparameterFit::Summary hyper_summary;
    const bool hyper_ok = FitHyperparameters(Eigen::VectorXd::Ones(n),
                                             &hyper_summary);
    if (hyper_ok) summary->hyperparameters.push_back(hyper_summary);
    if (!hyper_ok || hyper_summary.cancelled) {
      summary->message = hyper_summary.message;
      summary->cancelled = hyper_summary.cancelled;
      likelihood_.reset();
      return false;
    }
    if (options_.checkpoint) options_.checkpoint(Eigen::VectorXd::Ones(n), kernel_);
  }
  const bool fitted = options_.method == FitMethod::kBinary
                          ? FitBinary(summary, initial_leverage)
                          : FitProximal(summary, initial_leverage);
  if (!fitted || summary->cancelled) {
    likelihood_.reset();
    return false;
  }
  LikelihoodEvaluation evaluation;
  if (!likelihood_->Evaluate(leverage_, false, false, &evaluation, &error)) {
    summary->message = error;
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

bool LeveragedGP::FitHyperparameters(const Eigen::VectorXd& leverage,
                                     HyperparameterFit::Summary* summary) {
  HyperparameterFit::Options options = options_.hyperparameter_fit;
  if (options_.should_stop) options.should_stop = options_.should_stop;
  const int n = likelihood_->num_samples();
  const int size = options_.hyperparameter_subsample;
  if (size <= 0 || n <= size) {
    return HyperparameterFit(options).Fit(likelihood_.get(), leverage, &kernel_, summary);
  }
  const Eigen::MatrixXd& inputs = likelihood_->kernel_matrix().inputs();
  const Eigen::MatrixXd& outputs = likelihood_->outputs();
  if (static_cast<int>(hyper_subsample_.size()) != size) {
    // One subsample for the whole fit, so that alternations compare like with like.
    std::vector<int> order(n);
    for (int i = 0; i < n; ++i) order[i] = i;
    std::mt19937_64 rng(options_.seed ^ 0x5bd1e995u);
    std::shuffle(order.begin(), order.end(), rng);
    hyper_subsample_.assign(order.begin(), order.begin() + size);
    std::sort(hyper_subsample_.begin(), hyper_subsample_.end());
  }
  Eigen::MatrixXd sub_inputs(size, inputs.cols()), sub_outputs(size, outputs.cols());
  Eigen::VectorXd sub_leverage(size);
  for (int k = 0; k < size; ++k) {
    sub_inputs.row(k) = inputs.row(hyper_subsample_[k]);
    sub_outputs.row(k) = outputs.row(hyper_subsample_[k]);
    sub_leverage[k] = leverage[hyper_subsample_[k]];
  }
  // The radius a subsample likes holds n / size times more samples on all of the data: cap it by
  // the neighbours it would have there.
  if (kernel_.IsCompact() && options.max_support_radius <= 0.0 &&
      options.max_mean_neighbours > 0.0) {
    options.max_support_radius =
        std::max(RadiusForNeighbours(inputs, kernel_, options.max_mean_neighbours),
                 kernel_.support_radius());
  }
  MarginalLikelihood subsample(sub_inputs, sub_outputs, kernel_, options_.modulation,
                               options_.likelihood);
  if (!HyperparameterFit(options).Fit(&subsample, sub_leverage, &kernel_, summary)) return false;
  std::string error;
  if (!likelihood_->SetKernel(kernel_, &error)) {
    summary->message = "the kernel fitted on the subsample does not fit all samples: " + error;
    return false;
  }
  summary->message += " (on a subsample of " + std::to_string(size) + " of " +
                      std::to_string(n) + " samples)";
  return true;
}

bool LeveragedGP::FitBinary(Summary* summary, const Eigen::VectorXd& initial_leverage) {
  const int n = static_cast<int>(inputs_.rows());
  Eigen::VectorXd g = options_.start == StartRule::kGiven && initial_leverage.size() == n
                          ? initial_leverage
                          : Eigen::VectorXd::Ones(n);
  BinaryLeverageSearch::Options search_options = options_.binary;
  if (options_.should_stop) search_options.should_stop = options_.should_stop;
  if (options_.checkpoint) {
    search_options.on_round = [this](const Eigen::VectorXd& leverage) {
      options_.checkpoint(leverage, likelihood_->kernel());
    };
  }
  for (int alternation = 0; alternation < options_.max_alternations; ++alternation) {
    BinaryLeverageSearch::Summary search_summary;
    const Eigen::VectorXd before = g;
    BinaryLeverageSearch(search_options).Search(likelihood_.get(), &g, &search_summary);
    summary->binary.push_back(search_summary);
    summary->alternations = alternation + 1;
    if (!search_summary.success) {
      summary->message = search_summary.message;
      summary->cancelled = search_summary.cancelled;
      return false;
    }
    summary->final_objective = search_summary.final_objective;
    summary->message = search_summary.message;
    if (!options_.fit_hyperparameters || (alternation > 0 && g == before)) break;
    // Refit the kernel at the new leverages; the next search continues from the old noise.
    const double old_noise = kernel_.noise_variance();
    HyperparameterFit::Summary hyper_summary;
    if (!FitHyperparameters(g, &hyper_summary)) {
      summary->message = hyper_summary.message;
      return false;
    }
    summary->hyperparameters.push_back(hyper_summary);
    if (hyper_summary.cancelled) {
      summary->message = hyper_summary.message;
      summary->cancelled = true;
      return false;
    }
    if (options_.checkpoint) options_.checkpoint(g, kernel_);
    search_options.start_noise = old_noise;
  }
  leverage_ = g;
  return true;
}

bool LeveragedGP::FitProximal(Summary* summary, const Eigen::VectorXd& initial_leverage) {
  const int n = static_cast<int>(inputs_.rows());
  LikelihoodObjective objective(likelihood_.get(), options_.groups);
  LeverageOptimizer::Options optimizer_options = options_.optimizer;
  if (options_.should_stop) optimizer_options.should_stop = options_.should_stop;
  if (options_.checkpoint) {
    optimizer_options.on_iterate = [this, &objective](const Eigen::VectorXd& parameters) {
      options_.checkpoint(objective.Expand(parameters), likelihood_->kernel());
    };
  }
  const LeverageOptimizer optimizer(optimizer_options);
  Eigen::VectorXd parameters;
  const Eigen::VectorXd start = StartingLeverage(initial_leverage);
  if (options_.groups.empty()) {
    parameters = start;
  } else {
    // A group starts at the mean of its samples' starts.
    parameters = Eigen::VectorXd::Zero(objective.NumParameters());
    Eigen::VectorXd counts = Eigen::VectorXd::Zero(objective.NumParameters());
    for (int i = 0; i < n; ++i) {
      parameters[options_.groups[i]] += start[i];
      counts[options_.groups[i]] += 1.0;
    }
    parameters = parameters.cwiseQuotient(counts.cwiseMax(1.0));
  }
  double previous_objective = std::numeric_limits<double>::infinity();
  for (int alternation = 0; alternation < options_.max_alternations; ++alternation) {
    if (alternation > 0) {
      HyperparameterFit::Summary hyper_summary;
      if (!FitHyperparameters(objective.Expand(parameters), &hyper_summary)) {
        summary->message = hyper_summary.message;
        return false;
      }
      summary->hyperparameters.push_back(hyper_summary);
      if (hyper_summary.cancelled) {
        summary->message = hyper_summary.message;
        summary->cancelled = true;
        return false;
      }
      if (options_.checkpoint) options_.checkpoint(objective.Expand(parameters), kernel_);
    }
    LeverageOptimizer::Summary plm;
    optimizer.Minimize(&objective, &parameters, &plm);
    summary->optimizer.push_back(plm);
    summary->alternations = alternation + 1;
    if (plm.termination == LeverageOptimizer::Termination::kCancelled) {
      summary->message = plm.message;
      summary->cancelled = true;
      return false;
    }
    if (!plm.IsSolutionUsable()) {
      summary->message = plm.message;
      return false;
    }
    summary->final_objective = plm.final_objective;
    summary->message = plm.message;
    if (!options_.fit_hyperparameters) break;
    if (std::abs(previous_objective - plm.final_objective) <=
        options_.alternation_tolerance * (1.0 + std::abs(plm.final_objective)))
      break;
    previous_objective = plm.final_objective;
  }
  leverage_ = objective.Expand(parameters);
  return true;
}

bool LeveragedGP::PredictUnguarded(const Eigen::MatrixXd& test_inputs, Prediction* prediction,
                                   std::string* error) const {
  if (!likelihood_) {
    if (error) *error = "the model is not fitted (call Fit or Condition first)";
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
  const int n = static_cast<int>(inputs_.rows());
  const int d = static_cast<int>(inputs_.cols());
  const int n_test = static_cast<int>(test_inputs.rows());
  const int m = static_cast<int>(outputs_.cols());
  const Kernel& kernel = likelihood_->kernel();
  const Modulation modulation = options_.modulation;
  prediction->mean.resize(n_test, m);
  prediction->variance.resize(n_test);
  const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> train = inputs_;
  const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> test = test_inputs;
  const Eigen::VectorXd modulation_to_test = leverage_.unaryExpr(
      [modulation](double g) { return Modulate(modulation, 1.0, g); });
  // Test points in blocks, so that the cross-covariance never exceeds n x kBlock.
  constexpr int kBlock = 256;
  const int threads =
      internal::ThreadCount(options_.likelihood.threads, 20.0 * n * std::min(n_test, kBlock));
  for (int begin = 0; begin < n_test; begin += kBlock) {
    const int count = std::min(kBlock, n_test - begin);
    Eigen::MatrixXd cross(n, count);
#pragma omp parallel for schedule(static) num_threads(threads) if (threads > 1)
    for (int c = 0; c < count; ++c) {
      for (int i = 0; i < n; ++i) {
        cross(i, c) =
            modulation_to_test[i] * kernel.Evaluate(train.row(i).data(), test.row(begin + c).data(), d);
      }
    }
    prediction->mean.middleRows(begin, count) =
        (cross.transpose() * likelihood_->alpha()).rowwise() + output_offset_;
    const Eigen::MatrixXd solved = likelihood_->factorization().Solve(cross);
    for (int c = 0; c < count; ++c) {
      const double prior = kernel.Evaluate(test.row(begin + c).data(), test.row(begin + c).data(), d);
      prediction->variance[begin + c] = std::max(0.0, prior - cross.col(c).dot(solved.col(c)));
    }
  }
  prediction->noisy_variance = prediction->variance.array() + kernel.noise_variance();
  return true;
}

}  // namespace levgp
