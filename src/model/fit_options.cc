#include "levgp/model/fit_options.h"

namespace levgp {

const char* ToString(MeanFunction mean) {
  return mean == MeanFunction::kLinear ? "linear" : "constant";
}

bool FromString(const std::string& text, MeanFunction* mean) {
  if (text == "constant") {
    *mean = MeanFunction::kConstant;
  } else if (text == "linear") {
    *mean = MeanFunction::kLinear;
  } else {
    return false;
  }
  return true;
}

const char* ToString(OutputScale scale) {
  switch (scale) {
    case OutputScale::kStandard:
      return "standard";
    case OutputScale::kShared:
      return "shared";
    default:
      return "robust";
  }
}

bool FromString(const std::string& text, OutputScale* scale) {
  if (text == "robust") {
    *scale = OutputScale::kRobust;
  } else if (text == "standard") {
    *scale = OutputScale::kStandard;
  } else if (text == "shared") {
    *scale = OutputScale::kShared;
  } else {
    return false;
  }
  return true;
}

namespace {

bool SameFitOptions(const HyperparameterFit::Options& a, const HyperparameterFit::Options& b) {
  return a.fixed == b.fixed && a.lower_log_bounds.size() == b.lower_log_bounds.size() &&
         a.upper_log_bounds.size() == b.upper_log_bounds.size() &&
         a.max_iterations == b.max_iterations && a.max_mean_neighbours == b.max_mean_neighbours &&
         a.max_support_radius == b.max_support_radius &&
         a.function_tolerance == b.function_tolerance &&
         a.gradient_tolerance == b.gradient_tolerance && !a.should_stop == !b.should_stop;
}

// The nested components' own fields that the fit sets from one place (the top, hyperparameters,
// resume): a value set there would be overwritten, so it is refused, naming where it belongs.
const char* MisplacedSetting(const FitOptions& o) {
  const RobustStart::Options robust;
  if (o.robust_start.seed != robust.seed) return "robust_start.seed (set seed)";
  if (o.robust_start.subsample != robust.subsample)
    return "robust_start.subsample (set hyperparameters.subsample)";
  if (!SameFitOptions(o.robust_start.hyperparameter_fit, robust.hyperparameter_fit))
    return "robust_start.hyperparameter_fit (set hyperparameters.fit_options)";
  if (o.robust_start.should_stop || o.search.flip.should_stop || o.search.proximal.should_stop ||
      o.hyperparameters.fit_options.should_stop)
    return "a nested should_stop (set should_stop)";
  if (o.robust_start.checkpoint || o.search.flip.on_round || o.search.proximal.on_iterate ||
      o.robust_start.progress || o.search.flip.progress || o.search.proximal.progress)
    return "a nested progress or checkpoint callback (set callback)";
  if (o.search.flip.first_stage != 0) return "search.flip.first_stage (set resume.search_stage)";
  if (o.search.flip.start_noise != 0.0) return "search.flip.start_noise (the alternation sets it)";
  return nullptr;
}

}  // namespace

bool FitOptions::IsValid(std::string* error) const {
  if (const char* misplaced = MisplacedSetting(*this)) {
    if (error) *error = std::string(misplaced) + ": the fit sets it from one place";
    return false;
  }
  return likelihood.IsValid(error) && StrategyOptions().IsValid(error);
}

RobustFit::Options FitOptions::StrategyOptions() const {
  RobustFit::Options options;
  options.search = search;
  options.robust_start = robust_start;
  options.hyperparameters = hyperparameters;
  options.resume = resume;
  return options;
}

FitControl FitOptions::Control() const {
  FitControl control;
  control.seed = seed;
  control.should_stop = should_stop;
  control.callback = callback;
  return control;
}

}  // namespace levgp
