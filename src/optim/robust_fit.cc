#include "levgp/optim/robust_fit.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

#include "kernels/enum_names.h"
#include "levgp/optim/groups.h"
#include "optim/progress_hooks.h"
#include "optim/subsample.h"

namespace levgp {

namespace {
constexpr internal::EnumName<FitMethod> kFitMethodNames[] = {
    {FitMethod::kBinary, "binary"},
    {FitMethod::kProximal, "proximal"},
    {FitMethod::kNone, "none"},
    {FitMethod::kProximal, "plm"},
};
}  // namespace

const char* ToString(FitMethod method) { return internal::NameOf(kFitMethodNames, method); }

bool FromString(const std::string& text, FitMethod* method) {
  return internal::ValueOf(kFitMethodNames, text, method);
}

namespace {
constexpr internal::EnumName<StartRule> kStartRuleNames[] = {
    {StartRule::kResidual, "residual"},
    {StartRule::kJitter, "jitter"},
    {StartRule::kGiven, "given"},
};
}  // namespace

const char* ToString(StartRule rule) { return internal::NameOf(kStartRuleNames, rule); }

bool FromString(const std::string& text, StartRule* rule) {
  return internal::ValueOf(kStartRuleNames, text, rule);
}

bool SearchOptions::IsValid(std::string* error) const {
  auto fail = [error](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  if (!penalty.IsValid(error) || !proximal.IsValid(error) || !flip.IsValid(error)) return false;
  if (method == FitMethod::kBinary && penalty.regularizer != Regularizer::kL1)
    return fail("the binary flip search needs the l1 regularizer (got " +
                std::string(ToString(penalty.regularizer)) + ")");
  if (!(start_threshold > 0.0)) return fail("start_threshold must be positive");
  if (!(start_jitter >= 0.0 && start_jitter < 1.0)) return fail("start_jitter must lie in [0, 1)");
  return true;
}

bool HyperparameterOptions::IsValid(std::string* error) const {
  const char* problem = subsample < 0          ? "subsample must be >= 0"
                        : max_alternations < 1 ? "max_alternations must be >= 1"
                                               : nullptr;
  if (problem && error) *error = problem;
  return problem == nullptr;
}

bool RobustFit::Options::IsValid(std::string* error) const {
  return search.IsValid(error) && robust_start.IsValid(error) && hyperparameters.IsValid(error);
}

bool LeaveOneOutResiduals(MarginalLikelihood* likelihood, const Eigen::VectorXd& leverage,
                          Eigen::MatrixXd* standardized, std::string* error) {
  LikelihoodEvaluation evaluation;
  if (!likelihood->Evaluate(leverage, false, false, &evaluation, error)) return false;
  const Eigen::VectorXd diagonal = likelihood->InverseDiagonal();
  *standardized = likelihood->alpha().array().colwise() / diagonal.array().sqrt();
  return true;
}

Eigen::VectorXd StartingLeverage(const SearchOptions& options, std::uint64_t seed,
                                 const Eigen::VectorXd& residual_scores,
                                 const Eigen::VectorXd& initial_leverage, int n) {
  std::mt19937_64 engine(seed);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  Eigen::VectorXd start = Eigen::VectorXd::Ones(n);
  if (options.start == StartRule::kGiven && initial_leverage.size() == n) {
    start = initial_leverage.cwiseMax(0.0).cwiseMin(1.0);
  } else if (options.start == StartRule::kResidual && residual_scores.size() == n) {
    for (int i = 0; i < n; ++i) {
      if (residual_scores[i] > options.start_threshold)
        start[i] = options.start_threshold / residual_scores[i];
    }
  }
  // Break the symmetry of g = 1 (a stationary point of the smooth modulation), reproducibly.
  for (int i = 0; i < n; ++i)
    start[i] = std::max(0.0, start[i] - options.start_jitter * uniform(engine));
  return start;
}

Eigen::VectorXd RobustFit::StartingLeverage(const Eigen::VectorXd& initial_leverage) {
  const int n = likelihood_->num_samples();
  Eigen::VectorXd score;
  if (options_.search.start == StartRule::kResidual) {
    Eigen::MatrixXd z;
    std::string error;
    // One score per sample over all outputs: the root mean square of its standardised residuals.
    if (LeaveOneOutResiduals(likelihood_, Eigen::VectorXd::Ones(n), &z, &error))
      score = (z.array().square().rowwise().mean()).sqrt();
  }
  return levgp::StartingLeverage(options_.search, control_.seed, score, initial_leverage, n);
}

namespace {

// The flip gains read B beyond the sparse pattern as zero; the low rank breaks that.
constexpr const char* kNoFullScaleFlipSearch =
    "the binary flip search (refining the robust start's flags, or without a robust start) is not "
    "available on the full-scale model yet: use the default robust start, the proximal method, or "
    "--solver dense, cholmod or mumps";

// Whether the robust start's flags end a binary fit as they are: always without groups (unless
// refine_robust_start), and with groups on the full-scale model, which has no flip search (the
// robust start trims whole groups there).
bool TakesRobustFlags(const RobustFit::Options& o, bool grouped, bool full_scale) {
  return !o.search.refine_robust_start && (!grouped || full_scale);
}

// Whether a binary fit ends with the robust start's flags as they are (FitBinary's shortcut), so
// that it needs no flip search. given: the start rule is kGiven and a start was passed.
bool EndsWithRobustFlags(const RobustFit::Options& o, bool grouped, bool given, bool full_scale) {
  const HyperparameterOptions& h = o.hyperparameters;
  const bool resumed_robust =
      given && h.fit && !o.resume.initial_hyperparameter_fit && h.robust_start;
  const bool robust_start_runs =
      !given && h.fit && o.resume.initial_hyperparameter_fit && h.robust_start;
  return (resumed_robust || robust_start_runs) && TakesRobustFlags(o, grouped, full_scale);
}

}  // namespace

bool RobustFit::Fit(MarginalLikelihood* likelihood, const LikelihoodOptions& likelihood_options,
                    const std::vector<int>& groups, const Eigen::VectorXd& initial_leverage,
                    Kernel* kernel, Eigen::VectorXd* leverage, Summary* summary) {
  *summary = Summary();
  likelihood_ = likelihood;
  likelihood_options_ = likelihood_options;
  groups_ = groups;
  kernel_ = *kernel;
  hyper_subsample_.clear();
  const int n = likelihood->num_samples();
  std::string error;
  if (!options_.IsValid(&error)) {
    summary->message = "invalid options: " + error;
    return false;
  }
  if (!CheckGroups(groups_, n, &summary->message)) return false;
  if (likelihood->is_full_scale() && options_.search.method == FitMethod::kBinary &&
      !EndsWithRobustFlags(
          options_, !groups_.empty(),
          options_.search.start == StartRule::kGiven && initial_leverage.size() == n,
          /*full_scale=*/true)) {
    // Refused before the robust start, which takes minutes at the sizes that are full-scale.
    summary->message = kNoFullScaleFlipSearch;
    return false;
  }
  if (options_.search.method == FitMethod::kNone) return FitPlain(summary, kernel, leverage);
  Eigen::VectorXd robust_inliers;
  if (options_.hyperparameters.fit && options_.resume.initial_hyperparameter_fit &&
      options_.hyperparameters.robust_start) {
    if (!FitRobustStart(summary, &robust_inliers)) return false;
    if (control_.callback) control_.callback->OnCheckpoint(robust_inliers, kernel_, -1);
  } else if (options_.hyperparameters.fit && options_.resume.initial_hyperparameter_fit) {
    // Hyperparameters of the plain GP first: every start rule needs a sensible kernel.
    HyperparameterFit::Summary hyper_summary;
    const bool hyper_ok = FitHyperparameters(Eigen::VectorXd::Ones(n), &hyper_summary);
    if (hyper_ok) summary->hyperparameters.push_back(hyper_summary);
    if (!hyper_ok || hyper_summary.cancelled) {
      summary->message = hyper_summary.message;
      summary->cancelled = hyper_summary.cancelled;
      return false;
    }
    if (control_.callback) control_.callback->OnCheckpoint(Eigen::VectorXd::Ones(n), kernel_, -1);
  }
  bool fitted;
  if (options_.search.method == FitMethod::kBinary) {
    const bool given = options_.search.start == StartRule::kGiven && initial_leverage.size() == n;
    // A resumed robust fit (its kernel already robust) takes the checkpoint's flags as they are.
    const bool resumed_robust = given && options_.hyperparameters.fit &&
                                !options_.resume.initial_hyperparameter_fit &&
                                options_.hyperparameters.robust_start;
    const bool robust = resumed_robust || (!given && robust_inliers.size() == n);
    fitted = FitBinary(summary,
                       given    ? initial_leverage
                       : robust ? robust_inliers
                                : Eigen::VectorXd::Ones(n),
                       robust);
  } else {
    fitted = FitProximal(summary, initial_leverage);
  }
  *kernel = kernel_;
  if (!fitted || summary->cancelled) return false;
  *leverage = leverage_;
  return true;
}

bool RobustFit::FitPlain(Summary* summary, Kernel* kernel, Eigen::VectorXd* leverage) {
  const Eigen::VectorXd ones = Eigen::VectorXd::Ones(likelihood_->num_samples());
  // The plain GP's kernel is fitted by the same path as the non-robust start of the other
  // methods, so that a comparison differs only in the leverages.
  if (options_.hyperparameters.fit && options_.resume.initial_hyperparameter_fit) {
    HyperparameterFit::Summary hyper_summary;
    const bool hyper_ok = FitHyperparameters(ones, &hyper_summary);
    if (hyper_ok) summary->hyperparameters.push_back(hyper_summary);
    *kernel = kernel_;
    if (!hyper_ok || hyper_summary.cancelled) {
      summary->message = hyper_summary.message;
      summary->cancelled = hyper_summary.cancelled;
      return false;
    }
  }
  if (control_.callback) control_.callback->OnCheckpoint(ones, kernel_, -1);
  LikelihoodEvaluation evaluation;
  std::string error;
  if (!likelihood_->Evaluate(ones, false, false, &evaluation, &error)) {
    summary->message = error;
    return false;
  }
  // No regulariser: nothing is flagged, so the objective is the negative log likelihood.
  summary->final_objective = -evaluation.log_marginal_likelihood;
  summary->message = "plain GP (all leverages 1)";
  leverage_ = ones;
  *leverage = ones;
  return true;
}

bool RobustFit::FitHyperparameters(const Eigen::VectorXd& leverage,
                                   HyperparameterFit::Summary* summary) {
  HyperparameterFit::Options options = options_.hyperparameters.fit_options;
  if (control_.should_stop) options.should_stop = control_.should_stop;
  const int n = likelihood_->num_samples();
  const int size = options_.hyperparameters.subsample;
  if (size <= 0 || n <= size) {
    return HyperparameterFit(options).Fit(likelihood_, leverage, &kernel_, summary);
  }
  if (static_cast<int>(hyper_subsample_.size()) != size) {
    // One subsample for the whole fit, so that alternations compare like with like.
    // A compact kernel's rows keep their neighbours (SubsampleFor); a global kernel's are the
    // plain GP baseline's (HyperparameterSubsample), which only the full-scale model subsamples.
    hyper_subsample_ =
        kernel_.IsCompact()
            ? internal::SubsampleFor(*likelihood_, kernel_, size, options.max_mean_neighbours,
                                     control_.seed ^ 0x5bd1e995u)
            : internal::HyperparameterSubsample(n, size, control_.seed);
  }
  // The full-scale model's hyperparameters are those of the exact GP on the subsample.
  return internal::FitHyperparametersOnRows(likelihood_, likelihood_options_, hyper_subsample_,
                                            leverage, options, &kernel_, summary);
}

bool RobustFit::FitRobustStart(Summary* summary, Eigen::VectorXd* inliers) {
  // The robust start's own checkpoints (its concentration steps' flags) are not passed on: a fit
  // resumed from one would take those intermediate flags as final and differ from the fit that was
  // not interrupted. A killed robust start is rerun (seconds: beyond its subsample it writes none
  // anyway); the first checkpoint is its result, after which a resume is exact.
  const RobustStart start(options_.robust_start, options_.hyperparameters.fit_options,
                          options_.hyperparameters.subsample, control_);
  const bool ok =
      start.Fit(likelihood_, likelihood_options_, &kernel_, inliers, &summary->robust, groups_);
  if (!ok) {
    summary->message = summary->robust.message;
    summary->cancelled = summary->robust.cancelled;
  }
  return ok;
}

bool RobustFit::Refit(const Eigen::VectorXd& leverage, Summary* summary) {
  HyperparameterFit::Summary hyper_summary;
  if (!FitHyperparameters(leverage, &hyper_summary)) {
    summary->message = hyper_summary.message;
    return false;
  }
  summary->hyperparameters.push_back(hyper_summary);
  if (hyper_summary.cancelled) {
    summary->message = hyper_summary.message;
    summary->cancelled = true;
    return false;
  }
  if (control_.callback) control_.callback->OnCheckpoint(leverage, kernel_, -1);
  return true;
}

bool RobustFit::FitBinary(Summary* summary, const Eigen::VectorXd& start, bool robust) {
  Eigen::VectorXd g = start;
  // Tied leverages are refined by the tied flip search where there is one.
  if (robust && TakesRobustFlags(options_, !groups_.empty(), likelihood_->is_full_scale())) {
    g = g.unaryExpr([](double v) { return v > 0.5 ? 1.0 : 0.0; });
    LikelihoodEvaluation evaluation;
    std::string error;
    if (!likelihood_->Evaluate(g, false, false, &evaluation, &error)) {
      summary->message = error;
      return false;
    }
    summary->final_objective =
        -evaluation.log_marginal_likelihood +
        options_.search.penalty.lambda * static_cast<double>((g.array() < 0.5).count());
    summary->message = "the robust start's flags";
    leverage_ = g;
    return true;
  }
  if (likelihood_->is_full_scale()) {
    summary->message = kNoFullScaleFlipSearch;
    return false;
  }
  BinaryLeverageSearch::Options search_options = options_.search.flip;
  // From the robust start's inliers at its kernel the search needs no noise continuation: that
  // smoothed the landscape for a start at g = 1 with hyperparameters the outliers had chosen.
  if (robust) search_options.noise_stages = 1;
  if (control_.should_stop) search_options.should_stop = control_.should_stop;
  search_options.progress = internal::RoundProgress(control_.callback, likelihood_->num_samples());
  if (control_.callback) {
    // The fit's kernel, not the likelihood's: that holds the current noise stage's noise, which
    // a resume would have taken for the fitted one.
    search_options.on_round = [this](const Eigen::VectorXd& leverage, int stage) {
      control_.callback->OnCheckpoint(leverage, kernel_, stage);
    };
  }
  FlipContinuation from;
  from.first_stage = std::max(0, options_.resume.search_stage);
  for (int alternation = 0; alternation < options_.hyperparameters.max_alternations;
       ++alternation) {
    BinaryLeverageSearch::Summary search_summary;
    const Eigen::VectorXd before = g;
    BinaryLeverageSearch(options_.search.penalty.lambda, search_options)
        .Search(likelihood_, &g, &search_summary, groups_, from);
    from.first_stage = 0;  // a resume's stage belongs to the first alternation only
    summary->binary.push_back(search_summary);
    summary->alternations = alternation + 1;
    if (!search_summary.success) {
      summary->message = search_summary.message;
      summary->cancelled = search_summary.cancelled;
      return false;
    }
    summary->final_objective = search_summary.final_objective;
    summary->message = search_summary.message;
    if (!options_.hyperparameters.fit || robust || (alternation > 0 && g == before)) break;
    // Refit the kernel at the new leverages; the next search continues from the old noise.
    const double old_noise = kernel_.noise_variance();
    if (!Refit(g, summary)) return false;
    from.start_noise = old_noise;
  }
  leverage_ = g;
  return true;
}

bool RobustFit::FitProximal(Summary* summary, const Eigen::VectorXd& initial_leverage) {
  LikelihoodObjective objective(likelihood_, groups_);
  LeverageOptimizer::Options optimizer_options = options_.search.proximal;
  if (control_.should_stop) optimizer_options.should_stop = control_.should_stop;
  optimizer_options.progress = internal::IterationProgress(control_.callback);
  if (control_.callback) {
    optimizer_options.on_iterate = [this, &objective](const Eigen::VectorXd& parameters) {
      control_.callback->OnCheckpoint(objective.Expand(parameters), likelihood_->kernel(), -1);
    };
  }
  const LeverageOptimizer optimizer(options_.search.penalty, optimizer_options);
  // A group starts at the mean of its samples' starts.
  Eigen::VectorXd parameters = objective.GroupMeans(StartingLeverage(initial_leverage));
  double previous_objective = std::numeric_limits<double>::infinity();
  for (int alternation = 0; alternation < options_.hyperparameters.max_alternations;
       ++alternation) {
    if (alternation > 0 && !Refit(objective.Expand(parameters), summary)) return false;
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
    if (!options_.hyperparameters.fit) break;
    if (std::abs(previous_objective - plm.final_objective) <=
        options_.hyperparameters.alternation_tolerance * (1.0 + std::abs(plm.final_objective)))
      break;
    previous_objective = plm.final_objective;
  }
  leverage_ = objective.Expand(parameters);
  return true;
}

}  // namespace levgp
